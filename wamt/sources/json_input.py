"""Reading our JSON frame documents (docs/json.md, schema version 1) from outside trackers."""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np

from ..errors import FrameError
from ..joints import N_JOINTS
from .pieces import FramePiece, PersonPiece

__all__ = ["MAX_DOCUMENT_BYTES", "decode_json_piece"]

#: The schema's datagram limit: a 1500-byte MTU minus IPv4 and UDP headers.
MAX_DOCUMENT_BYTES = 1472
_KEYS = ("version", "node", "frame", "time", "users", "part", "people")
_PERSON_KEYS = ("id", "joints", "position", "rotation", "confidence", "rotation_confidence")


def _reject(name: str) -> None:
    raise ValueError(f"non-standard JSON constant {name}")


def _integer(value: Any, what: str, low: int, high: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
        raise FrameError(f"json: {what} must be an integer in {low}..{high}, got {value!r}")
    return value


def _numbers(value: Any, what: str, count: int, width: int) -> np.ndarray:
    """A list of count*width numbers or nulls as a (count, width) float array, null -> NaN."""
    if not isinstance(value, list) or len(value) != count * width:
        raise FrameError(f"json: {what} must be a list of {count * width} numbers or nulls")
    if not all(v is None or (isinstance(v, int | float) and not isinstance(v, bool)) for v in value):
        raise FrameError(f"json: {what} holds something that is neither a number nor null")
    return np.array([math.nan if v is None else v for v in value], dtype=np.float64).reshape(count, width)


def _person(obj: Any) -> PersonPiece:
    if not isinstance(obj, dict) or set(obj) != set(_PERSON_KEYS):
        raise FrameError(f"json: a person must be an object with exactly the keys {', '.join(_PERSON_KEYS)}")
    user_id = _integer(obj["id"], "id", -(2**63), 2**63 - 1)
    joints = obj["joints"]
    if not isinstance(joints, list) or len(joints) != 2:
        raise FrameError("json: joints must be [first, count]")
    first = _integer(joints[0], "joints[0]", 0, N_JOINTS - 1)
    count = _integer(joints[1], "joints[1]", 1, N_JOINTS - first)
    conf = _numbers(obj["confidence"], "confidence", count, 1)[:, 0]
    rconf = _numbers(obj["rotation_confidence"], "rotation_confidence", count, 1)[:, 0]
    return PersonPiece(user_id, first, _numbers(obj["position"], "position", count, 3),
                       _numbers(obj["rotation"], "rotation", count, 4), conf, rconf)


def decode_json_piece(data: bytes) -> FramePiece:
    """One JSON document -> its piece of a frame; FrameError names what is wrong."""
    if len(data) > MAX_DOCUMENT_BYTES:
        raise FrameError(f"json: document of {len(data)} bytes exceeds {MAX_DOCUMENT_BYTES}")
    try:
        doc = json.loads(data.decode("utf-8"), parse_constant=_reject)
    except (UnicodeDecodeError, ValueError) as err:
        raise FrameError(f"json: not a JSON document ({err})") from err
    if not isinstance(doc, dict) or set(doc) != set(_KEYS):
        raise FrameError(f"json: expected an object with exactly the keys {', '.join(_KEYS)}")
    if doc["version"] != 1:
        raise FrameError(f"json: unsupported version {doc['version']!r}; expected 1")
    if not isinstance(doc["node"], str) or not isinstance(doc["people"], list):
        raise FrameError("json: node must be a string and people a list")
    part = doc["part"]
    if not isinstance(part, list) or len(part) != 2:
        raise FrameError("json: part must be [k, n]")
    parts = _integer(part[1], "part[1]", 1, N_JOINTS * 64)
    time = doc["time"]
    if isinstance(time, bool) or not isinstance(time, int | float) or not math.isfinite(time):
        raise FrameError(f"json: time must be a finite number, got {time!r}")
    return FramePiece(
        node=doc["node"], frame=_integer(doc["frame"], "frame", 0, 2**63 - 1), time=float(time),
        users=_integer(doc["users"], "users", 0, 64), people=tuple(_person(p) for p in doc["people"]),
        part=_integer(part[0], "part[0]", 0, parts - 1), parts=parts,
    )
