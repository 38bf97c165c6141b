"""The wire format of one frame: a versioned, compact binary encoding (docs/wire-format.md).

A message is a fixed header, the producer's name, then one fixed-size record per user (508 bytes for
24 joints). Positions are integers of 0.1 mm, rotations four int16 components, confidences steps of
1/200 and weights steps of 1/256, so decoding is within 0.05 mm and 0.004 degrees of what was sent.
The decoder checks every length, count and number and raises :class:`FrameError` naming the problem.
"""

from __future__ import annotations

import struct

import numpy as np

from .errors import FrameError
from .joints import N_JOINTS
from .pose import Frame

__all__ = [
    "WIRE_VERSION", "MAGIC", "MAX_USERS", "USER_BYTES", "HEADER_BYTES", "encode_frame", "decode_frame",
]

MAGIC = b"WF"
WIRE_VERSION = 1
#: Frames with more users are refused: bounds the size of one message (~32 kB).
MAX_USERS = 64
MAX_NAME_BYTES = 255

POSITION_STEP_M = 1e-4
ROTATION_SCALE = 32767.0
CONFIDENCE_STEPS = 200.0
WEIGHT_STEPS = 256.0
_INT24_MAX = 2**23 - 1
MAX_POSITION_M = _INT24_MAX * POSITION_STEP_M
MAX_WEIGHT = 65535 / WEIGHT_STEPS
MAX_USER_ID = 2**32 - 1

# magic, version, flags, sequence, timestamp (Unix s), users, name length; the name follows.
_HEADER = struct.Struct("<2sBBQdHB")
HEADER_BYTES = _HEADER.size
_USER = np.dtype(
    [
        ("id", "<u4"),
        ("position", "u1", (N_JOINTS, 3, 3)),  # int24 little-endian, units of POSITION_STEP_M
        ("rotation", "<i2", (N_JOINTS, 4)),  # x, y, z, w times ROTATION_SCALE
        ("position_confidence", "u1", (N_JOINTS,)),  # times CONFIDENCE_STEPS
        ("rotation_confidence", "u1", (N_JOINTS,)),
        ("weight", "<u2", (N_JOINTS,)),  # times WEIGHT_STEPS
    ]
)
USER_BYTES = _USER.itemsize


def encode_frame(frame: Frame) -> bytes:
    """The wire bytes of ``frame``; raises FrameError for values the format cannot carry."""
    name = frame.cell.encode("utf-8")
    if not 0 < len(name) <= MAX_NAME_BYTES:
        raise FrameError(f"wire: cell name must be 1..{MAX_NAME_BYTES} UTF-8 bytes, got {len(name)}")
    if frame.n_users > MAX_USERS:
        raise FrameError(f"wire: {frame.n_users} users in one frame; at most {MAX_USERS} can be sent")
    if not 0 <= frame.sequence < 2**64:
        raise FrameError(f"wire: sequence {frame.sequence} outside 0..2**64-1")
    header = _HEADER.pack(MAGIC, WIRE_VERSION, 0, frame.sequence, frame.timestamp, frame.n_users, len(name))
    return header + name + _encode_users(frame).tobytes()


def _encode_users(frame: Frame) -> np.ndarray:
    ids = frame.user_ids
    if ids.size and (ids.min() < 0 or ids.max() > MAX_USER_ID):
        raise FrameError(f"wire: user ids must lie in 0..{MAX_USER_ID}, got {ids.tolist()}")
    users = np.zeros(frame.n_users, dtype=_USER)
    users["id"] = ids
    pconf, rconf = frame.position_confidence, frame.rotation_confidence
    users["position"] = _int24_bytes(_steps(frame.positions, pconf > 0, POSITION_STEP_M, _INT24_MAX, "position"))
    rotations = np.where((rconf > 0)[..., None], frame.rotations, 0.0)
    users["rotation"] = np.rint(rotations * ROTATION_SCALE).astype(np.int16)
    users["position_confidence"] = _confidence_steps(pconf)
    users["rotation_confidence"] = _confidence_steps(rconf)
    weights = frame.weights
    if weights.size and weights.max() > MAX_WEIGHT:
        raise FrameError(f"wire: weight {weights.max()} exceeds the largest sendable weight {MAX_WEIGHT:.3f}")
    users["weight"] = np.rint(weights * WEIGHT_STEPS).astype(np.uint16)
    return users


def _steps(values: np.ndarray, tracked: np.ndarray, step: float, limit: int, what: str) -> np.ndarray:
    """values (..., 3) as integer steps, 0 where untracked; raises FrameError beyond +-limit steps."""
    steps = np.rint(np.where(tracked[..., None], values, 0.0) / step)
    if steps.size and np.abs(steps).max() > limit:
        raise FrameError(f"wire: a {what} exceeds +-{limit * step:.4f} m, the range of the wire format")
    return steps.astype(np.int32)


