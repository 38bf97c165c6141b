class_name WamtSkeletonDriver
extends SkeletonModifier3D
## Drives its parent Skeleton3D from one tracked person, mapping joints onto bones by name.
##
## T-pose calibration: the skeleton's rest pose is taken to be a T-pose facing +Z (Godot's humanoid
## convention, also Mixamo's after import), so a bone's target is ``tracked * rest`` in the space
## of the nearest WamtAvatars ancestor (or the world). Call ``calibrate()`` with the skeleton posed
## in a T-pose to use that pose instead of the rest pose.

## The global id of the person to follow; -1 follows nobody.
@export var person_id := -1
@export var preset: WamtBonePresets.Preset = WamtBonePresets.Preset.HUMANOID
## Joint name -> bone name entries that replace the preset's.
@export var bone_names: Dictionary = {}
## Move the root bone (waist) to the tracked position, not only turn it.
@export var drive_root_position := true

## The sequence of the frame applied last, and the engine frame it was applied in.
var applied_sequence := -1
var applied_process_frame := -1
var _bones := PackedInt32Array()
var _calibration: Array[Quaternion] = []
var _stream: WamtStream = null


## Uses the skeleton's current pose as the T-pose reference.
func calibrate() -> void:
	_map_bones(get_skeleton(), true)


func _process_modification_with_delta(_delta: float) -> void:
	var skeleton := get_skeleton()
	var person := _person()
	if skeleton == null or person == null:
		return
	if _bones.is_empty():
		_map_bones(skeleton, false)
	var space := _space_to_skeleton(skeleton)
	var space_rotation := space.basis.get_rotation_quaternion()
	for i in _bones.size() / 2:
		var j := _bones[2 * i]
		var bone := _bones[2 * i + 1]
		if person.has_rotation[j] == 0:
			var rest := skeleton.get_bone_rest(bone).basis.get_rotation_quaternion()
			skeleton.set_bone_pose_rotation(bone, rest)
			continue
		var parent := skeleton.get_bone_parent(bone)
		var parent_pose := Transform3D.IDENTITY
		if parent >= 0:
			parent_pose = skeleton.get_bone_global_pose(parent)
		var target := space_rotation * person.rotations[j] * _calibration[i]
		var local := parent_pose.basis.get_rotation_quaternion().inverse() * target
		skeleton.set_bone_pose_rotation(bone, local.normalized())
		if j == WamtJoints.WAIST and drive_root_position and person.has_position[j] == 1:
			var position := space * person.positions[j]
			skeleton.set_bone_pose_position(bone, parent_pose.affine_inverse() * position)
	applied_sequence = person.sequence
	applied_process_frame = Engine.get_process_frames()


func _person() -> WamtPerson:
	if _stream == null:
		_stream = get_node_or_null("/root/WamtReceiver") as WamtStream
	if _stream == null or person_id < 0:
		return null
	return _stream.people.get(person_id)


## Pairs (joint, bone) ordered parents first, and each bone's T-pose rotation.
func _map_bones(skeleton: Skeleton3D, from_current_pose: bool) -> void:
	var table := WamtBonePresets.names(preset).duplicate()
	table.merge(bone_names, true)
	var pairs: Array[Vector2i] = []
	for joint_name: String in table:
		var bone := WamtBonePresets.find_bone(skeleton, str(table[joint_name]))
		if bone >= 0:
			pairs.append(Vector2i(WamtJoints.index_of(joint_name), bone))
	pairs.sort_custom(
		func(a: Vector2i, b: Vector2i) -> bool: return _depth(skeleton, a.y) < _depth(skeleton, b.y)
	)
	_bones.clear()
	_calibration.clear()
	for pair in pairs:
		_bones.append_array([pair.x, pair.y])
		var reference := skeleton.get_bone_global_rest(pair.y)
		if from_current_pose:
			reference = skeleton.get_bone_global_pose(pair.y)
		_calibration.append(reference.basis.get_rotation_quaternion())


func _space_to_skeleton(skeleton: Skeleton3D) -> Transform3D:
	var space := Transform3D.IDENTITY
	var node := skeleton.get_parent()
	while node != null:
		if node is WamtAvatars:
			space = (node as Node3D).global_transform
			break
		node = node.get_parent()
	return skeleton.global_transform.affine_inverse() * space


static func _depth(skeleton: Skeleton3D, bone: int) -> int:
	var depth := 0
	var parent := skeleton.get_bone_parent(bone)
	while parent >= 0:
		depth += 1
		parent = skeleton.get_bone_parent(parent)
	return depth
