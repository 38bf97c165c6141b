"""The adapter plug-in contract: spec parsing, entry-point discovery, option conversion."""

from __future__ import annotations

import inspect

import pytest

from frames import make_frame
from wamt.adapter import (
    Adapter,
    AdapterSpec,
    RateLimited,
    available_adapters,
    create_adapter,
    parse_adapter_spec,
)
from wamt.adapters.osc import OscAdapter
from wamt.adapters.udp_json import UdpJsonAdapter
from wamt.adapters.vrpn import VrpnAdapter
from wamt.adapters.websocket import WebSocketAdapter
from wamt.errors import AdapterError
from wamt.pose import Frame

ALL = [OscAdapter, UdpJsonAdapter, VrpnAdapter, WebSocketAdapter]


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
    assert found["vrpn"] is VrpnAdapter
    assert found["websocket"] is WebSocketAdapter


@pytest.mark.parametrize("cls", ALL)
def test_declared_options_match_the_constructor(cls: type) -> None:
    params = inspect.signature(cls).parameters
    assert [opt.name for opt in cls.options] == list(params)
    for opt in cls.options:
        assert params[opt.name].kind in (params[opt.name].POSITIONAL_OR_KEYWORD, params[opt.name].KEYWORD_ONLY)
        assert params[opt.name].default == opt.default
        assert opt.help
        assert opt.type(str(opt.default)) == opt.default
    assert params["host"].default == "127.0.0.1"


@pytest.mark.parametrize("cls", ALL)
def test_builtin_adapters_satisfy_the_protocol(cls: type) -> None:
    assert isinstance(cls(), Adapter)


def test_create_adapter_converts_options() -> None:
    adapter = create_adapter(parse_adapter_spec("osc:host=127.0.0.1,port=9123,max_bytes=4096"))
    assert isinstance(adapter, OscAdapter)
    adapter = create_adapter(parse_adapter_spec("udp-json"))
    assert isinstance(adapter, UdpJsonAdapter)


def test_unknown_adapter_lists_the_installed_ones() -> None:
    with pytest.raises(AdapterError, match="unknown adapter 'vrpm'.*osc.*udp-json.*vrpn.*websocket"):
        create_adapter(parse_adapter_spec("vrpm"))


def test_unknown_option_lists_the_valid_ones_and_the_common_rate() -> None:
    with pytest.raises(AdapterError, match="unknown option 'prot'; options are: host, port, profile, .*, rate"):
        create_adapter(parse_adapter_spec("osc:prot=9000"))


def test_unconvertible_value_names_option_value_and_type() -> None:
    with pytest.raises(AdapterError, match=r"option port='nine': expected int \(receiver UDP port"):
        create_adapter(parse_adapter_spec("udp-json:port=nine"))


def test_converted_but_invalid_value_is_rejected_by_the_adapter() -> None:
    with pytest.raises(AdapterError, match="port 99999 is out of range"):
        create_adapter(parse_adapter_spec("osc:port=99999"))


def test_rate_option_wraps_any_adapter_and_keeps_a_grid_of_frame_times() -> None:
    sent: list[float] = []

    class Recorder:
        def open(self) -> None: ...

        def send(self, frame: Frame) -> None:
            sent.append(frame.timestamp)

        def close(self) -> None: ...

    limited = RateLimited(Recorder(), 10.0)
    for k in range(61):  # two seconds at 30 Hz
        limited.send(Frame.empty("n", 100.0 + k / 30, k))
    assert len(sent) == 21 and limited.skipped == 40
    assert sent[:3] == pytest.approx([100.0, 100.1, 100.2])
    limited.send(Frame.empty("n", 200.0, 99))  # after a pause the grid restarts
    assert sent[-1] == 200.0


@pytest.mark.parametrize("name", ["osc", "udp-json", "vrpn", "websocket"])
def test_every_adapter_accepts_rate(name: str) -> None:
    adapter = create_adapter(parse_adapter_spec(f"{name}:rate=15"))
    assert isinstance(adapter, RateLimited) and adapter.period_s == pytest.approx(1 / 15)
    assert isinstance(adapter, Adapter)
    assert not isinstance(create_adapter(parse_adapter_spec(f"{name}:rate=0")), RateLimited)


@pytest.mark.parametrize("value", ["-1", "nan", "fast"])
def test_bad_rate_is_rejected(value: str) -> None:
    with pytest.raises(AdapterError, match=f"option rate='{value}'"):
        create_adapter(parse_adapter_spec(f"osc:rate={value}"))


def test_rate_limited_adapter_really_sends_fewer_frames() -> None:
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        sock.settimeout(0.5)
        adapter = create_adapter(parse_adapter_spec(f"udp-json:port={sock.getsockname()[1]},rate=5"))
        adapter.open()
        try:
            for k in range(30):
                adapter.send(make_frame(0, timestamp=100.0 + k / 30, sequence=k))
        finally:
            adapter.close()
        frames = []
        while True:
            try:
                frames.append(sock.recv(2048))
            except TimeoutError:
                break
    assert len(frames) == 5
