extends SceneTree
## Test harness run by tests/test_godot.py: avatars (a mannequin with stick figure, and a
## Mixamo-named rig with rolled bone rests) follow the live stream; every bone update is recorded.
##
## Arguments after "--": the result file (JSON) and the longest run in seconds. Prints READY once
## listening; quits after the stream has started and then been silent for 2 s.

const SILENCE_S := 2.0

var _result_path := ""
var _deadline_msec := 0
var _stream: WamtStream = null
var _records: Array[Dictionary] = []
var _events: Array[Dictionary] = []
var _rests: Dictionary = {}
var _started := false
var _ready_printed := false


func _initialize() -> void:
	var args := OS.get_cmdline_user_args()
	_result_path = args[0]
	_deadline_msec = Time.get_ticks_msec() + int(float(args[1]) * 1000.0)
	Engine.max_fps = 60
	_stream = root.get_node("WamtReceiver") as WamtStream
	var mannequins := WamtAvatars.new()
	mannequins.name = "Mannequins"
	mannequins.show_stick_figures = true
	var mixamo := WamtAvatars.new()
	mixamo.name = "Mixamo"
	mixamo.avatar_scene = _mixamo_like_scene()
	for avatars in [mannequins, mixamo]:
		(avatars as WamtAvatars).avatar_added.connect(_on_avatar_added.bind(avatars))
		(avatars as WamtAvatars).avatar_removed.connect(_on_avatar_removed.bind(avatars))
		root.add_child(avatars)


func _process(_delta: float) -> bool:
	if not _ready_printed:
		# The autoload is ready by the first frame, not yet in _initialize.
		print("READY %s %d" % [_stream.format, _stream.port])
		_ready_printed = true
	if _stream.last_frame != null:
		_started = true
	var silent := Time.get_ticks_msec() - _last_data_msec() > SILENCE_S * 1000.0
	if (_started and silent) or Time.get_ticks_msec() > _deadline_msec:
		_finish(0 if _started else 1)
		return true
	return false


func _last_data_msec() -> int:
	if _stream.last_frame == null:
		return Time.get_ticks_msec()
	return _stream.get("_last_frame_msec")


func _finish(code: int) -> void:
	var result := {
		"records": _records, "events": _events, "rests": _rests,
		"rejected": _stream.rejected_packets(),
	}
	var file := FileAccess.open(_result_path, FileAccess.WRITE)
	file.store_string(JSON.stringify(result))
	file.close()
	quit(code)


## A rig named like Mixamo's, every bone's rest rolled about a different axis, as imported rigs are.
func _mixamo_like_scene() -> PackedScene:
	var avatar := Node3D.new()
	avatar.name = "MixamoLike"
	var skeleton := Skeleton3D.new()
	skeleton.name = "Skeleton3D"
	avatar.add_child(skeleton)
	skeleton.owner = avatar
	var rng := RandomNumberGenerator.new()
	rng.seed = 7
	var bones: Dictionary = {}
	var rest_rotations: Dictionary = {}
	for j in WamtMannequin._parents_first():
		var joint_name := WamtJoints.NAMES[j]
		if not WamtBonePresets.MIXAMO.has(joint_name):
			continue
		var bone := skeleton.add_bone("mixamorig_" + str(WamtBonePresets.MIXAMO[joint_name]))
		var roll := Quaternion(
			Vector3(rng.randf_range(-1, 1), rng.randf_range(-1, 1), rng.randf_range(-1, 1)).normalized(),
			rng.randf_range(-PI, PI)
		)
		var parent := WamtJoints.PARENTS[j]
		var offset := Vector3(0, WamtJoints.REST_WAIST_HEIGHT, 0)
		var parent_rotation := Quaternion.IDENTITY
		if parent >= 0:
			skeleton.set_bone_parent(bone, bones[parent])
			parent_rotation = rest_rotations[parent]
			offset = WamtJoints.REST_OFFSETS[j]
		var to_parent := parent_rotation.inverse()
		skeleton.set_bone_rest(bone, Transform3D(Basis(to_parent * roll), to_parent * offset))
		bones[j] = bone
		rest_rotations[j] = roll
	skeleton.reset_bone_poses()
	var driver := WamtSkeletonDriver.new()
	driver.name = "WamtSkeletonDriver"
	driver.preset = WamtBonePresets.Preset.MIXAMO
	skeleton.add_child(driver)
	driver.owner = avatar
	var scene := PackedScene.new()
	scene.pack(avatar)
	avatar.free()
	return scene


func _on_avatar_added(avatar: Node3D, person_id: int, avatars: WamtAvatars) -> void:
	var person: WamtPerson = _stream.people[person_id]
	_events.append({"set": avatars.name, "added": person_id, "sequence": person.sequence})
	var skeleton := avatar.get_node("Skeleton3D") as Skeleton3D
	var driver := skeleton.get_node("WamtSkeletonDriver") as WamtSkeletonDriver
	var stick := avatar.get_node_or_null("WamtStickFigure") as WamtStickFigure
	if not _rests.has(avatars.name):
		_rests[avatars.name] = _bone_table(skeleton, false)
	var record := _on_modified.bind(avatars.name, person_id, skeleton, driver, stick)
	driver.modification_processed.connect(record)


func _on_avatar_removed(person_id: int, avatars: WamtAvatars) -> void:
	_events.append({"set": avatars.name, "removed": person_id, "sequence": _sequence()})


func _sequence() -> int:
	return -1 if _stream.last_frame == null else _stream.last_frame.sequence


func _on_modified(
	set_name: String,
	person_id: int,
	skeleton: Skeleton3D,
	driver: WamtSkeletonDriver,
	stick: WamtStickFigure
) -> void:
	# Only updates made in this engine frame: the skeleton drops a modifier's pose every frame.
	if driver.applied_process_frame != Engine.get_process_frames() or _records.size() > 5000:
		return
	var record := {
		"set": set_name, "id": person_id, "sequence": driver.applied_sequence,
		"received_frame": _stream.last_frame_process_frame, "applied_frame": driver.applied_process_frame,
		"applied_unix": Time.get_unix_time_from_system(), "bones": _bone_table(skeleton, true),
	}
	if stick != null:
		var joints := {}
		for joint in stick.get_children():
			if joint is MeshInstance3D and (joint as MeshInstance3D).visible and joint.name != "bones":
				var p := (joint as MeshInstance3D).position
				joints[str(joint.name)] = [p.x, p.y, p.z]
		record["stick"] = joints
	_records.append(record)


## Bone name -> [qx, qy, qz, qw, x, y, z] of its pose (or rest) in skeleton space.
static func _bone_table(skeleton: Skeleton3D, posed: bool) -> Dictionary:
	var table := {}
	for bone in skeleton.get_bone_count():
		var pose := skeleton.get_bone_global_pose(bone) if posed else skeleton.get_bone_global_rest(bone)
		var q := pose.basis.get_rotation_quaternion()
		var o := pose.origin
		table[skeleton.get_bone_name(bone)] = [q.x, q.y, q.z, q.w, o.x, o.y, o.z]
	return table
