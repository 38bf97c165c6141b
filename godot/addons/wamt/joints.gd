class_name WamtJoints
extends RefCounted
## wamt's canonical skeleton: OpenNI's 24 joints in FAAST/VRPN station order (station i = joint i).
##
## A joint's rotation turns the segment that starts at it, from the rest pose: a T-pose standing
## along +Y, facing +Z, the left hand towards +X. Godot uses the same right-handed, Y-up frame.

const COUNT := 24
const WAIST := 3
const NAMES: PackedStringArray = [
	"head", "neck", "torso", "waist",
	"left_collar", "left_shoulder", "left_elbow", "left_wrist", "left_hand", "left_fingertip",
	"right_collar", "right_shoulder", "right_elbow", "right_wrist", "right_hand", "right_fingertip",
	"left_hip", "left_knee", "left_ankle", "left_foot",
	"right_hip", "right_knee", "right_ankle", "right_foot",
]
## Index of each joint's parent, -1 for the root (waist).
const PARENTS: PackedInt32Array = [
	1, 2, 3, -1, 1, 4, 5, 6, 7, 8, 1, 10, 11, 12, 13, 14, 3, 16, 17, 18, 3, 20, 21, 22
]
## Rest-pose offset of each joint from its parent, metres, for a person 1.75 m tall.
const REST_OFFSETS: Array[Vector3] = [
	Vector3(0, 0.2, 0), Vector3(0, 0.25, 0), Vector3(0, 0.2, 0), Vector3.ZERO,
	Vector3(0.07, -0.03, 0), Vector3(0.12, 0, 0), Vector3(0.29, 0, 0), Vector3(0.25, 0, 0),
	Vector3(0.06, 0, 0), Vector3(0.1, 0, 0),
	Vector3(-0.07, -0.03, 0), Vector3(-0.12, 0, 0), Vector3(-0.29, 0, 0), Vector3(-0.25, 0, 0),
	Vector3(-0.06, 0, 0), Vector3(-0.1, 0, 0),
	Vector3(0.09, -0.07, 0), Vector3(0, -0.43, 0), Vector3(0, -0.42, 0), Vector3(0, -0.06, 0.13),
	Vector3(-0.09, -0.07, 0), Vector3(0, -0.43, 0), Vector3(0, -0.42, 0), Vector3(0, -0.06, 0.13),
]
## Height of the waist above the floor in the rest pose, metres.
const REST_WAIST_HEIGHT := 0.98


static func index_of(joint_name: String) -> int:
	return NAMES.find(joint_name)
