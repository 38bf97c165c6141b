class_name WamtStream
extends Node
## The receiver autoload (``WamtReceiver``): listens for the wamt stream on a UDP port and keeps
## the latest pose of every person. With no configuration it reads udp-json on port 7000, the
## Python side's default; project settings wamt/receiver/format ("udp-json" or "osc", port 9000)
## and wamt/receiver/port (0 = the format's default) change that.

signal person_added(person: WamtPerson)
signal person_removed(person_id: int)
signal frame_received(frame: WamtFrame)

const FORMAT_SETTING := "wamt/receiver/format"
const PORT_SETTING := "wamt/receiver/port"
const DEFAULT_PORTS := {"udp-json": 7000, "osc": 9000}
## Without any complete frame for this long the sender has stopped: everyone is removed.
const SILENCE_S := 1.0
## Datagrams read per engine frame at most, so a flood cannot stall the game.
const MAX_PACKETS_PER_FRAME := 512

## Person id -> WamtPerson, the people of the latest complete frame.
var people: Dictionary = {}
var format := ""
var port := 0
## The latest complete frame and the engine frame (Engine.get_process_frames) that received it.
var last_frame: WamtFrame = null
var last_frame_process_frame := -1
var _socket := PacketPeerUDP.new()
var _decoder: RefCounted = null
var _last_frame_msec := 0


func _ready() -> void:
	# Before every other node, so avatars see this engine frame's data in their own update.
	process_priority = -1000
	var format_name := str(ProjectSettings.get_setting(FORMAT_SETTING, "udp-json"))
	listen(format_name, int(ProjectSettings.get_setting(PORT_SETTING, 0)))


func _exit_tree() -> void:
	_socket.close()


## Starts (or restarts) listening on 127.0.0.1 and every other interface; port 0 = default.
func listen(format_name: String, udp_port: int = 0) -> Error:
	if not DEFAULT_PORTS.has(format_name):
		push_error("wamt: unknown format %s (udp-json or osc)" % format_name)
		return ERR_INVALID_PARAMETER
	_socket.close()
	format = format_name
	port = udp_port if udp_port > 0 else int(DEFAULT_PORTS[format_name])
	_decoder = WamtJsonDecoder.new() if format == "udp-json" else WamtOscDecoder.new()
	var error := _socket.bind(port)
	if error != OK:
		push_warning("wamt: cannot listen on UDP port %d (%s)" % [port, error_string(error)])
	return error


## Datagrams that did not decode, over the life of the current listener.
func rejected_packets() -> int:
	if _decoder is WamtJsonDecoder:
		return (_decoder as WamtJsonDecoder).rejected
	return (_decoder as WamtOscDecoder).rejected


func _process(_delta: float) -> void:
	var received := false
	for i in mini(_socket.get_available_packet_count(), MAX_PACKETS_PER_FRAME):
		var frame := _decode(_socket.get_packet())
		if frame != null:
			last_frame = frame
			_apply(frame)
			received = true
	if received:
		last_frame_process_frame = Engine.get_process_frames()
		_last_frame_msec = Time.get_ticks_msec()
	elif not people.is_empty() and Time.get_ticks_msec() - _last_frame_msec > SILENCE_S * 1000.0:
		_remove_absent({})


func _decode(packet: PackedByteArray) -> WamtFrame:
	if _decoder is WamtJsonDecoder:
		return (_decoder as WamtJsonDecoder).push(packet)
	return (_decoder as WamtOscDecoder).push(packet)


func _apply(frame: WamtFrame) -> void:
	_remove_absent(frame.poses)
	for id: int in frame.poses:
		var person: WamtPerson = people.get(id)
		var added := person == null
		if added:
			person = WamtPerson.new(id)
			people[id] = person
		person.update(frame.poses[id], frame.sequence)
		if added:
			person_added.emit(person)
	frame_received.emit(frame)


func _remove_absent(present: Dictionary) -> void:
	for id: int in people.keys():
		if not present.has(id):
			people.erase(id)
			person_removed.emit(id)
