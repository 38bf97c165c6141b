class_name WamtStickFigure
extends Node3D
## A person's joints as spheres joined by lines, placed straight from the tracked positions.
##
## Positions are in the space of this node's parent (a WamtAvatars node: the tracking space).

## The global id of the person to show; -1 shows nobody.
@export var person_id := -1
@export var color := Color(0.2, 0.8, 1.0)
@export var joint_radius := 0.04

var _joints: Array[MeshInstance3D] = []
var _lines := ImmediateMesh.new()
var _stream: WamtStream = null


func _ready() -> void:
	var material := StandardMaterial3D.new()
	material.albedo_color = color
	material.shading_mode = BaseMaterial3D.SHADING_MODE_UNSHADED
	var sphere := SphereMesh.new()
	sphere.radius = joint_radius
	sphere.height = 2.0 * joint_radius
	sphere.material = material
	for j in WamtJoints.COUNT:
		var joint := MeshInstance3D.new()
		joint.name = WamtJoints.NAMES[j]
		joint.mesh = sphere
		joint.visible = false
		add_child(joint)
		_joints.append(joint)
	var lines := MeshInstance3D.new()
	lines.name = "bones"
	lines.mesh = _lines
	lines.material_override = material
	add_child(lines)


func _process(_delta: float) -> void:
	if _stream == null:
		_stream = get_node_or_null("/root/WamtReceiver") as WamtStream
	var person: WamtPerson = null if _stream == null else _stream.people.get(person_id)
	if person == null:
		return
	# The node itself stays at the parent's origin, so joint positions are the parent's coordinates.
	transform = Transform3D.IDENTITY
	for j in WamtJoints.COUNT:
		_joints[j].visible = person.has_position[j] == 1
		_joints[j].position = person.positions[j]
	_lines.clear_surfaces()
	var ends := PackedVector3Array()
	for j in WamtJoints.COUNT:
		var parent := WamtJoints.PARENTS[j]
		if parent >= 0 and person.has_position[j] == 1 and person.has_position[parent] == 1:
			ends.append_array([person.positions[parent], person.positions[j]])
	# An empty surface is an engine error, so nothing is drawn before two joints are known.
	if ends.is_empty():
		return
	_lines.surface_begin(Mesh.PRIMITIVE_LINES)
	for end in ends:
		_lines.surface_add_vertex(end)
	_lines.surface_end()
