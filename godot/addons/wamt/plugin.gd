@tool
extends EditorPlugin
## Registers the receiver autoload and its project settings while the addon is enabled.

const AUTOLOAD_NAME := "WamtReceiver"
const AUTOLOAD_PATH := "res://addons/wamt/receiver.gd"


func _enable_plugin() -> void:
	add_autoload_singleton(AUTOLOAD_NAME, AUTOLOAD_PATH)
	var formats := "udp-json,osc"
	_add_setting(WamtStream.FORMAT_SETTING, "udp-json", TYPE_STRING, PROPERTY_HINT_ENUM, formats)
	_add_setting(WamtStream.PORT_SETTING, 0, TYPE_INT, PROPERTY_HINT_RANGE, "0,65535")
	ProjectSettings.save()


func _disable_plugin() -> void:
	remove_autoload_singleton(AUTOLOAD_NAME)


func _add_setting(name: String, value: Variant, type: int, hint: int, hint_string: String) -> void:
	if not ProjectSettings.has_setting(name):
		ProjectSettings.set_setting(name, value)
	ProjectSettings.set_initial_value(name, value)
	ProjectSettings.add_property_info(
		{"name": name, "type": type, "hint": hint, "hint_string": hint_string}
	)
