class_name WamtBonePresets
extends RefCounted
## Which bone each canonical joint drives, by bone name, for common humanoid rigs.
##
## A joint's rotation turns the segment starting at it, so it drives the bone starting there:
## left_shoulder turns the upper arm. Joints without a bone of their own (hands' tips) are unused.

enum Preset { HUMANOID, MIXAMO }

## Godot's SkeletonProfileHumanoid names (what the importer's humanoid retargeting produces).
const HUMANOID := {
	"waist": "Hips", "torso": "Spine", "neck": "Neck", "head": "Head",
	"left_collar": "LeftShoulder", "left_shoulder": "LeftUpperArm",
	"left_elbow": "LeftLowerArm", "left_wrist": "LeftHand",
	"right_collar": "RightShoulder", "right_shoulder": "RightUpperArm",
	"right_elbow": "RightLowerArm", "right_wrist": "RightHand",
	"left_hip": "LeftUpperLeg", "left_knee": "LeftLowerLeg",
	"left_ankle": "LeftFoot", "left_foot": "LeftToes",
	"right_hip": "RightUpperLeg", "right_knee": "RightLowerLeg",
	"right_ankle": "RightFoot", "right_foot": "RightToes",
}
## Mixamo's names; the "mixamorig:" prefix (or "mixamorig_", or none) is matched by suffix.
const MIXAMO := {
	"waist": "Hips", "torso": "Spine", "neck": "Neck", "head": "Head",
	"left_collar": "LeftShoulder", "left_shoulder": "LeftArm",
	"left_elbow": "LeftForeArm", "left_wrist": "LeftHand",
	"right_collar": "RightShoulder", "right_shoulder": "RightArm",
	"right_elbow": "RightForeArm", "right_wrist": "RightHand",
	"left_hip": "LeftUpLeg", "left_knee": "LeftLeg",
	"left_ankle": "LeftFoot", "left_foot": "LeftToeBase",
	"right_hip": "RightUpLeg", "right_knee": "RightLeg",
	"right_ankle": "RightFoot", "right_foot": "RightToeBase",
}


static func names(preset: Preset) -> Dictionary:
	return MIXAMO if preset == Preset.MIXAMO else HUMANOID


## The bone called ``bone_name``, or else one whose name ends in ":" or "_" and ``bone_name``.
static func find_bone(skeleton: Skeleton3D, bone_name: String) -> int:
	var bone := skeleton.find_bone(bone_name)
	if bone >= 0:
		return bone
	for b in skeleton.get_bone_count():
		var candidate := skeleton.get_bone_name(b)
		if candidate.ends_with(":" + bone_name) or candidate.ends_with("_" + bone_name):
			return b
	return -1
