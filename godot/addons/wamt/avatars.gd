class_name WamtAvatars
extends Node3D
## One avatar per tracked person, added when a person appears and removed when they leave.
##
## This node is the tracking space: wamt's world origin, floor and axes sit at its transform.
## ``avatar_scene`` must contain a WamtSkeletonDriver or WamtStickFigure (or a WamtMannequin); each
## gets the person's id. Without a scene, a WamtMannequin is used.

signal avatar_added(avatar: Node3D, person_id: int)
signal avatar_removed(person_id: int)

@export var avatar_scene: PackedScene = null
## Adds a WamtStickFigure beside every avatar.
@export var show_stick_figures := false

## Person id -> avatar node.
var avatars: Dictionary = {}


func _ready() -> void:
	var stream := get_node_or_null("/root/WamtReceiver") as WamtStream
	if stream == null:
		push_warning("wamt: the WamtReceiver autoload is missing: enable the wamt plugin")
		return
	stream.person_added.connect(_on_person_added)
	stream.person_removed.connect(_on_person_removed)
	for person: WamtPerson in stream.people.values():
		_on_person_added(person)


func _on_person_added(person: WamtPerson) -> void:
	var avatar: Node3D = WamtMannequin.new() if avatar_scene == null else avatar_scene.instantiate()
	avatar.name = "Person%d" % person.id
	if show_stick_figures:
		avatar.add_child(WamtStickFigure.new())
	_assign(avatar, person.id)
	add_child(avatar)
	avatars[person.id] = avatar
	avatar_added.emit(avatar, person.id)


func _on_person_removed(person_id: int) -> void:
	var avatar: Node3D = avatars.get(person_id)
	if avatar == null:
		return
	avatars.erase(person_id)
	avatar.queue_free()
	avatar_removed.emit(person_id)


static func _assign(node: Node, person_id: int) -> void:
	if node is WamtMannequin:
		(node as WamtMannequin).person_id = person_id
	elif node is WamtSkeletonDriver:
		(node as WamtSkeletonDriver).person_id = person_id
	elif node is WamtStickFigure:
		(node as WamtStickFigure).person_id = person_id
	for child in node.get_children():
		_assign(child, person_id)
