"""Fused frames as OSC bundles over UDP, in one of several profiles (address schemes).

``raw`` (the default) is wamt's own scheme, one bundle (or a few, split by user) per frame,
specified in docs/osc.md; its per-joint messages are built once per user id as templates, so a
frame only packs floats into them. ``vmc``, ``vrchat`` and ``vmt`` speak the protocols of avatar
tools (docs/vmc.md, docs/vrchat.md), each encoded by its own module.
"""

from __future__ import annotations

import struct
from typing import ClassVar

import numpy as np

from wamt.adapter import Option
from wamt.errors import AdapterError
from wamt.joints import JOINT_NAMES, N_JOINTS
from wamt.pose import Frame
from wamt.quaternion import IDENTITY

from . import vmc, vmt, vrchat
from ._udp import DatagramAdapter
from .osc_packing import bundle_head, element_head

__all__ = ["OscAdapter", "OscEncoder", "MAX_UDP_PAYLOAD", "joint_address", "PROFILE_PORTS"]

#: The largest payload of one IPv4 UDP datagram.
MAX_UDP_PAYLOAD = 65507

FRAME_ADDRESS = "/wamt/frame"
JOINT_VALUES = 9
_FRAME_ARGS = struct.Struct(">iid")
_JOINT_ARGS_BYTES = JOINT_VALUES * 4
_JOINT_TAGS = "f" * JOINT_VALUES
# The frame number is an OSC int32; it wraps rather than failing after 2**31 frames.
_INT32_WRAP = 2**31
# The longest user id an int64 can spell, to size the smallest workable max_bytes.
_WIDEST_ID = -(2**63)
# Ids are global and keep growing; forget old ones now and then instead of growing forever.
_CACHE_LIMIT = 1024


def joint_address(user_id: int, joint: str) -> str:
    """The OSC address of one joint of one user."""
    return f"/wamt/user/{user_id}/joint/{joint}"


def _user_heads(user_id: int) -> tuple[bytes, ...]:
    return tuple(element_head(joint_address(user_id, name), _JOINT_TAGS) for name in JOINT_NAMES)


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
        self._frame_head = element_head(FRAME_ADDRESS, "iid")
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
            bundle_head(frame.timestamp),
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


#: Each profile's receiver port when none is given.
PROFILE_PORTS = {"raw": 9000, "vmc": vmc.DEFAULT_PORT, "vrchat": vrchat.DEFAULT_PORT, "vmt": vmt.DEFAULT_PORT}


class OscAdapter(DatagramAdapter):
    """Sends every fused frame to one OSC receiver (see docs/osc.md, docs/vmc.md, docs/vrchat.md)."""

    name: ClassVar[str] = "osc"
    options: ClassVar[tuple[Option, ...]] = (
        Option("host", str, "127.0.0.1", "receiver host name or IP address"),
        Option("port", int, 0,
               "receiver UDP port; 0: the profile's own (raw 9000, vmc 39539, vrchat 9000, vmt 39570)"),
        Option("profile", str, "raw", "address scheme: raw (wamt's), vmc, vrchat or vmt"),
        Option("max_bytes", int, 8192, "raw: largest bundle in bytes; bigger frames are split by user"),
        Option("person", int, 0, "vmc, vrchat, vmt: which person drives the avatar (0: the first in a frame)"),
    )

    def __init__(
        self, host: str = "127.0.0.1", port: int = 0, profile: str = "raw", max_bytes: int = 8192, person: int = 0
    ) -> None:
        if profile not in PROFILE_PORTS:
            raise AdapterError(f"osc: unknown profile {profile!r}; choose one of: {', '.join(PROFILE_PORTS)}")
        super().__init__(host, port or PROFILE_PORTS[profile])
        self.profile = profile
        self._encoder = OscEncoder(max_bytes) if profile == "raw" else _AVATAR_ENCODERS[profile](person)

    def encode(self, frame: Frame) -> list[bytes]:
        return self._encoder.encode(frame)


_AVATAR_ENCODERS = {"vmc": vmc.VmcEncoder, "vrchat": vrchat.VrchatEncoder, "vmt": vmt.VmtEncoder}
