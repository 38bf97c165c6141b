class_name WamtFrame
extends RefCounted
## One fused frame of the root node: every person seen at one instant.

var node := ""
var sequence := -1
## Unix seconds when the poses were true.
var time := 0.0
## People in the whole frame; the frame is complete once ``poses`` holds all of them.
var users := 0
## Person id -> WamtPose.
var poses: Dictionary = {}


func pose_for(person_id: int) -> WamtPose:
	if not poses.has(person_id):
		poses[person_id] = WamtPose.new(person_id)
	return poses[person_id]
