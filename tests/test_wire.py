"""The binary wire format: exact enough, small enough, and a decoder that refuses every bad message."""

from __future__ import annotations

import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from frames import make_frame
from wamt import quaternion
from wamt.errors import FrameError
from wamt.joints import N_JOINTS
from wamt.pose import Frame
from wamt.wire import HEADER_BYTES, MAX_USERS, USER_BYTES, WIRE_VERSION, decode_frame, encode_frame

MAX_POSITION_ERROR_M = 1e-4
MAX_ROTATION_ERROR_DEG = 0.01


def full_pose(n_users: int) -> tuple[np.ndarray, np.ndarray]:
    """Positions and rotations of ``n_users`` posed people with every joint filled in."""
    f = make_frame(n_users, seed=1)
    rotations = np.where(np.isnan(f.rotations), quaternion.IDENTITY, f.rotations)
    return np.nan_to_num(f.positions), rotations


def assert_close(sent: Frame, got: Frame) -> None:
    assert got.cell == sent.cell and got.sequence == sent.sequence and got.timestamp == sent.timestamp
    np.testing.assert_array_equal(got.user_ids, sent.user_ids)
    np.testing.assert_array_equal(np.isnan(got.positions), np.isnan(sent.positions))
    np.testing.assert_array_equal(np.isnan(got.rotations), np.isnan(sent.rotations))
    if sent.n_users:
        assert np.nanmax(np.abs(got.positions - sent.positions), initial=0.0) <= MAX_POSITION_ERROR_M
        angles = np.degrees(quaternion.angle_between(sent.rotations, got.rotations))
        assert np.nanmax(angles, initial=0.0) <= MAX_ROTATION_ERROR_DEG
    # Steps of 1/200; a positive confidence below one step is sent as one step.
    np.testing.assert_allclose(got.position_confidence, sent.position_confidence, atol=0.005)
    np.testing.assert_allclose(got.rotation_confidence, sent.rotation_confidence, atol=0.005)
    np.testing.assert_allclose(got.weights, sent.weights, atol=1 / 512)


def test_round_trip_is_within_a_tenth_of_a_millimetre_and_a_hundredth_of_a_degree():
    sent = make_frame(5, seed=3)
    assert_close(sent, decode_frame(encode_frame(sent)))


def test_tracker_confidences_and_integer_weights_survive_exactly():
    positions, rotations = full_pose(2)
    conf = np.tile([0.0, 0.5, 1.0], 16)[:N_JOINTS]
    frame = Frame.from_arrays(
        "cell-a", 1.0, 7, np.array([1, 9]), positions, rotations,
        np.stack([conf, conf[::-1]]), weights=np.stack([conf * 6, conf * 250]),
    )
    got = decode_frame(encode_frame(frame))
    np.testing.assert_array_equal(got.position_confidence, frame.position_confidence)
    np.testing.assert_array_equal(got.weights, frame.weights)


def test_one_person_costs_at_most_512_bytes():
    empty = len(encode_frame(Frame.empty("hall", 1.0, 1)))
    full = len(encode_frame(make_frame(10, cell="hall")))
    assert (full - empty) / 10 == USER_BYTES <= 512
    assert empty == HEADER_BYTES + len("hall")


def test_empty_frame_round_trips():
    got = decode_frame(encode_frame(Frame.empty("foyer", 1_700_000_000.5, 2**64 - 1)))
    assert got.is_empty and got.sequence == 2**64 - 1 and got.cell == "foyer"


def test_a_faint_but_positive_confidence_stays_tracked():
    positions, rotations = full_pose(1)
    conf = np.full((1, N_JOINTS), 1e-6)
    frame = Frame.from_arrays("c", 1.0, 1, np.array([1]), positions, rotations, conf)
    got = decode_frame(encode_frame(frame))
    assert np.all(got.position_confidence > 0) and not np.any(np.isnan(got.positions))


@pytest.mark.parametrize(
    "change, problem",
    [
        (lambda f: {"positions": f.positions + 900.0}, "exceeds"),
        (lambda f: {"weights": f.weights + 300.0}, "weight"),
        (lambda f: {"user_ids": -f.user_ids}, "user ids"),
    ],
)
def test_encoder_refuses_values_the_format_cannot_carry(change, problem):
    f = make_frame(1)
    fields = {
        "cell": f.cell, "timestamp": f.timestamp, "sequence": f.sequence, "user_ids": f.user_ids,
        "positions": f.positions, "rotations": f.rotations, "position_confidence": f.position_confidence,
        "rotation_confidence": f.rotation_confidence, "weights": f.weights,
    }
    with pytest.raises(FrameError, match=problem):
        encode_frame(Frame.from_arrays(**{**fields, **change(f)}))


def test_encoder_refuses_too_many_users():
    with pytest.raises(FrameError, match="users"):
        encode_frame(make_frame(MAX_USERS + 1))


def _header(data: bytes, **fields) -> bytes:
    names = ("magic", "version", "flags", "sequence", "timestamp", "users", "name_len")
    values = dict(zip(names, struct.unpack_from("<2sBBQdHB", data)))
    values.update(fields)
    return struct.pack("<2sBBQdHB", *values.values()) + data[HEADER_BYTES:]


