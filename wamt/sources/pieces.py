"""Pieces of frames from the network (JSON documents, OSC bundles) and putting them back together.

A sender may split one frame over several datagrams; each piece names its frame, and a frame is
handed on once all of its pieces are in. Few frames are held at once, so lost pieces cost bounded memory.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass, field

import numpy as np

from ..errors import FrameError
from ..joints import N_JOINTS
from ..pose import Frame

__all__ = ["PersonPiece", "FramePiece", "Reassembler", "MAX_PENDING_FRAMES", "MAX_USERS"]

#: Frames waiting for missing pieces; the oldest is dropped beyond this.
MAX_PENDING_FRAMES = 8
#: More users in one frame are refused.
MAX_USERS = 64


@dataclass(frozen=True)
class PersonPiece:
    """Joints first..first+count-1 of one person: positions (count, 3) m, rotations (count, 4),
    confidences (count,)."""

    user_id: int
    first: int
    positions: np.ndarray
    rotations: np.ndarray
    confidence: np.ndarray
    rotation_confidence: np.ndarray


@dataclass(frozen=True)
class FramePiece:
    """One datagram's share of a frame; ``part``/``parts`` are known for JSON, None for OSC, whose
    frames are complete once ``users`` people have arrived."""

    node: str
    frame: int
    time: float
    users: int
    people: tuple[PersonPiece, ...]
    part: int | None = None
    parts: int | None = None


@dataclass
class _Pending:
    time: float
    users: int
    parts: int | None
    seen: set[int] = field(default_factory=set)
    people: dict[int, list[np.ndarray]] = field(default_factory=dict)

    def add(self, piece: FramePiece) -> None:
        if piece.part is not None:
            self.seen.add(piece.part)
        for p in piece.people:
            arrays = self.people.get(p.user_id)
            if arrays is None:
                if len(self.people) >= max(self.users, 0) or len(self.people) >= MAX_USERS:
                    raise FrameError(f"more people than the {self.users} the frame announced")
                arrays = self.people[p.user_id] = [
                    np.full((N_JOINTS, 3), np.nan), np.full((N_JOINTS, 4), np.nan),
                    np.zeros(N_JOINTS), np.zeros(N_JOINTS),
                ]
            end = p.first + len(p.confidence)
            for array, values in zip(arrays, (p.positions, p.rotations, p.confidence, p.rotation_confidence)):
                array[p.first:end] = values

    @property
    def complete(self) -> bool:
        if self.parts is not None:
            return len(self.seen) == self.parts
        return len(self.people) == self.users


@dataclass
class Reassembler:
    """Collects pieces into frames of cell ``cell``; ``add`` returns a frame once it is complete.

    ``abandoned`` counts frames dropped with pieces missing, ``late`` pieces of frames older than one
    already delivered.
    """

    cell: str
    abandoned: int = 0
    late: int = 0
    _pending: OrderedDict[tuple[str, int], _Pending] = field(default_factory=OrderedDict)
    _last: dict[str, int] = field(default_factory=dict)

    def add(self, piece: FramePiece) -> Frame | None:
        """Raises FrameError for a piece that contradicts its frame or holds bad values."""
        if piece.frame <= self._last.get(piece.node, -1):
            self.late += 1
            return None
        key = (piece.node, piece.frame)
        pending = self._pending.get(key)
        if pending is None:
            if not 0 <= piece.users <= MAX_USERS:
                raise FrameError(f"frame announces {piece.users} users; expected 0..{MAX_USERS}")
            pending = self._pending[key] = _Pending(piece.time, piece.users, piece.parts)
            while len(self._pending) > MAX_PENDING_FRAMES:
                self._pending.popitem(last=False)
                self.abandoned += 1
        elif (pending.users, pending.parts) != (piece.users, piece.parts):
            raise FrameError("pieces of one frame disagree on its user or part count")
        pending.add(piece)
        if not pending.complete:
            return None
        del self._pending[key]
        older = [k for k in self._pending if k[0] == piece.node and k[1] < piece.frame]
        for k in older:
            del self._pending[k]
        self.abandoned += len(older)
        self._last[piece.node] = piece.frame
        return _frame(self.cell, piece.frame, pending)


def _frame(cell: str, sequence: int, pending: _Pending) -> Frame:
    ids = np.array(list(pending.people), dtype=np.int64)
    people = list(pending.people.values())
    if not people:
        return Frame.empty(cell, pending.time, sequence)
    stacked = [np.stack([p[i] for p in people]) for i in range(4)]
    return Frame.from_arrays(cell, pending.time, sequence, ids, *stacked)
