"""Fused frames as compact JSON documents, one complete document per UDP datagram.

The document format (schema version 1) is specified in docs/json.md and docs/frame.schema.json.
Every datagram fits a 1500-byte Ethernet MTU without IP fragmentation, so a lost packet costs
one document, never a whole frame.
"""

from __future__ import annotations

import json
import math
from itertools import accumulate
from typing import ClassVar

import numpy as np

from wamt.adapter import Option
from wamt.errors import AdapterError
from wamt.joints import N_JOINTS
from wamt.pose import Frame

from . import openptrack
from ._udp import DatagramAdapter

__all__ = ["UdpJsonAdapter", "encode_frame", "PROFILE_PORTS", "MAX_DATAGRAM", "SCHEMA_VERSION", "DECIMALS"]

#: 1500-byte Ethernet MTU minus 20 bytes of IPv4 and 8 of UDP header.
MAX_DATAGRAM = 1472
SCHEMA_VERSION = 1
#: Decimal places kept per field: millimetres, 1e-4 per quaternion component, whole percents.
DECIMALS = {"position": 3, "rotation": 4, "confidence": 2, "rotation_confidence": 2}

_PERSON = (
    '{{"id":{},"joints":[{},{}],"position":[{}],"rotation":[{}],'
    '"confidence":[{}],"rotation_confidence":[{}]}}'
)
_PEOPLE = '],"people":['
_END = "]}"


def _number(value: float) -> str:
    """Shortest JSON text of an already rounded float; NaN and infinities become null."""
    if not math.isfinite(value):
        return "null"
    text = repr(value)
    return text[:-2] if text.endswith(".0") else text


def _joint_texts(values: np.ndarray, decimals: int) -> list[list[str]]:
    """(users, joints, k) values -> per user, per joint, the k rounded numbers joined by commas."""
    rounded = np.round(values, decimals).tolist()
    return [[",".join(map(_number, joint)) for joint in user] for user in rounded]


class _Person:
    """One user's joints as text, cut into objects covering consecutive joint ranges."""

    def __init__(self, user_id: int, fields: list[list[str]]) -> None:
        self.user_id = user_id
        self.fields = fields
        # Each joint adds its four fragments and one comma after each inside the arrays.
        costs = [sum(len(f[j]) + 1 for f in fields) for j in range(N_JOINTS)]
        self._cost_before = [0, *accumulate(costs)]

    def length(self, first: int, end: int) -> int:
        """Length of the object holding joints first..end-1 (each array loses its last comma)."""
        empty = len(_PERSON.format(self.user_id, first, end - first, "", "", "", ""))
        return empty + self._cost_before[end] - self._cost_before[first] - len(self.fields)

    def text(self, first: int, end: int) -> str:
        parts = (",".join(field[first:end]) for field in self.fields)
        return _PERSON.format(self.user_id, first, end - first, *parts)

    def longest(self, first: int, room: int) -> int:
        """The largest end such that joints first..end-1 fit in ``room`` characters, or first."""
        end = first
        while end < N_JOINTS and self.length(first, end + 1) <= room:
            end += 1
        return end


class _Packer:
    """Greedily fills documents with comma-separated objects, each document at most ``budget`` long."""

    def __init__(self, node: str, budget: int) -> None:
        self.node = node
        self.budget = budget
        self.documents: list[list[str]] = []
        self._current: list[str] = []
        self._used = 0

    def room(self) -> int:
        """Characters still free for one more object (after its separating comma)."""
        return self.budget - self._used - (1 if self._current else 0)

    def add(self, text: str) -> None:
        self._used += len(text) + (1 if self._current else 0)
        self._current.append(text)

    def flush(self) -> None:
        if self._current:
            self.documents.append(self._current)
            self._current, self._used = [], 0

    def finish(self) -> list[list[str]]:
        self.flush()
        return self.documents or [[]]

    def add_person(self, person: _Person) -> None:
        """Whole if it fits in a document, otherwise poured joint range by joint range."""
        whole = person.length(0, N_JOINTS)
        if whole <= self.budget:
            if whole > self.room():
                self.flush()
            self.add(person.text(0, N_JOINTS))
            return
        first = 0
        while first < N_JOINTS:
            end = person.longest(first, self.room())
            if end == first:
                if not self._current:
                    raise AdapterError(
                        f"udp-json: node {self.node!r}: joint {first} of user {person.user_id} "
                        f"does not fit in the {self.budget} bytes a datagram has after the header"
                    )
                self.flush()
                continue
            self.add(person.text(first, end))
            first = end


def _header(frame: Frame) -> str:
    """Document text up to the part index; ASCII only, so characters count as bytes."""
    return (
        f'{{"version":{SCHEMA_VERSION},"node":{json.dumps(frame.cell)},"frame":{frame.sequence},'
        f'"time":{frame.timestamp:.6f},"users":{frame.n_users},"part":['
    )


def _people(frame: Frame) -> list[_Person]:
    conf = np.stack((frame.position_confidence, frame.rotation_confidence), axis=-1)
    texts = (
        _joint_texts(frame.positions, DECIMALS["position"]),
        _joint_texts(frame.rotations, DECIMALS["rotation"]),
        _joint_texts(conf[..., :1], DECIMALS["confidence"]),
        _joint_texts(conf[..., 1:], DECIMALS["rotation_confidence"]),
    )
    return [
        _Person(user_id, [field[u] for field in texts])
        for u, user_id in enumerate(frame.user_ids.tolist())
    ]


def encode_frame(frame: Frame, max_bytes: int = MAX_DATAGRAM) -> list[bytes]:
    """The datagrams of one frame: complete JSON documents of at most ``max_bytes`` bytes each."""
    header = _header(frame)
    # Documents never outnumber joints, so this many digits always suffice for "part":[k,n].
    digits = len(str(max(1, frame.n_users * N_JOINTS)))
    budget = max_bytes - len(header) - 2 * digits - len(",") - len(_PEOPLE) - len(_END)
    packer = _Packer(frame.cell, budget)
    for person in _people(frame):
        packer.add_person(person)
    documents = packer.finish()
    count = len(documents)
    return [
        f'{header}{k},{count}{_PEOPLE}{",".join(objects)}{_END}'.encode("ascii")
        for k, objects in enumerate(documents)
    ]


#: Each profile's receiver port when none is given.
PROFILE_PORTS = {"wamt": 7000, "openptrack": openptrack.DEFAULT_PORT}


class UdpJsonAdapter(DatagramAdapter):
    """Sends every fused frame as JSON datagrams to one receiver (see docs/json.md, docs/openptrack.md)."""

    name: ClassVar[str] = "udp-json"
    options: ClassVar[tuple[Option, ...]] = (
        Option("host", str, "127.0.0.1", "receiver host name or IP address"),
        Option("port", int, 0, "receiver UDP port; 0: the profile's own (wamt 7000, openptrack 21234)"),
        Option("profile", str, "wamt", "document format: wamt (schema version 1) or openptrack"),
    )

    def __init__(self, host: str = "127.0.0.1", port: int = 0, profile: str = "wamt") -> None:
        if profile not in PROFILE_PORTS:
            raise AdapterError(
                f"udp-json: unknown profile {profile!r}; choose one of: {', '.join(PROFILE_PORTS)}"
            )
        super().__init__(host, port or PROFILE_PORTS[profile])
        self.profile = profile
        self._encode = encode_frame if profile == "wamt" else openptrack.OpenPTrackEncoder().encode

    def encode(self, frame: Frame) -> list[bytes]:
        return self._encode(frame)
