class_name WamtMannequin
extends Node3D
## A ready-made humanoid avatar: a Skeleton3D in T-pose with SkeletonProfileHumanoid bone names,
## proportioned like wamt's rest skeleton, a box per bone, and a WamtSkeletonDriver.

## The global id of the person to follow; -1 follows nobody.
@export var person_id := -1:
	set(value):
		person_id = value
		if driver != null:
			driver.person_id = value
@export var color := Color(0.9, 0.55, 0.3)

var skeleton: Skeleton3D = null
var driver: WamtSkeletonDriver = null


func _ready() -> void:
	skeleton = Skeleton3D.new()
	skeleton.name = "Skeleton3D"
	add_child(skeleton)
	var bones: Dictionary = {}
	var material := StandardMaterial3D.new()
	material.albedo_color = color
	# Parents come before children in canonical order once the waist is placed first.
	for j in _parents_first():
		var bone_name := str(WamtBonePresets.HUMANOID.get(WamtJoints.NAMES[j], ""))
		if bone_name.is_empty():
			continue
		var bone := skeleton.add_bone(bone_name)
		var parent := WamtJoints.PARENTS[j]
		var origin := WamtJoints.REST_OFFSETS[j]
		if parent < 0:
			origin = Vector3(0, WamtJoints.REST_WAIST_HEIGHT, 0)
		else:
			skeleton.set_bone_parent(bone, bones[parent])
		skeleton.set_bone_rest(bone, Transform3D(Basis.IDENTITY, origin))
		bones[j] = bone
		_attach_box(bone_name, j, material)
	skeleton.reset_bone_poses()
	driver = WamtSkeletonDriver.new()
	driver.name = "WamtSkeletonDriver"
	driver.person_id = person_id
	skeleton.add_child(driver)


## A box from the bone's joint to its first child joint, following the bone.
func _attach_box(bone_name: String, joint: int, material: Material) -> void:
	var child := WamtJoints.PARENTS.find(joint)
	if child < 0:
		return
	var length := WamtJoints.REST_OFFSETS[child]
	var attachment := BoneAttachment3D.new()
	skeleton.add_child(attachment)
	attachment.bone_name = bone_name
	var box := MeshInstance3D.new()
	var mesh := BoxMesh.new()
	mesh.size = length.abs() + Vector3(0.06, 0.06, 0.06)
	mesh.material = material
	box.mesh = mesh
	box.position = 0.5 * length
	attachment.add_child(box)


static func _parents_first() -> PackedInt32Array:
	var order := PackedInt32Array([WamtJoints.WAIST])
	while order.size() < WamtJoints.COUNT:
		for j in WamtJoints.COUNT:
			if not order.has(j) and order.has(WamtJoints.PARENTS[j]):
				order.append(j)
	return order
