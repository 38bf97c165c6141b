class_name WamtPerson
extends RefCounted
## A tracked person as avatars see it: the last known value of every joint.
##
## A joint the latest frame did not track keeps its previous value; ``has_rotation`` and
## ``has_position`` stay 0 until a value has arrived, and drivers then keep the rest pose.

var id: int
## Sequence of the last frame that carried this person.
var sequence := -1
var positions := PackedVector3Array()
var rotations: Array[Quaternion] = []
var has_position := PackedByteArray()
var has_rotation := PackedByteArray()


func _init(person_id: int) -> void:
	id = person_id
	positions.resize(WamtJoints.COUNT)
	rotations.resize(WamtJoints.COUNT)
	rotations.fill(Quaternion.IDENTITY)
	has_position.resize(WamtJoints.COUNT)
	has_rotation.resize(WamtJoints.COUNT)


func update(pose: WamtPose, frame_sequence: int) -> void:
	sequence = frame_sequence
	for j in WamtJoints.COUNT:
		if pose.position_confidence[j] > 0.0:
			positions[j] = pose.positions[j]
			has_position[j] = 1
		if pose.rotation_confidence[j] > 0.0:
			rotations[j] = pose.rotations[j]
			has_rotation[j] = 1
