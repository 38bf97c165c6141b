"""Frames: the poses of every user one cell (or node) saw at one instant, as struct-of-arrays.

Missing data has one convention: a joint that is not tracked has confidence 0 and NaN position and
rotation. A frame with zero users is the "nobody seen" value, not an error.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .errors import FrameError
from .joints import N_JOINTS

__all__ = ["Frame", "Sightings"]


@dataclass(frozen=True, slots=True, eq=False)
class Frame:
    """Poses of ``users`` people over the canonical joints, in one coordinate frame.

    positions: (users, joints, 3) float64, metres.
    rotations: (users, joints, 4) float64, unit quaternions (x, y, z, w).
    position_confidence, rotation_confidence: (users, joints) float64 in [0, 1].
    weights: (users, joints) float64, number of sensors behind each value.
    user_ids: (users,) int64, the producer's user ids (global ids on a node's output).
    timestamp: seconds (Unix time) when the poses were true; sequence: the producer's frame count.
    """

    cell: str
    timestamp: float
    sequence: int
    user_ids: np.ndarray
    positions: np.ndarray
    rotations: np.ndarray
    position_confidence: np.ndarray
    rotation_confidence: np.ndarray
    weights: np.ndarray

    @property
    def n_users(self) -> int:
        return int(self.user_ids.shape[0])

    @property
    def is_empty(self) -> bool:
        return self.n_users == 0

    @classmethod
    def empty(cls, cell: str, timestamp: float, sequence: int) -> Frame:
        """The frame of a cell that sees nobody."""
        return cls(
            cell=cell,
            timestamp=float(timestamp),
            sequence=int(sequence),
            user_ids=np.zeros(0, dtype=np.int64),
            positions=np.zeros((0, N_JOINTS, 3)),
            rotations=np.zeros((0, N_JOINTS, 4)),
            position_confidence=np.zeros((0, N_JOINTS)),
            rotation_confidence=np.zeros((0, N_JOINTS)),
            weights=np.zeros((0, N_JOINTS)),
        )

    @classmethod
    def from_arrays(
        cls,
        cell: str,
        timestamp: float,
        sequence: int,
        user_ids: np.ndarray,
        positions: np.ndarray,
        rotations: np.ndarray,
        position_confidence: np.ndarray,
        rotation_confidence: np.ndarray | None = None,
        weights: np.ndarray | None = None,
    ) -> Frame:
        """Build a frame from outside data, checking shapes, types and ranges once.

        Untracked joints (confidence 0) get NaN values; rotation confidence defaults to the
        position confidence and weights to 1 wherever a joint is tracked.
        """
        ids = np.asarray(user_ids)
        if ids.ndim != 1 or (ids.size and not np.issubdtype(ids.dtype, np.integer)):
            raise FrameError(f"{cell}: user_ids must be a 1-D array of integers, got {ids!r}")
        n_users = ids.shape[0]
        pos = _float_array(cell, "positions", positions, (n_users, N_JOINTS, 3))
        rot = _float_array(cell, "rotations", rotations, (n_users, N_JOINTS, 4))
        pconf = _float_array(cell, "position_confidence", position_confidence, (n_users, N_JOINTS))
        rconf = pconf.copy() if rotation_confidence is None else _float_array(
            cell, "rotation_confidence", rotation_confidence, (n_users, N_JOINTS)
        )
        for name, conf in (("position_confidence", pconf), ("rotation_confidence", rconf)):
            if not np.all((conf >= 0.0) & (conf <= 1.0)):
                raise FrameError(f"{cell}: {name} must lie in [0, 1]")
        wts = (pconf > 0).astype(np.float64) if weights is None else _float_array(
            cell, "weights", weights, (n_users, N_JOINTS)
        )
        if not np.all(np.isfinite(wts) & (wts >= 0.0)):
            raise FrameError(f"{cell}: weights must be finite and >= 0")
        if len(np.unique(ids)) != n_users:
            raise FrameError(f"{cell}: user_ids must be unique, got {ids.tolist()}")
        pos_ok = pconf > 0
        if not np.all(np.isfinite(pos[pos_ok])):
            raise FrameError(f"{cell}: a tracked joint (confidence > 0) has a non-finite position")
        rot_ok = rconf > 0
        norms = np.linalg.norm(rot[rot_ok], axis=-1)
        if not np.all(np.abs(norms - 1.0) < 1e-3):
            raise FrameError(f"{cell}: a tracked joint has a rotation that is not a unit quaternion")
        pos[~pos_ok] = np.nan
        rot[~rot_ok] = np.nan
        rot[rot_ok] /= norms[:, None]
        return cls(
            cell=str(cell),
            timestamp=float(timestamp),
            sequence=int(sequence),
            user_ids=ids.astype(np.int64),
            positions=pos,
            rotations=rot,
            position_confidence=pconf,
            rotation_confidence=rconf,
            weights=wts,
        )


@dataclass(frozen=True, slots=True, eq=False)
class Sightings:
    """Every user seen by the frames of one merge round, stacked: the users of frame 0, then of frame 1, ...

    cells: the cell of each frame; timestamps: (frames,) their timestamps, seconds.
    view: (users,) int64, the index of the frame each user came from.
    user_ids, positions, rotations, position_confidence, rotation_confidence, weights: as in
    :class:`Frame`, with the users of all frames along the first axis.
    """

    cells: tuple[str, ...]
    view: np.ndarray
    user_ids: np.ndarray
    positions: np.ndarray
    rotations: np.ndarray
    position_confidence: np.ndarray
    rotation_confidence: np.ndarray
    weights: np.ndarray
    timestamps: np.ndarray

    @property
    def n_users(self) -> int:
        return int(self.user_ids.shape[0])

    @property
    def n_views(self) -> int:
        return len(self.cells)

    @classmethod
    def of_frames(cls, frames: Sequence[Frame]) -> Sightings:
        """The users of ``frames``, in that order."""
        # Stacking the "nobody seen" frame keeps the joint axes even when there are no frames at all.
        stacked = list(frames) or [Frame.empty("", 0.0, 0)]
        ids, positions, rotations, pconf, rconf, weights = zip(*[
            (f.user_ids, f.positions, f.rotations, f.position_confidence, f.rotation_confidence, f.weights)
            for f in stacked
        ])
        return cls(
            cells=tuple(f.cell for f in frames),
            view=np.arange(len(frames), dtype=np.int64).repeat([len(i) for i in ids[:len(frames)]]),
            user_ids=np.concatenate(ids),
            positions=np.concatenate(positions),
            rotations=np.concatenate(rotations),
            position_confidence=np.concatenate(pconf),
            rotation_confidence=np.concatenate(rconf),
            weights=np.concatenate(weights),
            timestamps=np.array([f.timestamp for f in frames], dtype=np.float64),
        )


def _float_array(cell: str, name: str, value: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    arr = np.array(value, dtype=np.float64, copy=True)
    if arr.shape != shape:
        raise FrameError(f"{cell}: {name} must have shape {shape}, got {arr.shape}")
    return arr
