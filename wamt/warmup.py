"""Compile the merge's kernels, or load them from numba's cache, before a service's first merge.

numba compiles a kernel on its first call: 10-20 s for all of them the first time wamt runs,
which would stall the first frames of a service; later runs load them from the cache in a fraction of
a second. A few merges of a small simulated hall call every kernel once.
"""

from __future__ import annotations

import logging
import threading
import time

from .benchmark import RATE_HZ, Scene
from .merge import strategy

__all__ = ["warm_up"]

log = logging.getLogger(__name__)

# Long enough for the skeleton profile to be learned and held (its kernel runs only then).
_WARM_UP_S = 2.5
# Loading every kernel from the cache takes well under this.
_NOTICE_AFTER_S = 1.5


def warm_up() -> float:
    """Run every kernel once; seconds it took (logged when compiling made it long)."""
    started = time.perf_counter()
    # Whether numba's cache holds the kernels shows only in how long they take: say what the wait is once
    # it is clearly compiling, not after the fact.
    notice = threading.Timer(_NOTICE_AFTER_S, log.info,
                             ("compiling the merge kernels (only on a first start: 10-20 s) ...",))
    notice.daemon = True
    notice.start()
    try:
        scene = Scene(2, 2)
        node = scene.node(strategy("wamt"))
        for round_ in range(int(_WARM_UP_S * RATE_HZ)):
            for frame in scene.frames(round_):
                node.submit(frame, scene.time(round_))
    finally:
        notice.cancel()
    elapsed = time.perf_counter() - started
    if elapsed > 1.0:
        log.info("compiled the merge kernels in %.1f s (once: later starts load them from numba's cache)",
                 elapsed)
    return elapsed
