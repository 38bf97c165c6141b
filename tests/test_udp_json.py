"""The udp-json adapter: document size, schema, precision, reassembly, and real sockets."""

from __future__ import annotations

import json
import socket
import time
from pathlib import Path

import jsonschema
import numpy as np
import pytest

from frames import as_array, decode, make_frame, make_worst_case_frame, reassemble
from wamt.adapters.udp_json import DECIMALS, MAX_DATAGRAM, UdpJsonAdapter, encode_frame
from wamt.errors import AdapterError
from wamt.pose import Frame

SCHEMA = json.loads((Path(__file__).parent.parent / "docs" / "frame.schema.json").read_text())
VALIDATOR = jsonschema.Draft202012Validator(SCHEMA)

FRAMES = {
    "empty": lambda: Frame.empty("node-a", 1_700_000_000.5, 7),
    "1 user": lambda: make_frame(1, seed=1),
    "4 users": lambda: make_frame(4, seed=4),
    "30 users": lambda: make_frame(30, seed=30),
    "worst 1": lambda: make_worst_case_frame(1),
    "worst 4": lambda: make_worst_case_frame(4, seed=2),
    "worst 30": lambda: make_worst_case_frame(30, seed=3),
}


def assert_matches(frame: Frame, decoded: dict) -> None:
    assert decoded["users"] == frame.n_users
    assert abs(decoded["time"] - frame.timestamp) <= 0.5e-6
    assert sorted(decoded["people"]) == sorted(frame.user_ids.tolist())
    for u, user_id in enumerate(frame.user_ids.tolist()):
        person = decoded["people"][user_id]
        for field, expected, width in (
            ("position", frame.positions[u], 3),
            ("rotation", frame.rotations[u], 4),
            ("confidence", frame.position_confidence[u][:, None], 1),
            ("rotation_confidence", frame.rotation_confidence[u][:, None], 1),
        ):
            got = as_array(person[field], width)
            np.testing.assert_array_equal(np.isnan(got), np.isnan(expected), err_msg=field)
            tolerance = 0.5 * 10.0 ** -DECIMALS[field] + 1e-12
            np.testing.assert_allclose(got, expected, rtol=0, atol=tolerance, equal_nan=True, err_msg=field)


@pytest.mark.parametrize("name", FRAMES)
def test_every_datagram_is_small_valid_and_faithful(name: str) -> None:
    frame = FRAMES[name]()
    datagrams = encode_frame(frame)
    assert datagrams
    for datagram in datagrams:
        assert len(datagram) <= MAX_DATAGRAM
        assert b"NaN" not in datagram and b"Infinity" not in datagram
        VALIDATOR.validate(decode(datagram))
    decoded = reassemble([decode(d) for d in datagrams])
    assert list(decoded) == [(frame.cell, frame.sequence)]
    assert_matches(frame, decoded[(frame.cell, frame.sequence)])


def test_documents_are_compact_with_keys_in_documented_order() -> None:
    text = encode_frame(make_frame(1, seed=5))[0].decode()
    doc = decode(text.encode())
    assert list(doc) == ["version", "node", "frame", "time", "users", "part", "people"]
    assert list(doc["people"][0]) == ["id", "joints", "position", "rotation", "confidence",
                                      "rotation_confidence"]
    assert ", " not in text and ": " not in text
    assert text.startswith('{"version":1,"node":"node-a","frame":42,"time":1700000000.125000,')


def test_empty_frame_is_one_document_with_no_people() -> None:
    (datagram,) = encode_frame(Frame.empty("hall", 1_700_000_000.25, 3))
    assert decode(datagram) == {"version": 1, "node": "hall", "frame": 3, "time": 1700000000.25,
                                "users": 0, "part": [0, 1], "people": []}


def test_worst_case_person_is_split_into_consecutive_ranges_with_one_id() -> None:
    frame = make_worst_case_frame(1)
    docs = [decode(d) for d in encode_frame(frame)]
    objects = [obj for doc in docs for obj in doc["people"]]
    assert len(objects) >= 2, "a fully tracked worst-case person cannot fit one datagram"
    assert {obj["id"] for obj in objects} == {int(frame.user_ids[0])}
    assert [doc["users"] for doc in docs] == [1] * len(docs)


