"""Reading OSC bundles in our raw scheme (docs/osc.md) from outside trackers."""

from __future__ import annotations

import re

import numpy as np
from pythonosc import osc_bundle, osc_message
from pythonosc.parsing import osc_types

from ..errors import FrameError
from ..joints import JOINT_NAMES, N_JOINTS
from .pieces import FramePiece, PersonPiece

__all__ = ["MAX_BUNDLE_BYTES", "decode_osc_piece"]

#: The largest IPv4 UDP payload, the most a bundle can be.
MAX_BUNDLE_BYTES = 65507
_JOINT = re.compile(r"/wamt/user/(-?\d{1,19})/joint/([a-z_]+)")
_INDEX = {name: i for i, name in enumerate(JOINT_NAMES)}
_PARSE_ERRORS = (osc_bundle.ParseError, osc_message.ParseError, osc_types.ParseError, ValueError, TypeError)


def _messages(bundle: osc_bundle.OscBundle) -> list[osc_message.OscMessage]:
    out = []
    for element in bundle:
        if not isinstance(element, osc_message.OscMessage):
            raise FrameError("osc: nested bundles are not part of the scheme")
        out.append(element)
    return out


def _frame_message(message: osc_message.OscMessage) -> tuple[int, int, float]:
    args = message.params
    kinds = (int, int, float)
    if message.address != "/wamt/frame" or len(args) != 3 or not all(map(isinstance, args, kinds)):
        raise FrameError("osc: a bundle must start with /wamt/frame iid (frame, users, time)")
    return int(args[0]), int(args[1]), float(args[2])


def decode_osc_piece(data: bytes) -> FramePiece:
    """One OSC bundle -> its piece of a frame (whole users); FrameError names what is wrong."""
    if len(data) > MAX_BUNDLE_BYTES:
        raise FrameError(f"osc: bundle of {len(data)} bytes exceeds {MAX_BUNDLE_BYTES}")
    try:
        messages = _messages(osc_bundle.OscBundle(data))
    except _PARSE_ERRORS as err:
        raise FrameError(f"osc: not an OSC bundle ({err})") from err
    if not messages:
        raise FrameError("osc: empty bundle")
    frame, users, time = _frame_message(messages[0])
    values: dict[int, np.ndarray] = {}
    for message in messages[1:]:
        match = _JOINT.fullmatch(message.address)
        joint = _INDEX.get(match.group(2), -1) if match else -1
        args = message.params
        if joint < 0 or len(args) != 9 or not all(isinstance(a, float) for a in args):
            raise FrameError(f"osc: unexpected message {message.address} with {len(args)} arguments")
        user = int(match.group(1))
        if user not in values:
            values[user] = np.zeros((N_JOINTS, 9))
        values[user][joint] = args
    people = tuple(
        PersonPiece(user, 0, v[:, 0:3], v[:, 3:7], v[:, 7], v[:, 8]) for user, v in values.items()
    )
    return FramePiece(node="osc", frame=frame, time=time, users=users, people=people)
