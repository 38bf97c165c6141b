"""Calibration refinement from the people themselves: a cell whose calibration is a little off sees
everyone a little off, the same way, all the time; the reference cell (the master) sees them where
the world says they are. Over many joints of many frames, the rigid motion that brings a cell's
views onto the reference's views of the same joints is its calibration error, and is undone.

Every cell the refiner has met has a slot in a few arrays, so that a merge learns from all its views and
corrects them in a few array operations.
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
# Correspondences one merge needs from a cell to count.
_MIN_JOINTS = 6


@dataclass
class _Slots:
    """Per cell (by slot): exponentially forgotten sums over correspondences p (cell) -> q (reference),
    world metres: weight (cells,), p and q (cells, 3), pq (cells, 3, 3); merges since the last solve; and
    the correction in force: rotation (cells, 3, 3), shift (cells, 3), corrected (cells,)."""

    weight: np.ndarray = field(default_factory=lambda: np.zeros(0))
    p: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    q: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    pq: np.ndarray = field(default_factory=lambda: np.zeros((0, 3, 3)))
    since_solved: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    rotation: np.ndarray = field(default_factory=lambda: np.zeros((0, 3, 3)))
    shift: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    corrected: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))

    def grow(self, n: int) -> None:
        """Add n slots: nothing learned, no correction."""
        self.weight = np.concatenate((self.weight, np.zeros(n)))
        self.p = np.concatenate((self.p, np.zeros((n, 3))))
        self.q = np.concatenate((self.q, np.zeros((n, 3))))
        self.pq = np.concatenate((self.pq, np.zeros((n, 3, 3))))
        self.since_solved = np.concatenate((self.since_solved, np.zeros(n, dtype=np.int64)))
        self.rotation = np.concatenate((self.rotation, np.tile(np.eye(3), (n, 1, 1))))
        self.shift = np.concatenate((self.shift, np.zeros((n, 3))))
        self.corrected = np.concatenate((self.corrected, np.zeros(n, dtype=bool)))


@dataclass
class CalibrationRefiner:
    """Learns a rigid correction (rotation (3, 3), translation (3,)) per cell against ``reference``."""

    reference: frozenset[str]
    _slot_of: dict[str, int] = field(default_factory=dict)
    _slots: _Slots = field(default_factory=_Slots)
    _cells: tuple[str, ...] | None = None
    _cell_slots: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.intp))
    _is_reference: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))

    def correct(
        self, positions: np.ndarray, cells: tuple[str, ...], out: np.ndarray | None = None
    ) -> np.ndarray:
        """Views' positions (people, views, joints, 3) with every learned correction applied: in ``out``
        if given (which may be positions itself), else in a copy, or positions itself if nothing applies."""
        slots, _ = self._of(cells)
        corrected = np.flatnonzero(self._slots.corrected[slots])
        if out is None:
            out = positions.copy() if corrected.size else positions
        elif out is not positions:
            out[...] = positions
        if corrected.size:
            slot = slots[corrected]
            # Each corrected view's points (3, people x joints) turned by its rotation, plus its shift.
            points = _by_axis(positions)[:, :, corrected].transpose(2, 0, 1, 3)
            turned = self._slots.rotation[slot] @ points.reshape(slot.size, 3, -1)
            turned += self._slots.shift[slot][:, :, None]
            _by_axis(out)[:, :, corrected] = turned.reshape(points.shape).transpose(1, 2, 0, 3)
        return out

    def learn(self, positions: np.ndarray, seen: np.ndarray, cells: tuple[str, ...]) -> None:
        """Take this merge's correspondences: joints seen (people, views, joints) by a cell and a
        reference cell at once; ``positions`` as the cells report them, before any correction."""
        slots, is_reference = self._of(cells)
        if not is_reference.any():
            return
        by_reference = seen[:, is_reference]
        count = by_reference.sum(axis=1)
        ref_seen = count > 0
        if not ref_seen.any():
            return
        xyz = _by_axis(positions)
        ref_pos = np.where(by_reference, xyz[:, :, is_reference], 0.0).sum(axis=2) / np.maximum(count, 1)
        both = seen & ref_seen[:, None] & ~is_reference[:, None]
        # Per view, a matrix over people x joints of its correspondences (zero where there is none): the
        # cell's points and a one; times the reference's points and a one, it holds all sums at once.
        n_people, n_views, n_joints = both.shape
        cell = np.empty((n_views, 4, n_people, n_joints))
        cell[:, :3] = np.where(both, xyz, 0.0).transpose(2, 0, 1, 3)
        cell[:, 3] = both.transpose(1, 0, 2)
        reference = np.ones((n_people * n_joints, 4))
        reference[:, :3] = ref_pos.reshape(3, -1).T
        sums = cell.reshape(n_views, 4, -1) @ reference
        learning = sums[:, 3, 3] >= _MIN_JOINTS
        if not learning.any():
            return
        s, slot, sums = self._slots, slots[learning], sums[learning]
        s.weight[slot] = _FORGET * s.weight[slot] + sums[:, 3, 3]
        s.p[slot] = _FORGET * s.p[slot] + sums[:, :3, 3]
        s.q[slot] = _FORGET * s.q[slot] + sums[:, 3, :3]
        s.pq[slot] = _FORGET * s.pq[slot] + sums[:, :3, :3]
        s.since_solved[slot] += 1
        # A calibration error changes slowly: solving every few merges follows it well enough.
        due = slot[(s.weight[slot] >= _MIN_SAMPLES) & (s.since_solved[slot] >= _SOLVE_EVERY)]
        if due.size:
            s.since_solved[due] = 0
            self._solve(due)

    def _of(self, cells: tuple[str, ...]) -> tuple[np.ndarray, np.ndarray]:
        """(views,) each cell's slot (new cells get one), and whether it is a reference cell."""
        if cells != self._cells:
            new = [c for c in dict.fromkeys(cells) if c not in self._slot_of]
            self._slots.grow(len(new))
            for cell in new:
                self._slot_of[cell] = len(self._slot_of)
            self._cells = cells
            self._cell_slots = np.array([self._slot_of[c] for c in cells], dtype=np.intp)
            self._is_reference = np.array([c in self.reference for c in cells], dtype=bool)
        return self._cell_slots, self._is_reference

    def _solve(self, slot: np.ndarray) -> None:
        # Kabsch: the rotation best taking the cell's centred points onto the reference's.
        s = self._slots
        weight = s.weight[slot][:, None]
        p_mean, q_mean = s.p[slot] / weight, s.q[slot] / weight
        covariance = s.pq[slot] / weight[..., None] - p_mean[:, :, None] * q_mean[:, None, :]
        u, _, vt = np.linalg.svd(covariance)
        v, ut = vt.transpose(0, 2, 1), u.transpose(0, 2, 1)
        flip = np.ones((slot.size, 3))
        flip[:, 2] = np.sign(np.linalg.det(v @ ut))
        rotation = (v * flip[:, None, :]) @ ut
        shift = q_mean - np.einsum("nkl,nl->nk", rotation, p_mean)
        turn = np.arccos(np.clip((np.trace(rotation, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0))
        ok = (turn <= _MAX_TURN_RAD) & (np.linalg.norm(q_mean - p_mean, axis=-1) <= _MAX_SHIFT_M)
        s.rotation[slot[ok]], s.shift[slot[ok]], s.corrected[slot[ok]] = rotation[ok], shift[ok], True


def _by_axis(positions: np.ndarray) -> np.ndarray:
    """(people, views, joints, 3) -> a view (3, people, views, joints): the fusion keeps its positions
    component-major, so that this is a contiguous array there and the sums over joints run over planes."""
    return positions.transpose(3, 0, 1, 2)
