"""The osc adapter, checked byte by byte and against liblo's independent decoder (oscdump)."""

from __future__ import annotations

import struct
import time

import numpy as np
import pytest
from oscpeer import NTP_UNIX_OFFSET, Line, OscDump, free_udp_port

from frames import make_frame
from wamt.adapters.osc import MAX_UDP_PAYLOAD, OscAdapter, OscEncoder, joint_address
from wamt.errors import AdapterError
from wamt.joints import JOINT_NAMES, N_JOINTS
from wamt.pose import Frame


def expected_rows(frame: Frame, u: int) -> np.ndarray:
    """(joints, 9) values the adapter must send for user u, untracked joints neutral."""
    pos = np.where(frame.position_confidence[u, :, None] > 0, frame.positions[u], 0.0)
    rot = np.where(frame.rotation_confidence[u, :, None] > 0, frame.rotations[u], [0.0, 0.0, 0.0, 1.0])
    conf = np.stack((frame.position_confidence[u], frame.rotation_confidence[u]), axis=-1)
    return np.concatenate((pos, rot, conf), axis=-1)


def split_bundles(lines: list[Line]) -> list[list[Line]]:
    """Every bundle starts with its own /wamt/frame message."""
    bundles: list[list[Line]] = []
    for line in lines:
        if line.address == "/wamt/frame":
            bundles.append([])
        bundles[-1].append(line)
    return bundles


def check_frame(frame: Frame, lines: list[Line]) -> int:
    """Assert the lines are exactly the frame's messages; return how many bundles carried it."""
    bundles = split_bundles(lines)
    users = iter(range(frame.n_users))
    for bundle in bundles:
        head, *joints = bundle
        assert (head.types, head.args[:2]) == ("iid", [frame.sequence, frame.n_users])
        assert abs(head.args[2] - frame.timestamp) <= 1e-6
        assert len(joints) % N_JOINTS == 0
        for start in range(0, len(joints), N_JOINTS):
            u = next(users)
            user_lines = joints[start:start + N_JOINTS]
            user_id = int(frame.user_ids[u])
            assert [ln.address for ln in user_lines] == [
                f"/wamt/user/{user_id}/joint/{name}" for name in JOINT_NAMES
            ]
            assert {ln.types for ln in user_lines} == {"fffffffff"}
            got = np.array([ln.args for ln in user_lines])
            np.testing.assert_allclose(got, expected_rows(frame, u), rtol=0, atol=2e-5)
        for line in bundle:
            assert abs(line.unix_time - frame.timestamp) < 1e-3, "bundle timetag is not the frame time"
    assert next(users, None) is None, "users missing"
    return len(bundles)


def send(frame: Frame, oscdump: OscDump, **options) -> tuple[OscAdapter, list[Line]]:
    """Send one frame through a fresh adapter; return it and every message oscdump printed."""
    adapter = OscAdapter(port=oscdump.port, **options)
    adapter.open()
    try:
        adapter.send(frame)
    finally:
        adapter.close()
    bundles = len(OscEncoder(options.get("max_bytes", 8192)).encode(frame))
    return adapter, oscdump.messages(bundles + frame.n_users * N_JOINTS)


@pytest.mark.peer
@pytest.mark.parametrize("n_users", [0, 1, 3])
def test_oscdump_decodes_addresses_types_values_and_timetag(oscdump: OscDump, n_users: int) -> None:
    frame = make_frame(n_users, seed=n_users, timestamp=time.time() - 0.5, sequence=1234)
    adapter, lines = send(frame, oscdump)
    assert check_frame(frame, lines) == 1
    assert adapter.dropped == 0


@pytest.mark.peer
def test_timetag_is_the_frame_time_not_the_send_time(oscdump: OscDump) -> None:
    frame = make_frame(1, seed=8, timestamp=1_600_000_000.734)
    _, lines = send(frame, oscdump)
    assert abs(lines[0].unix_time - 1_600_000_000.734) < 1e-3
    check_frame(frame, lines)


@pytest.mark.peer
def test_big_frames_split_by_user_into_self_contained_bundles(oscdump: OscDump) -> None:
    frame = make_frame(30, seed=30, timestamp=time.time() - 1.0)
    adapter, lines = send(frame, oscdump)
    assert check_frame(frame, lines) == 10  # 3 users of about 2 kB each fill a default 8192-byte bundle
    assert adapter.dropped == 0


@pytest.mark.peer
def test_max_bytes_option_controls_the_split(oscdump: OscDump) -> None:
    frame = make_frame(5, seed=5, timestamp=time.time() - 1.0)
    one_user = OscEncoder().bundle_overhead + 3000  # room for one user's joints, not two
    _, lines = send(frame, oscdump, max_bytes=one_user)
    assert check_frame(frame, lines) == 5