def _int24_bytes(steps: np.ndarray) -> np.ndarray:
    """int32 (..., 3) -> (..., 3, 3) uint8, the low three little-endian bytes of each."""
    return steps.astype("<i4")[..., None].view(np.uint8)[..., :3]


def _int24_values(raw: np.ndarray) -> np.ndarray:
    """(..., 3) uint8 little-endian int24 -> (...,) int32, sign-extended."""
    wide = raw.astype(np.int32)
    unsigned = wide[..., 0] | (wide[..., 1] << 8) | (wide[..., 2] << 16)
    return (unsigned ^ 0x800000) - 0x800000


def _confidence_steps(confidence: np.ndarray) -> np.ndarray:
    # A tracked joint stays tracked: the smallest positive confidence is one step, never zero.
    steps = np.rint(confidence * CONFIDENCE_STEPS)
    return np.where(confidence > 0, np.maximum(steps, 1.0), 0.0).astype(np.uint8)


def decode_frame(data: bytes) -> Frame:
    """The frame in ``data``; raises FrameError naming what is wrong with a bad message."""
    if len(data) < HEADER_BYTES:
        raise FrameError(f"wire: message of {len(data)} bytes is shorter than the {HEADER_BYTES}-byte header")
    magic, version, flags, sequence, timestamp, n_users, name_len = _HEADER.unpack_from(data)
    if magic != MAGIC:
        raise FrameError(f"wire: not a wamt frame (magic {magic!r}, expected {MAGIC!r})")
    if version != WIRE_VERSION:
        raise FrameError(f"wire: unsupported version {version}; this decoder reads version {WIRE_VERSION}")
    if flags != 0:
        raise FrameError(f"wire: unknown flags {flags:#04x}; version {WIRE_VERSION} defines none")
    if not np.isfinite(timestamp):
        raise FrameError(f"wire: timestamp {timestamp} is not finite")
    if n_users > MAX_USERS:
        raise FrameError(f"wire: {n_users} users exceed the limit of {MAX_USERS}")
    expected = HEADER_BYTES + name_len + n_users * USER_BYTES
    if len(data) != expected:
        raise FrameError(
            f"wire: message is {len(data)} bytes; a name of {name_len} bytes and {n_users} users need {expected}"
        )
    name = _decode_name(data[HEADER_BYTES:HEADER_BYTES + name_len])
    users = np.frombuffer(data, dtype=_USER, count=n_users, offset=HEADER_BYTES + name_len)
    return _frame(name, timestamp, sequence, users)


def _decode_name(raw: bytes) -> str:
    try:
        name = raw.decode("utf-8")
    except UnicodeDecodeError as err:
        raise FrameError(f"wire: cell name is not UTF-8 ({err.reason})") from err
    if not name or not name.isprintable():
        raise FrameError(f"wire: cell name {name!r} must be non-empty printable text")
    return name


def _frame(name: str, timestamp: float, sequence: int, users: np.ndarray) -> Frame:
    # Decoded integers are finite and in range by construction: what is left to check is what the format
    # does not rule out (Frame.from_arrays would check it all again, several times slower per message).
    pconf_steps, rconf_steps = users["position_confidence"], users["rotation_confidence"]
    for field, steps in (("position_confidence", pconf_steps), ("rotation_confidence", rconf_steps)):
        if steps.size and steps.max() > CONFIDENCE_STEPS:
            raise FrameError(f"wire: {field} above 1 ({steps.max()} of {CONFIDENCE_STEPS:.0f} steps)")
    ids = users["id"].astype(np.int64)
    if ids.size > 1 and np.unique(ids).size != ids.size:
        raise FrameError(f"wire: {name}: user_ids must be unique, got {ids.tolist()}")
    tracked, turned = pconf_steps > 0, rconf_steps > 0
    positions = np.where(tracked[..., None], _int24_values(users["position"]) * POSITION_STEP_M, np.nan)
    rotations = users["rotation"] / ROTATION_SCALE
    norms = np.sqrt(np.einsum("ujk,ujk->uj", rotations, rotations))[..., None]
    # int16 components carry a unit quaternion to within 3e-5 of unit length.
    if not (np.abs(norms[turned] - 1.0) < 1e-3).all():
        raise FrameError(f"wire: {name}: a tracked joint has a rotation that is not a unit quaternion")
    rotations = np.where(turned[..., None], rotations / np.where(norms > 0, norms, 1.0), np.nan)
    return Frame(name, timestamp, sequence, ids, positions, rotations, pconf_steps / CONFIDENCE_STEPS,
                 rconf_steps / CONFIDENCE_STEPS, users["weight"] / WEIGHT_STEPS)
