"""The main loop: read cells when they are due, feed the node, hand merged frames to the sinks.

The same loop runs in real time with a :class:`~wamt.clock.WallClock` and as fast as possible with a
:class:`~wamt.clock.VirtualClock`.
"""

from __future__ import annotations

import asyncio
import logging
import math
from dataclasses import dataclass, field
from typing import Callable, Protocol, Sequence

from .clock import Clock
from .errors import WamtError, worth_logging
from .node import Node
from .pose import Frame

__all__ = ["Cell", "PushCell", "Sink", "Runner", "Status"]

log = logging.getLogger(__name__)

Sink = Callable[[Frame], None]


class Cell(Protocol):
    """A local source of frames that is read when due (a sensor, a simulation, a recording)."""

    name: str

    @property
    def rate_hz(self) -> float: ...

    def read(self, now: float) -> Frame | None: ...


class PushCell(Protocol):
    """A source that delivers frames as they arrive (a node below, a tracker on the network)."""

    name: str

    async def stream(self, submit: Callable[[Frame], None]) -> None:
        """Call ``submit`` with every frame until cancelled."""
        ...


@dataclass(frozen=True)
class Status:
    """Once-a-second summary of the service."""

    frames_per_s: float
    cells_alive: int
    cells_total: int
    users: int
    merge_ms: float

    def line(self) -> str:
        return (
            f"{self.frames_per_s:5.1f} frames/s | cells {self.cells_alive}/{self.cells_total} alive"
            f" | users {self.users} | merge {self.merge_ms:.2f} ms"
        )


@dataclass
class Runner:
    """Drives ``cells`` into ``node`` on ``clock`` and sends every merged frame to ``sinks``."""

    node: Node
    cells: Sequence[Cell]
    sinks: Sequence[Sink]
    clock: Clock
    on_status: Callable[[Status], None] | None = None
    push_cells: Sequence[PushCell] = ()
    taps: Sequence[Sink] = ()
    status_period_s: float = 1.0
    sink_errors: int = 0
    cell_errors: int = 0
    _next_read: list[float] = field(default_factory=list)

    async def run(self, duration_s: float = math.inf) -> None:
        """Run until ``duration_s`` has passed on the clock (forever by default, until cancelled)."""
        start = self.clock.now()
        end = start + duration_s
        self._next_read = [start for _ in self.cells]
        last_status = start
        next_status = start + self.status_period_s
        streams = [asyncio.ensure_future(c.stream(self.submit)) for c in self.push_cells]
        try:
            while True:
                wake = min([*self._next_read, next_status, self._deadline()])
                if wake > end:
                    break
                await self.clock.sleep_until(wake)
                now = self.clock.now()
                self._read_due(now)
                self._deliver(self.node.poll(now))
                if now >= next_status:
                    self._report(now, now - last_status)
                    last_status, next_status = now, now + self.status_period_s
        finally:
            for stream in streams:
                stream.cancel()
            await asyncio.gather(*streams, return_exceptions=True)

    def submit(self, frame: Frame) -> None:
        """Hand one cell frame to the node now; push cells call this as frames arrive."""
        for tap in self.taps:
            tap(frame)
        self._deliver(self.node.submit(frame, self.clock.now()))

    def _deadline(self) -> float:
        deadline = self.node.next_deadline()
        return math.inf if deadline is None else deadline

    def _read_due(self, now: float) -> None:
        for i, cell in enumerate(self.cells):
            if self._next_read[i] > now:
                continue
            self._next_read[i] += 1.0 / cell.rate_hz
            try:
                frame = cell.read(now)
            except WamtError as err:  # a sensor that fails or vanishes must not stop the others
                self.cell_errors += 1
                if worth_logging(self.cell_errors):
                    log.error("cell %s: %s (%d cell errors so far)", cell.name, err, self.cell_errors)
                continue
            if frame is not None:
                self.submit(frame)

    def _deliver(self, frame: Frame | None) -> None:
        if frame is None:
            return
        for sink in self.sinks:
            try:
                sink(frame)
            except Exception:  # one failing output must not stop fusion or the other outputs
                self.sink_errors += 1
                if worth_logging(self.sink_errors):
                    log.exception("output failed (%d failures so far)", self.sink_errors)

    def _report(self, now: float, elapsed_s: float) -> None:
        merges, merge_s = self.node.stats.take()
        if self.on_status is None:
            return
        self.on_status(
            Status(
                frames_per_s=merges / elapsed_s if elapsed_s > 0 else 0.0,
                cells_alive=len(self.node.alive_cells(now)),
                cells_total=len(self.node.world_from_cell),
                users=self.node.stats.last_users,
                merge_ms=merge_s * 1000.0,
            )
        )
