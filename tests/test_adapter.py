"""The adapter plug-in contract: spec parsing, entry-point discovery, option conversion."""

from __future__ import annotations

import inspect

import pytest

from wamt.adapter import Adapter, AdapterSpec, available_adapters, create_adapter, parse_adapter_spec
from wamt.adapters.osc import OscAdapter
from wamt.adapters.udp_json import UdpJsonAdapter
from wamt.errors import AdapterError


@pytest.mark.parametrize(
    ("text", "name", "options"),
    [
        ("osc", "osc", {}),
        ("osc:", "osc", {}),
        ("osc:port=9001", "osc", {"port": "9001"}),
        (" udp-json : host = 10.0.0.2 , port=7001 ", "udp-json", {"host": "10.0.0.2", "port": "7001"}),
        ("osc:port=1,,max_bytes=4096,", "osc", {"port": "1", "max_bytes": "4096"}),
        ("osc:host=a=b", "osc", {"host": "a=b"}),
        ("osc:port=1,port=2", "osc", {"port": "2"}),
    ],
)
def test_spec_parsing(text: str, name: str, options: dict[str, str]) -> None:
    assert parse_adapter_spec(text) == AdapterSpec(name, options)


@pytest.mark.parametrize(("text", "fragment"), [
    ("", "expected NAME"),
    (":port=1", "expected NAME"),
    ("osc:port", "'port' is not KEY=VALUE"),
    ("osc:=9000", "'=9000' is not KEY=VALUE"),
])
def test_malformed_specs_are_adapter_errors_quoting_the_spec(text: str, fragment: str) -> None:
    with pytest.raises(AdapterError, match=fragment) as caught:
        parse_adapter_spec(text)
    assert repr(text) in str(caught.value)


def test_builtin_adapters_are_discovered_through_entry_points() -> None:
    found = available_adapters()
    assert found["osc"] is OscAdapter
    assert found["udp-json"] is UdpJsonAdapter


@pytest.mark.parametrize("cls", [OscAdapter, UdpJsonAdapter])
def test_declared_options_match_the_constructor(cls: type) -> None:
    params = inspect.signature(cls).parameters
    assert [opt.name for opt in cls.options] == list(params)
    for opt in cls.options:
        assert params[opt.name].kind in (params[opt.name].POSITIONAL_OR_KEYWORD, params[opt.name].KEYWORD_ONLY)
        assert params[opt.name].default == opt.default
        assert opt.help
        assert opt.type(str(opt.default)) == opt.default
    assert params["host"].default == "127.0.0.1"


@pytest.mark.parametrize("cls", [OscAdapter, UdpJsonAdapter])
def test_builtin_adapters_satisfy_the_protocol(cls: type) -> None:
    assert isinstance(cls(), Adapter)


def test_create_adapter_converts_options() -> None:
    adapter = create_adapter(parse_adapter_spec("osc:host=127.0.0.1,port=9123,max_bytes=4096"))
    assert isinstance(adapter, OscAdapter)
    adapter = create_adapter(parse_adapter_spec("udp-json"))
    assert isinstance(adapter, UdpJsonAdapter)


def test_unknown_adapter_lists_the_installed_ones() -> None:
    with pytest.raises(AdapterError, match="unknown adapter 'vrpn'.*osc.*udp-json"):
        create_adapter(parse_adapter_spec("vrpn"))


def test_unknown_option_lists_the_valid_ones() -> None:
    with pytest.raises(AdapterError, match="unknown option 'prot'; options are: host, port, max_bytes"):
        create_adapter(parse_adapter_spec("osc:prot=9000"))


def test_unconvertible_value_names_option_value_and_type() -> None:
    with pytest.raises(AdapterError, match=r"option port='nine': expected int \(receiver UDP port\)"):
        create_adapter(parse_adapter_spec("udp-json:port=nine"))


def test_converted_but_invalid_value_is_rejected_by_the_adapter() -> None:
    with pytest.raises(AdapterError, match="port 99999 is out of range"):
        create_adapter(parse_adapter_spec("osc:port=99999"))
