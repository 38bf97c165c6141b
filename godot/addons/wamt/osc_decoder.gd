class_name WamtOscDecoder
extends RefCounted
## Reassembles frames from the osc stream (docs/osc.md): bundles of /wamt/frame iid and
## /wamt/user/<id>/joint/<name> with nine floats; a big frame is split by user over bundles.

const FRAME_ADDRESS := "/wamt/frame"
const USER_PREFIX := "/wamt/user/"
const MAX_PENDING := 8

## Datagrams that were not a wamt OSC bundle.
var rejected := 0
## Frame number -> WamtFrame still missing users.
var _pending: Dictionary = {}
var _joint_index: Dictionary = {}


func _init() -> void:
	for j in WamtJoints.COUNT:
		_joint_index[WamtJoints.NAMES[j]] = j


## Feeds one datagram; returns the frame it completes, or null.
func push(packet: PackedByteArray) -> WamtFrame:
	var stream := StreamPeerBuffer.new()
	stream.data_array = packet
	stream.big_endian = true
	if packet.size() < 16 or _read_string(stream) != "#bundle":
		rejected += 1
		return null
	stream.seek(16)
	var frame: WamtFrame = null
	while stream.get_position() + 4 <= packet.size():
		var end := stream.get_position() + 4 + stream.get_32()
		var address := _read_string(stream)
		var tags := _read_string(stream)
		if address == FRAME_ADDRESS and tags == ",iid":
			frame = _frame(stream.get_32(), stream.get_32(), stream.get_double())
		elif frame != null and address.begins_with(USER_PREFIX) and tags == ",fffffffff":
			_add_joint(frame, address, stream)
		stream.seek(end)
	if frame == null:
		rejected += 1
		return null
	if frame.poses.size() < frame.users:
		return null
	_pending.erase(frame.sequence)
	for sequence: int in _pending.keys():
		if sequence < frame.sequence:
			_pending.erase(sequence)
	return frame


func _frame(sequence: int, users: int, time: float) -> WamtFrame:
	if not _pending.has(sequence):
		var frame := WamtFrame.new()
		frame.sequence = sequence
		frame.users = users
		frame.time = time
		_pending[sequence] = frame
		while _pending.size() > MAX_PENDING:
			_pending.erase(_pending.keys()[0])
	return _pending[sequence]


func _add_joint(frame: WamtFrame, address: String, stream: StreamPeerBuffer) -> void:
	var fields := address.substr(USER_PREFIX.length()).split("/")
	if fields.size() != 3 or fields[1] != "joint" or not _joint_index.has(fields[2]):
		return
	var j: int = _joint_index[fields[2]]
	var pose := frame.pose_for(fields[0].to_int())
	var position := Vector3(stream.get_float(), stream.get_float(), stream.get_float())
	var rotation := Quaternion(
		stream.get_float(), stream.get_float(), stream.get_float(), stream.get_float()
	)
	pose.position_confidence[j] = stream.get_float()
	pose.rotation_confidence[j] = stream.get_float()
	pose.positions[j] = position
	pose.rotations[j] = rotation.normalized()


## An OSC string: ASCII up to a NUL, padded with NULs to a multiple of 4 bytes.
static func _read_string(stream: StreamPeerBuffer) -> String:
	var start := stream.get_position()
	var data := stream.data_array
	var end := start
	while end < data.size() and data[end] != 0:
		end += 1
	stream.seek(mini(data.size(), (end + 4) & ~3))
	return data.slice(start, end).get_string_from_ascii()
