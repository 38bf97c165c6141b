"""Recordings played back as cells, in recorded time or as fast as the clock allows.

All cells of one recording share one cursor over the file, so memory stays bounded by one frame per
cell however long the recording is.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

from ..pose import Frame
from ..recording import Record, read_header, read_records, scan

__all__ = ["Replay", "ReplayCell"]

# Reads fall due at float sums of the period; a frame this close to due counts as due.
_DUE_SLACK_S = 1e-6


@dataclass
class Replay:
    """A recording replayed from clock time ``start``: a record received at ``t`` falls due at
    ``t - first + start``, and its frame time is shifted by the same amount."""

    path: Path
    start: float
    progress: Callable[[int], None] | None = None
    skipped: int = 0
    _records: Iterator[Record] = field(init=False)
    _next: Record | None = field(init=False, default=None)
    _offset: float = field(init=False, default=0.0)
    _due: dict[str, Frame] = field(init=False, default_factory=dict)

    def __post_init__(self) -> None:
        self.header = read_header(self.path)
        self.span = scan(self.path)
        self._records = read_records(self.path, self.progress)
        self._next = next(self._records, None)
        if self._next is not None:
            self._offset = self.start - self._next.received

    @property
    def finished(self) -> bool:
        return self._next is None and not self._due

    def cells(self) -> list[ReplayCell]:
        """One cell per cell of the recording's header."""
        return [ReplayCell(name, self) for name in self.header.world_from_cell]

    def take(self, cell: str, now: float) -> Frame | None:
        """The newest frame of ``cell`` due by ``now`` not yet taken; older due ones count as skipped."""
        while self._next is not None and self._next.received + self._offset <= now + _DUE_SLACK_S:
            frame = self._next.frame
            if frame.cell in self._due:
                self.skipped += 1
            self._due[frame.cell] = dataclasses.replace(frame, timestamp=frame.timestamp + self._offset)
            self._next = next(self._records, None)
        return self._due.pop(cell, None)


@dataclass
class ReplayCell:
    """One recorded cell, read by the runner like a sensor."""

    name: str
    replay: Replay

    @property
    def rate_hz(self) -> float:
        return self.replay.header.rate_hz

    def read(self, now: float) -> Frame | None:
        return self.replay.take(self.name, now)

