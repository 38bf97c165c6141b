"""Fused frames as OSC bundles over UDP, one bundle (or a few, split by user) per frame.

The wire format is specified in docs/osc.md. python-osc encodes every address, type tag and
timetag; the per-joint messages are built once per user id as templates, so a frame only packs
floats into them.
"""

from __future__ import annotations

import struct
from typing import ClassVar

import numpy as np
from pythonosc.osc_bundle_builder import OscBundleBuilder
from pythonosc.osc_message_builder import OscMessageBuilder

from wamt.adapter import Option
from wamt.errors import AdapterError
from wamt.joints import JOINT_NAMES, N_JOINTS
from wamt.pose import Frame
from wamt.quaternion import IDENTITY

from ._udp import DatagramAdapter

__all__ = ["OscAdapter", "OscEncoder", "MAX_UDP_PAYLOAD", "joint_address"]

#: The largest payload of one IPv4 UDP datagram.
MAX_UDP_PAYLOAD = 65507

FRAME_ADDRESS = "/wamt/frame"
JOINT_VALUES = 9
_FRAME_ARGS = struct.Struct(">iid")
_SIZE = struct.Struct(">i")
_JOINT_ARGS_BYTES = JOINT_VALUES * 4
_JOINT_TAGS = "f" * JOINT_VALUES
_ARG_BYTES = {"i": 4, "f": 4, "d": 8}
# The frame number is an OSC int32; it wraps rather than failing after 2**31 frames.
_INT32_WRAP = 2**31
# The longest user id an int64 can spell, to size the smallest workable max_bytes.
_WIDEST_ID = -(2**63)
# Ids are global and keep growing; forget old ones now and then instead of growing forever.
_CACHE_LIMIT = 1024


def joint_address(user_id: int, joint: str) -> str:
    """The OSC address of one joint of one user."""
    return f"/wamt/user/{user_id}/joint/{joint}"


def _element_head(address: str, type_tags: str) -> bytes:
    """Element size, address and type tags of a bundled message as python-osc encodes them.

    The message's arguments, packed by the caller, follow these bytes directly.
    """
    builder = OscMessageBuilder(address)
    for tag in type_tags:
        builder.add_arg(0 if tag == "i" else 0.0, tag)
    dgram = builder.build().dgram
    args = sum(_ARG_BYTES[tag] for tag in type_tags)
    return _SIZE.pack(len(dgram)) + dgram[:-args]


def _user_heads(user_id: int) -> tuple[bytes, ...]:
    return tuple(_element_head(joint_address(user_id, name), _JOINT_TAGS) for name in JOINT_NAMES)


def _joint_values(frame: Frame) -> np.ndarray:
    """(users, joints, 9) big-endian float32: x y z qx qy qz qw, confidences; untracked ones neutral."""
    pconf = frame.position_confidence[..., None]
    rconf = frame.rotation_confidence[..., None]
    pos = np.where(pconf > 0, frame.positions, 0.0)
    rot = np.where(rconf > 0, frame.rotations, IDENTITY)
    return np.concatenate((pos, rot, pconf, rconf), axis=-1).astype(">f4")


class OscEncoder:
    """Turns a frame into self-contained OSC bundles of at most ``max_bytes`` each."""

    def __init__(self, max_bytes: int = 8192) -> None:
        self._frame_head = _element_head(FRAME_ADDRESS, "iid")
        self._heads: dict[int, tuple[bytes, ...]] = {}
        smallest = self.bundle_overhead + self._block_size(_user_heads(_WIDEST_ID))
        if not smallest <= max_bytes <= MAX_UDP_PAYLOAD:
            raise AdapterError(
                f"osc: max_bytes={max_bytes} must be in {smallest}..{MAX_UDP_PAYLOAD} "
                "(one user's joints must fit in a bundle, and a bundle in a UDP datagram)"
            )
        self.max_bytes = max_bytes

    @property
    def bundle_overhead(self) -> int:
        """Bytes of a bundle before its first user: '#bundle', timetag and the /wamt/frame message."""
        return 16 + len(self._frame_head) + _FRAME_ARGS.size

    def encode(self, frame: Frame) -> list[bytes]:
        """The bundles of one frame; several only when one would exceed ``max_bytes``."""
        head = b"".join((
            OscBundleBuilder(frame.timestamp).build().dgram,
            self._frame_head,
            _FRAME_ARGS.pack(frame.sequence % _INT32_WRAP, frame.n_users, frame.timestamp),
        ))
        budget = self.max_bytes - len(head)
        bundles: list[bytes] = []
        parts: list[bytes] = []
        used = 0
        for block in self._user_blocks(frame):
            if parts and used + len(block) > budget:
                bundles.append(head + b"".join(parts))
                parts, used = [], 0
            parts.append(block)
            used += len(block)
        bundles.append(head + b"".join(parts))
        return bundles

    def _user_blocks(self, frame: Frame) -> list[bytes]:
        """Each user's 24 joint elements, ready to be appended to a bundle."""
        if len(self._heads) > _CACHE_LIMIT:
            self._heads.clear()
        values = _joint_values(frame)
        blocks = []
        for user_id, user_values in zip(frame.user_ids.tolist(), values):
            heads = self._heads.get(user_id)
            if heads is None:
                heads = self._heads[user_id] = _user_heads(user_id)
            raw = user_values.tobytes()
            step = _JOINT_ARGS_BYTES
            blocks.append(b"".join(
                head + raw[j * step:(j + 1) * step] for j, head in enumerate(heads)
            ))
        return blocks

    @staticmethod
    def _block_size(heads: tuple[bytes, ...]) -> int:
        return sum(len(h) for h in heads) + N_JOINTS * _JOINT_ARGS_BYTES


class OscAdapter(DatagramAdapter):
    """Sends every fused frame to one OSC receiver (see docs/osc.md)."""

    name: ClassVar[str] = "osc"
    options: ClassVar[tuple[Option, ...]] = (
        Option("host", str, "127.0.0.1", "receiver host name or IP address"),
        Option("port", int, 9000, "receiver UDP port"),
        Option("max_bytes", int, 8192, "largest bundle in bytes; bigger frames are split by user"),
    )

    def __init__(self, host: str = "127.0.0.1", port: int = 9000, max_bytes: int = 8192) -> None:
        super().__init__(host, port)
        self._encoder = OscEncoder(max_bytes)

    def encode(self, frame: Frame) -> list[bytes]:
        return self._encoder.encode(frame)
