"""Every way a skeleton enters wamt as a cell: sensors, serial devices, the network, recordings, files.

The supported sources, their units, frames and confidence mappings are listed in docs/sources.md.
This module holds what the importers of other systems' recordings (:mod:`.ntu`, :mod:`.azure`) share:
an import becomes a wamt recording, which ``wamt replay`` and ``wamt export`` then read like any other.
"""

from __future__ import annotations

import heapq
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..calibration import Transform
from ..joint_maps import JointMap, convert
from ..pose import Frame
from ..recording import RecordingHeader, RecordingWriter

__all__ = ["Imported", "source_frame"]


@dataclass(frozen=True)
class Imported:
    """Another system's recording: per camera (a cell) its frames in time order, in its own coordinates.

    ``name`` names the recording (the rig in the wamt header); ``rate_hz`` is the cameras' frame rate.
    The imported files do not say where the cameras stood, so every cell is placed at the world origin;
    several cells are fused with a rig whose cells carry the same names (``--config``).
    """

    name: str
    rate_hz: float
    frames: Mapping[str, tuple[Frame, ...]]

    def header(self) -> RecordingHeader:
        return RecordingHeader(self.name, self.rate_hz, {cell: Transform.identity() for cell in self.frames})

    def save(self, path: Path) -> RecordingWriter:
        """Write a new wamt recording at ``path``, every frame received at its own timestamp; returns
        the (closed) writer for its frame and byte counts."""
        # Replay reads records in file order, so the cells' frames are interleaved by time.
        in_time_order = heapq.merge(*self.frames.values(), key=lambda frame: frame.timestamp)
        with RecordingWriter(Path(path), self.header()) as writer:
            for frame in in_time_order:
                writer.write(frame, frame.timestamp)
        return writer


def source_frame(
    joint_map: JointMap,
    cell: str,
    timestamp: float,
    sequence: int,
    user_ids: np.ndarray,
    positions_m: np.ndarray,
    rotations: np.ndarray,
    confidence: np.ndarray,
) -> Frame:
    """One canonical frame from a source skeleton's joints: positions (users, n_src, 3) metres,
    rotations (users, n_src, 4) x, y, z, w (NaN where the source gives none), confidence (users, n_src)."""
    if len(user_ids) == 0:
        return Frame.empty(cell, timestamp, sequence)
    pose = convert(joint_map, positions_m, rotations, confidence)
    return Frame.from_arrays(cell, timestamp, sequence, np.asarray(user_ids, dtype=np.int64), pose.positions,
                             pose.rotations, pose.confidence, pose.rotation_confidence)
