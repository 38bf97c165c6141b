"""udp-json:profile=openptrack: OpenPTrack's pose tracks and heartbeat, without its framing faults."""

from __future__ import annotations

import json
import socket

import numpy as np
import pytest

from frames import decode, make_frame, make_worst_case_frame
from wamt.adapters.axes import AXES
from wamt.adapters.openptrack import HEARTBEAT_PERIOD_S, JOINTS, MAX_DATAGRAM, OpenPTrackEncoder
from wamt.adapters.udp_json import UdpJsonAdapter
from wamt.joints import joint_index
from wamt.pose import Frame


def tracks(datagrams: list[bytes]) -> list[dict]:
    return [t for d in datagrams for t in decode(d).get("pose_tracks", [])]


@pytest.mark.parametrize("frame", [make_frame(8, seed=2), make_worst_case_frame(8)], ids=["8", "worst 8"])
def test_each_datagram_is_one_small_strict_json_document_with_every_joint(frame: Frame) -> None:
    datagrams = OpenPTrackEncoder().encode(frame)
    for datagram in datagrams:
        assert len(datagram) <= MAX_DATAGRAM
        assert b"nan" not in datagram.lower() and b"null" not in datagram
        decode(datagram)
    got = tracks(datagrams)
    assert [t["id"] for t in got] == frame.user_ids.tolist()
    for u, track in enumerate(got):
        assert list(track["joints"]) == [name for name, _ in JOINTS]
        for name, joint in JOINTS:
            j = joint_index(joint)
            value = track["joints"][name]
            assert value["confidence"] == pytest.approx(frame.position_confidence[u, j], abs=0.005)
            expected = AXES["z-up"].positions(frame.positions[u, j]) if value["confidence"] else np.zeros(3)
            np.testing.assert_allclose([value["x"], value["y"], value["z"]], expected, atol=5e-4)


def test_positions_are_z_up_and_header_carries_the_frame_time() -> None:
    frame = make_frame(1, seed=5, timestamp=1_700_000_000.25, sequence=77)
    doc = decode(OpenPTrackEncoder().encode(frame)[0])
    assert doc["header"] == {"seq": 77, "stamp": {"sec": 1_700_000_000, "nsec": 250_000_000}, "frame_id": "world"}
    neck = doc["pose_tracks"][0]["joints"]["NECK"]
    x, y, z = frame.positions[0, joint_index("neck")]
    assert (neck["x"], neck["y"], neck["z"]) == pytest.approx((x, -z, y), abs=5e-4)


def test_heartbeat_every_quarter_second_lists_alive_ids() -> None:
    encoder = OpenPTrackEncoder()
    frame = make_frame(3, seed=1)
    beats = []
    for k in range(31):  # one second at 30 Hz
        moved = Frame.from_arrays("n", 100.0 + k / 30, k, frame.user_ids, frame.positions, frame.rotations,
                                  frame.position_confidence, frame.rotation_confidence)
        beats += [d for d in map(decode, encoder.encode(moved)) if d["header"]["frame_id"] == "heartbeat"]
    assert len(beats) == int(1 / HEARTBEAT_PERIOD_S) + 1
    assert beats[0]["alive_IDs"] == frame.user_ids.tolist()
    assert beats[0]["max_ID"] == int(frame.user_ids.max())
    ages = tracks(encoder.encode(Frame.from_arrays(
        "n", 101.5, 99, frame.user_ids, frame.positions, frame.rotations, frame.position_confidence,
        frame.rotation_confidence)))
    assert [t["age"] for t in ages] == [1.5] * 3


def test_nobody_is_an_empty_track_list() -> None:
    (doc, beat) = map(decode, OpenPTrackEncoder().encode(Frame.empty("n", 5.0, 1)))
    assert doc["pose_tracks"] == [] and beat["alive_IDs"] == []


def test_adapter_sends_to_a_real_socket_on_the_openptrack_port_by_default() -> None:
    assert UdpJsonAdapter(profile="openptrack")._sender._port == 21234
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        sock.settimeout(5.0)
        adapter = UdpJsonAdapter(port=sock.getsockname()[1], profile="openptrack")
        adapter.open()
        try:
            adapter.send(make_frame(2, seed=3))
        finally:
            adapter.close()
        first = json.loads(sock.recv(65536))
    assert len(first["pose_tracks"]) >= 1
