class_name WamtJsonDecoder
extends RefCounted
## Reassembles frames from the udp-json stream (docs/json.md): one JSON document per datagram,
## a frame split into parts, a person possibly split into joint ranges.

const VERSION := 1
## Frames still waiting for parts; more than this means the sender outruns us or parts were lost.
const MAX_PENDING := 8

## Datagrams that were not a version-1 frame document.
var rejected := 0
## "node/frame" -> [WamtFrame, PackedByteArray of parts received].
var _pending: Dictionary = {}


## Feeds one datagram; returns the frame it completes, or null.
func push(packet: PackedByteArray) -> WamtFrame:
	var doc: Variant = JSON.parse_string(packet.get_string_from_utf8())
	if not doc is Dictionary or (doc as Dictionary).get("version") != float(VERSION):
		rejected += 1
		return null
	var header: Dictionary = doc
	var part: Array = header.get("part", [0, 1])
	var key := "%s/%d" % [header.get("node", ""), int(header.get("frame", -1))]
	if not _pending.has(key):
		_pending[key] = [_new_frame(header), PackedByteArray()]
	var entry: Array = _pending[key]
	var frame: WamtFrame = entry[0]
	var parts: PackedByteArray = entry[1]
	parts.resize(int(part[1]))
	parts[int(part[0])] = 1
	entry[1] = parts
	for person: Dictionary in header.get("people", []):
		_add_person(frame, person)
	if parts.count(1) < parts.size():
		_limit_pending()
		return null
	_pending.erase(key)
	_drop_older(frame)
	return frame


func _new_frame(header: Dictionary) -> WamtFrame:
	var frame := WamtFrame.new()
	frame.node = str(header.get("node", ""))
	frame.sequence = int(header.get("frame", -1))
	frame.time = float(header.get("time", 0.0))
	frame.users = int(header.get("users", 0))
	return frame


func _add_person(frame: WamtFrame, person: Dictionary) -> void:
	var pose := frame.pose_for(int(person["id"]))
	var span: Array = person["joints"]
	var first := int(span[0])
	var position: Array = person["position"]
	var rotation: Array = person["rotation"]
	var confidence: Array = person["confidence"]
	var rotation_confidence: Array = person["rotation_confidence"]
	for k in int(span[1]):
		var j := first + k
		if position[3 * k] != null:
			pose.positions[j] = Vector3(position[3 * k], position[3 * k + 1], position[3 * k + 2])
			pose.position_confidence[j] = confidence[k]
		if rotation[4 * k] != null:
			pose.rotations[j] = Quaternion(
				rotation[4 * k], rotation[4 * k + 1], rotation[4 * k + 2], rotation[4 * k + 3]
			).normalized()
			pose.rotation_confidence[j] = rotation_confidence[k]


## A complete frame makes every older unfinished frame of its node useless: UDP lost a part.
func _drop_older(frame: WamtFrame) -> void:
	for key: String in _pending.keys():
		var other: WamtFrame = (_pending[key] as Array)[0]
		if other.node == frame.node and other.sequence < frame.sequence:
			_pending.erase(key)


func _limit_pending() -> void:
	while _pending.size() > MAX_PENDING:
		_pending.erase(_pending.keys()[0])