@pytest.mark.parametrize(
    "fields, problem",
    [
        ({"magic": b"XX"}, "magic"),
        ({"version": WIRE_VERSION + 1}, "version"),
        ({"flags": 1}, "flags"),
        ({"timestamp": float("nan")}, "timestamp"),
        ({"timestamp": float("inf")}, "timestamp"),
        ({"users": 3}, "need"),
        ({"users": MAX_USERS + 1}, "limit"),
        ({"name_len": 0}, "need"),
    ],
)
def test_decoder_names_what_is_wrong_with_the_header(fields, problem):
    data = encode_frame(make_frame(2))
    with pytest.raises(FrameError, match=problem):
        decode_frame(_header(data, **fields))


def _user_offset(data: bytes) -> int:
    return HEADER_BYTES + data[HEADER_BYTES - 1]


def test_decoder_refuses_a_confidence_above_one():
    data = bytearray(encode_frame(make_frame(1)))
    # Position confidences follow id (4), positions (24*9) and rotations (24*8).
    data[_user_offset(bytes(data)) + 4 + N_JOINTS * 17] = 201
    with pytest.raises(FrameError, match="above 1"):
        decode_frame(bytes(data))


def test_decoder_refuses_a_tracked_joint_with_a_zero_rotation():
    frame = make_frame(1)
    data = bytearray(encode_frame(frame))
    start = _user_offset(bytes(data)) + 4 + N_JOINTS * 9
    tracked = int(np.flatnonzero(frame.rotation_confidence[0] > 0)[0])
    data[start + tracked * 8:start + tracked * 8 + 8] = bytes(8)
    with pytest.raises(FrameError, match="unit quaternion"):
        decode_frame(bytes(data))


def test_decoder_refuses_duplicate_users_and_bad_names():
    data = encode_frame(make_frame(2))
    user = _user_offset(data)
    twin = data[:user] + data[user:user + USER_BYTES] * 2
    with pytest.raises(FrameError, match="unique"):
        decode_frame(twin)
    with pytest.raises(FrameError, match="UTF-8"):
        decode_frame(data[:HEADER_BYTES] + b"\xff" + data[HEADER_BYTES + 1:])


def assert_valid_or_refused(data: bytes) -> None:
    """Every message either decodes into a frame that keeps the pose conventions or raises FrameError."""
    try:
        frame = decode_frame(data)
    except FrameError as err:
        assert str(err).startswith("wire: ")
        return
    tracked = frame.position_confidence > 0
    assert np.all(np.isfinite(frame.positions[tracked])) and np.all(np.isnan(frame.positions[~tracked]))
    assert np.all((frame.position_confidence <= 1) & (frame.rotation_confidence <= 1))
    assert np.isfinite(frame.timestamp) and len(np.unique(frame.user_ids)) == frame.n_users


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=2 * USER_BYTES + 64))
def test_random_bytes_are_refused_or_decoded_into_a_valid_frame(data):
    assert_valid_or_refused(data)


@settings(max_examples=200, deadline=None)
@given(st.integers(0, 4), st.data())
def test_truncated_messages_are_refused(n_users, data):
    message = encode_frame(make_frame(n_users, seed=n_users))
    cut = data.draw(st.integers(0, len(message) - 1))
    with pytest.raises(FrameError):
        decode_frame(message[:cut])


@settings(max_examples=300, deadline=None)
@given(st.integers(0, 3), st.data())
def test_mutated_messages_are_refused_or_decoded_into_a_valid_frame(n_users, data):
    message = bytearray(encode_frame(make_frame(n_users, seed=n_users)))
    flips = data.draw(st.lists(st.tuples(st.integers(0, len(message) - 1), st.integers(0, 255)), max_size=8))
    for index, value in flips:
        message[index] = value
    extra = data.draw(st.binary(max_size=8))
    assert_valid_or_refused(bytes(message) + extra)


_unit = st.floats(-1.0, 1.0, allow_nan=False)


@settings(max_examples=100, deadline=None)
@given(
    hnp.arrays(np.float64, (2, N_JOINTS, 3), elements=st.floats(-800.0, 800.0, allow_nan=False)),
    hnp.arrays(np.float64, (2, N_JOINTS, 4), elements=_unit),
    hnp.arrays(np.float64, (2, N_JOINTS), elements=st.sampled_from([0.0, 0.5, 1.0, 0.3, 0.001])),
    hnp.arrays(np.float64, (2, N_JOINTS), elements=st.floats(0.0, 255.0, allow_nan=False)),
    st.floats(0.0, 4e9, allow_nan=False),
)
def test_any_sendable_frame_round_trips_within_tolerance(positions, rotations, conf, weights, timestamp):
    norms = np.linalg.norm(rotations, axis=-1, keepdims=True)
    rotations = np.where(norms > 1e-3, rotations / np.maximum(norms, 1e-12), quaternion.IDENTITY)
    sent = Frame.from_arrays("cell-x", timestamp, 5, np.array([3, 4]), positions, rotations, conf, conf[::-1],
                             weights)
    assert_close(sent, decode_frame(encode_frame(sent)))