def user_block_size(user_id: int) -> int:
    """Bytes of one user's 24 bundle elements: size, padded address, ',fffffffff' padded, 9 floats."""
    return sum(4 + 4 * (len(joint_address(user_id, n)) // 4 + 1) + 12 + 36 for n in JOINT_NAMES)


@pytest.mark.parametrize("max_bytes", [2600, 5000, 8192, 20000, MAX_UDP_PAYLOAD])
def test_bundles_respect_max_bytes_and_pack_users_greedily(max_bytes: int) -> None:
    frame = make_frame(30, seed=3)
    encoder = OscEncoder(max_bytes)
    bundles = encoder.encode(frame)
    ids = frame.user_ids.tolist()
    first = 0
    for bundle in bundles:
        users = bundle.count(b"/joint/head\x00")
        assert len(bundle) == encoder.bundle_overhead + sum(map(user_block_size, ids[first:first + users]))
        assert len(bundle) <= max_bytes
        first += users
        if first < len(ids):
            assert len(bundle) + user_block_size(ids[first]) > max_bytes, "the next user would have fitted"
    assert first == len(ids)
    assert (len(bundles) == 1) == (max_bytes == MAX_UDP_PAYLOAD)


def test_bundle_layout_to_the_byte() -> None:
    frame = make_frame(1, seed=2, timestamp=1_700_000_000.125, sequence=77)
    (bundle,) = OscEncoder().encode(frame)
    assert bundle[:8] == b"#bundle\x00"
    seconds, fraction = struct.unpack(">II", bundle[8:16])
    assert (seconds, fraction) == (1_700_000_000 + NTP_UNIX_OFFSET, 2**29)
    assert bundle[16:56] == (struct.pack(">i", 36) + b"/wamt/frame\x00,iid\x00\x00\x00\x00"
                             + struct.pack(">iid", 77, 1, 1_700_000_000.125))
    address = joint_address(int(frame.user_ids[0]), "head").encode()
    padded = address + b"\x00" * (4 - len(address) % 4)
    head = padded + b",fffffffff\x00\x00"
    values = struct.pack(">9f", *expected_rows(frame, 0)[0])
    assert bundle[56:60 + len(head) + 36] == struct.pack(">i", len(head) + 36) + head + values
    assert len(bundle) == 56 + user_block_size(int(frame.user_ids[0]))


def test_untracked_joints_are_sent_neutral_with_zero_confidence() -> None:
    frame = make_frame(1, seed=4)
    lost = np.flatnonzero(frame.position_confidence[0] == 0)
    assert lost.size and np.isnan(frame.positions[0, lost]).all()
    (bundle,) = OscEncoder().encode(frame)
    assert b"\x7f\xc0\x00\x00" not in bundle, "NaN must never reach the wire"
    for j in lost:
        address = joint_address(int(frame.user_ids[0]), JOINT_NAMES[j]).encode()
        at = bundle.index(address + b"\x00")
        args = bundle[at + 4 * (len(address) // 4 + 1) + 12:][:36]
        assert struct.unpack(">9f", args) == (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0)


def test_sequence_wraps_into_int32() -> None:
    frame = Frame.empty("n", 1_700_000_000.0, 2**31 + 5)
    (bundle,) = OscEncoder().encode(frame)
    assert struct.unpack(">ii", bundle[40:48]) == (5, 0)


def test_sending_to_nobody_neither_raises_nor_blocks_and_counts_drops(caplog) -> None:
    adapter = OscAdapter(port=free_udp_port())
    adapter.open()
    frame = make_frame(2, seed=1)
    started = time.monotonic()
    try:
        for _ in range(100):
            adapter.send(frame)
            if adapter.dropped >= 3:
                break
            time.sleep(0.005)
    finally:
        adapter.close()
    assert adapter.dropped >= 3
    assert time.monotonic() - started < 2.0
    warnings = [r for r in caplog.records if r.levelname == "WARNING" and "dropped" in r.getMessage()]
    assert len(warnings) == 1, "drop warnings must be rate-limited"


def test_bad_host_is_an_adapter_error_naming_it() -> None:
    adapter = OscAdapter(host="bad host!.invalid")
    with pytest.raises(AdapterError, match="bad host!.invalid"):
        adapter.open()


@pytest.mark.parametrize("max_bytes", [100, MAX_UDP_PAYLOAD + 1])
def test_max_bytes_out_of_range_is_rejected(max_bytes: int) -> None:
    with pytest.raises(AdapterError, match=f"max_bytes={max_bytes}"):
        OscAdapter(max_bytes=max_bytes)


def test_port_out_of_range_is_rejected() -> None:
    with pytest.raises(AdapterError, match="port 70000"):
        OscAdapter(port=70000)


def test_oscdump_line_parser_converts_ntp_hex_to_unix_time() -> None:
    line = Line.parse("e8fe6f80.20000000 /a if 1 0.5")
    assert (line.unix_time, line.address, line.types, line.args) == (1_700_000_000.125, "/a", "if", [1, 0.5])
