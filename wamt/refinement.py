"""Calibration refinement from the people themselves: a cell whose calibration is a little off sees
everyone a little off, the same way, all the time; the reference cell (the master) sees them where
the world says they are. Over many joints of many frames, the rigid motion that brings a cell's
views onto the reference's views of the same joints is its calibration error, and is undone.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["CalibrationRefiner"]

# How much one merge's correspondences count against the past (a memory of ~20 s at 30 Hz).
_FORGET = 0.9985
# Joint samples a cell needs in memory before its correction is trusted.
_MIN_SAMPLES = 600.0
# A correction beyond these is not a calibration error but a wrong match, and is not applied.
_MAX_SHIFT_M = 0.3
_MAX_TURN_RAD = np.radians(8.0)
_SOLVE_EVERY = 10


@dataclass
class _Sums:
    """Exponentially forgotten sums over correspondences p (cell) -> q (reference), world metres."""

    weight: float = 0.0
    p: np.ndarray = field(default_factory=lambda: np.zeros(3))
    q: np.ndarray = field(default_factory=lambda: np.zeros(3))
    pq: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))
    since_solved: int = 0


@dataclass
class CalibrationRefiner:
    """Learns a rigid correction (rotation (3, 3), translation (3,)) per cell against ``reference``."""

    reference: frozenset[str]
    _sums: dict[str, _Sums] = field(default_factory=dict)
    _corrections: dict[str, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)

    def correct(self, positions: np.ndarray, cells: tuple[str, ...]) -> np.ndarray:
        """Views' positions (people, views, joints, 3) with every learned correction applied."""
        out = positions
        for v, cell in enumerate(cells):
            if cell in self._corrections:
                rotation, shift = self._corrections[cell]
                out = out.copy() if out is positions else out
                out[:, v] = positions[:, v] @ rotation.T + shift
        return out

    def learn(self, positions: np.ndarray, seen: np.ndarray, cells: tuple[str, ...]) -> None:
        """Take this merge's correspondences: joints seen (people, views, joints) by a cell and a
        reference cell at once; ``positions`` as the cells report them, before any correction."""
        refs = [v for v, c in enumerate(cells) if c in self.reference]
        if not refs:
            return
        count = seen[:, refs].sum(axis=1)
        ref_seen = count > 0
        if not ref_seen.any():
            return
        total = np.where(seen[:, refs, :, None], positions[:, refs], 0.0).sum(axis=1)
        ref_pos = total / np.maximum(count, 1)[..., None]
        for v, cell in enumerate(cells):
            if cell in self.reference:
                continue
            both = seen[:, v] & ref_seen
            if both.sum() < 6:
                continue
            self._accumulate(cell, positions[:, v][both], ref_pos[both])

    def _accumulate(self, cell: str, p: np.ndarray, q: np.ndarray) -> None:
        sums = self._sums.setdefault(cell, _Sums())
        sums.weight = _FORGET * sums.weight + len(p)
        sums.p = _FORGET * sums.p + p.sum(axis=0)
        sums.q = _FORGET * sums.q + q.sum(axis=0)
        sums.pq = _FORGET * sums.pq + p.T @ q
        sums.since_solved += 1
        # A calibration error changes slowly: solving every few merges follows it well enough.
        if sums.weight >= _MIN_SAMPLES and sums.since_solved >= _SOLVE_EVERY:
            sums.since_solved = 0
            self._solve(cell, sums)

    def _solve(self, cell: str, sums: _Sums) -> None:
        # Kabsch: the rotation best taking the cell's centred points onto the reference's.
        p_mean, q_mean = sums.p / sums.weight, sums.q / sums.weight
        covariance = sums.pq / sums.weight - np.outer(p_mean, q_mean)
        u, _, vt = np.linalg.svd(covariance)
        d = np.sign(np.linalg.det(vt.T @ u.T))
        rotation = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
        shift = q_mean - rotation @ p_mean
        turn = np.arccos(np.clip((np.trace(rotation) - 1.0) / 2.0, -1.0, 1.0))
        if turn <= _MAX_TURN_RAD and np.linalg.norm(q_mean - p_mean) <= _MAX_SHIFT_M:
            self._corrections[cell] = (rotation, shift)
