"""The one exception hierarchy of wamt: every error a user can cause names its cause."""

from __future__ import annotations

__all__ = ["WamtError", "ConfigError", "AdapterError", "FrameError", "SourceError", "worth_logging"]


class WamtError(Exception):
    """Base class of every error wamt raises on purpose."""


class ConfigError(WamtError):
    """A rig or adapter configuration is wrong; the message names the file, key and expectation."""


class AdapterError(WamtError):
    """An output adapter cannot be found, configured or started."""


class FrameError(WamtError):
    """Pose data from outside (a cell, a file, the network) has the wrong shape, type or range."""


class SourceError(WamtError):
    """A source cannot start or goes away: a missing library, device or file, an unplugged port."""


def worth_logging(count: int) -> bool:
    """Whether the ``count``-th occurrence of a fault deserves a log line: the 1st, 10th, 100th and every
    1000th, so that a persistent fault is seen without flooding the log."""
    return count in (1, 10, 100) or count % 1000 == 0
