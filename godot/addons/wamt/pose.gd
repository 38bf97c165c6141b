class_name WamtPose
extends RefCounted
## The joints of one person in one frame, in wamt's world frame (metres, right-handed, Y up).
##
## Confidence 0 marks a joint this frame does not carry (untracked, or not in the parts received).

var id: int
var positions := PackedVector3Array()
var rotations: Array[Quaternion] = []
var position_confidence := PackedFloat32Array()
var rotation_confidence := PackedFloat32Array()


func _init(person_id: int) -> void:
	id = person_id
	positions.resize(WamtJoints.COUNT)
	rotations.resize(WamtJoints.COUNT)
	rotations.fill(Quaternion.IDENTITY)
	position_confidence.resize(WamtJoints.COUNT)
	rotation_confidence.resize(WamtJoints.COUNT)
