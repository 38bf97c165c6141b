"""Every way a skeleton enters wamt as a cell: sensors, serial devices, the network, recordings, files.

The supported sources, their units, frames and confidence mappings are listed in docs/sources.md.
"""

from __future__ import annotations

from ..errors import WamtError

__all__ = ["SourceError"]


class SourceError(WamtError):
    """A source cannot start or goes away: a missing library or device, an unplugged port."""