def test_people_are_packed_greedily() -> None:
    frame = make_frame(30, seed=9)
    datagrams = encode_frame(frame)
    people = [doc["people"] for doc in map(decode, datagrams)]
    # The packer reserves room for the widest "part" digits: 3 each for up to 720 parts.
    slack = 2 * 3
    for this, following in zip(datagrams, people[1:]):
        first = json.dumps(following[0], separators=(",", ":")).encode()
        assert len(this) + 1 + len(first) > MAX_DATAGRAM - slack, "the next object would have fitted"


def test_non_ascii_node_name_is_escaped_and_counted_in_bytes() -> None:
    frame = make_frame(4, seed=6, cell="zürich-Ω")
    datagrams = encode_frame(frame)
    assert all(len(d) <= MAX_DATAGRAM for d in datagrams)
    assert {decode(d)["node"] for d in datagrams} == {"zürich-Ω"}


def test_absurdly_long_node_name_is_an_adapter_error_naming_it() -> None:
    frame = make_frame(1, cell="x" * 1400)
    with pytest.raises(AdapterError, match="node 'xxx"):
        encode_frame(frame)


def _receiver() -> socket.socket:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(2.0)
    return sock


def test_adapter_delivers_every_datagram_to_a_real_socket() -> None:
    frames = [make_frame(n, seed=n, sequence=100 + n) for n in (0, 1, 4, 30)]
    expected = sum(len(encode_frame(f)) for f in frames)
    with _receiver() as receiver:
        adapter = UdpJsonAdapter(port=receiver.getsockname()[1])
        adapter.open()
        try:
            for frame in frames:
                adapter.send(frame)
            received = [receiver.recv(65536) for _ in range(expected)]
        finally:
            adapter.close()
    assert adapter.dropped == 0
    decoded = reassemble([decode(d) for d in received])
    for frame in frames:
        assert_matches(frame, decoded[(frame.cell, frame.sequence)])


def test_sending_to_nobody_neither_raises_nor_blocks_and_counts_drops() -> None:
    with _receiver() as probe:
        port = probe.getsockname()[1]  # free once the probe closes: nobody listens there
    adapter = UdpJsonAdapter(port=port)
    adapter.open()
    frame = make_frame(1)
    started = time.monotonic()
    try:
        for _ in range(50):
            adapter.send(frame)
            if adapter.dropped:
                break
            time.sleep(0.01)
    finally:
        adapter.close()
    assert adapter.dropped > 0
    assert time.monotonic() - started < 2.0


def test_bad_host_is_an_adapter_error_naming_it() -> None:
    adapter = UdpJsonAdapter(host="no-such-host.invalid")
    with pytest.raises(AdapterError, match="no-such-host.invalid"):
        adapter.open()


@pytest.mark.parametrize("port", [65536, -1])
def test_out_of_range_port_is_rejected(port: int) -> None:
    with pytest.raises(AdapterError, match=f"port {port}"):
        UdpJsonAdapter(port=port)


def test_port_0_means_the_profile_s_port_and_unknown_profiles_are_named() -> None:
    assert UdpJsonAdapter()._sender._port == 7000
    with pytest.raises(AdapterError, match="unknown profile 'opt'; choose one of: wamt, openptrack"):
        UdpJsonAdapter(profile="opt")


def _json_blocks(markdown: str) -> list[str]:
    return [block.split("```", 1)[0].strip() for block in markdown.split("```json")[1:]]


def test_documented_examples_are_valid_and_match_the_encoder() -> None:
    blocks = _json_blocks((Path(__file__).parent.parent / "docs" / "json.md").read_text())
    assert len(blocks) == 2
    for block in blocks:
        VALIDATOR.validate(decode(block.encode()))
    frame = make_frame(1, seed=11, timestamp=1_700_000_000.125, sequence=1234, cell="hall")
    assert encode_frame(frame) == [blocks[0].encode()]


@pytest.mark.parametrize("change", [
    lambda d: d.pop("part"),
    lambda d: d.update(version=2),
    lambda d: d.update(part=[0, 0]),
    lambda d: d["people"][0].update(joints=[24, 1]),
    lambda d: d["people"][0]["confidence"].__setitem__(0, None),
    lambda d: d["people"][0].update(extra=1),
])
def test_schema_rejects_malformed_documents(change) -> None:
    doc = decode(encode_frame(make_frame(1, seed=12))[0])
    change(doc)
    assert not VALIDATOR.is_valid(doc)
