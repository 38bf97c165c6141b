"""Counting input that a source drops, by reason, with warnings rate-limited so bad input cannot flood the log."""

from __future__ import annotations

import logging
import math
import time
from collections import Counter
from dataclasses import dataclass, field

__all__ = ["Drops", "WARN_INTERVAL_S"]

log = logging.getLogger("wamt.sources")

#: At most one warning per source per this many seconds.
WARN_INTERVAL_S = 5.0


@dataclass
class Drops:
    """Per-reason counts of dropped input of one source (``counts["checksum"]``, ...)."""

    source: str
    interval_s: float = WARN_INTERVAL_S
    counts: Counter[str] = field(default_factory=Counter)
    _last_warning: float = -math.inf

    @property
    def total(self) -> int:
        return sum(self.counts.values())

    def count(self, reason: str, detail: str, n: int = 1) -> None:
        """Count ``n`` drops; warn (with every count so far) unless a warning went out recently."""
        self.counts[reason] += n
        now = time.monotonic()
        if now - self._last_warning >= self.interval_s:
            self._last_warning = now
            so_far = ", ".join(f"{k} {v}" for k, v in sorted(self.counts.items()))
            log.warning("%s: dropped input (%s: %s); dropped so far: %s", self.source, reason, detail, so_far)
