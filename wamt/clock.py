"""Injectable clocks: the same node code runs in real time (``serve``) and as fast as possible."""

from __future__ import annotations

import asyncio
import time
from typing import Protocol

__all__ = ["Clock", "WallClock", "VirtualClock"]


class Clock(Protocol):
    def now(self) -> float:
        """Seconds, Unix time."""
        ...

    async def sleep_until(self, t: float) -> None: ...


class WallClock:
    """The computer's clock; sleeping really waits."""

    def now(self) -> float:
        return time.time()

    async def sleep_until(self, t: float) -> None:
        delay = t - time.time()
        await asyncio.sleep(max(0.0, delay))


class VirtualClock:
    """Simulated time that jumps to each wake-up at once, for tests and evaluation."""

    def __init__(self, start: float = 1_700_000_000.0) -> None:
        self._t = float(start)

    def now(self) -> float:
        return self._t

    async def sleep_until(self, t: float) -> None:
        self._t = max(self._t, float(t))
        await asyncio.sleep(0)
