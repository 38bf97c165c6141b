"""Calibration refinement from the people themselves: a cell whose calibration is a little off sees
everyone a little off, the same way, all the time; the reference cell (the master) sees them where
the world says they are. Over many joints of many frames, the rigid motion that brings a cell's
views onto the reference's views of the same joints is its calibration error, and is undone. A cell
corrected so vouches for where people are as the reference does: a cell that never shares a person with the
reference learns from the cells that do, as its calibration was reached through them.

Every cell the refiner has met has a slot in a few arrays, so that a merge learns from all its views and
corrects them in a few array operations.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np

__all__ = ["CalibrationRefiner"]

log = logging.getLogger(__name__)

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
# How many cells away from the reference a correction may be learned: a cell that shares people with the
# reference learns from it (one hop), one that shares them only with such cells from those (two), and so on.
_HOPS = 3
# Merges a cell may see people without ever sharing one with a cell nearer the reference before the refiner
# says that it cannot learn that cell's error (half a minute at 30 Hz).
_UNANCHORED_MERGES = 900


@dataclass
class _Slots:
    """Per cell (by slot), and per hop count (hops, cells, ...): exponentially forgotten sums over
    correspondences p (the cell) -> q (cells that many hops less one from the reference), world metres:
    weight (hops, cells), p and q (hops, cells, 3), pq (hops, cells, 3, 3); merges since the last solve; and
    the correction in force: rotation (cells, 3, 3), shift (cells, 3), and over how many hops it was learned
    (cells,), more than _HOPS for a cell not corrected."""

    weight: np.ndarray = field(default_factory=lambda: np.zeros((_HOPS, 0)))
    p: np.ndarray = field(default_factory=lambda: np.zeros((_HOPS, 0, 3)))
    q: np.ndarray = field(default_factory=lambda: np.zeros((_HOPS, 0, 3)))
    pq: np.ndarray = field(default_factory=lambda: np.zeros((_HOPS, 0, 3, 3)))
    since_solved: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    rotation: np.ndarray = field(default_factory=lambda: np.zeros((0, 3, 3)))
    shift: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    hops: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    # Merges in which the cell saw someone while it had learned nothing yet, up to _UNANCHORED_MERGES.
    unanchored: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))

    def grow(self, n: int) -> None:
        """Add n slots: nothing learned, no correction."""
        self.weight = np.concatenate((self.weight, np.zeros((_HOPS, n))), axis=1)
        self.p = np.concatenate((self.p, np.zeros((_HOPS, n, 3))), axis=1)
        self.q = np.concatenate((self.q, np.zeros((_HOPS, n, 3))), axis=1)
        self.pq = np.concatenate((self.pq, np.zeros((_HOPS, n, 3, 3))), axis=1)
        self.since_solved = np.concatenate((self.since_solved, np.zeros(n, dtype=np.int64)))
        self.rotation = np.concatenate((self.rotation, np.tile(np.eye(3), (n, 1, 1))))
        self.shift = np.concatenate((self.shift, np.zeros((n, 3))))
        self.hops = np.concatenate((self.hops, np.full(n, _HOPS + 1, dtype=np.int64)))
        self.unanchored = np.concatenate((self.unanchored, np.zeros(n, dtype=np.int64)))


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
        corrected = np.flatnonzero(self._slots.hops[slots] <= _HOPS)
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

    def learn(
        self, positions: np.ndarray, corrected: np.ndarray, seen: np.ndarray, cells: tuple[str, ...]
    ) -> None:
        """Take this merge's correspondences: joints seen (people, views, joints) by a cell and by cells
        nearer the reference (the reference cells themselves, or cells corrected over fewer hops), the first
        as the cell reports them (``positions``), the others with their corrections in force
        (``corrected``)."""
        slots, is_reference = self._of(cells)
        s = self._slots
        # Each view's hops from the reference: 0 for a reference cell, more than _HOPS for one not corrected.
        hops = np.where(is_reference, 0, s.hops[slots])
        learning = np.zeros(slots.size, dtype=bool)
        for hop in range(_HOPS):
            anchors, learners = hops == hop, hops > hop
            if anchors.any() and learners.any():
                learning |= self._take(positions, corrected, seen, slots, anchors, learners, hop)
        self._note_unanchored(seen, slots, is_reference, cells)
        if not learning.any():
            return
        slot = slots[learning]
        s.since_solved[slot] += 1
        # A calibration error changes slowly: solving every few merges follows it well enough. Over the fewest
        # hops that have seen enough: each hop adds the error left in the cells it goes through.
        enough = s.weight[:, slot] >= _MIN_SAMPLES  # (hops, k)
        due = enough.any(axis=0) & (s.since_solved[slot] >= _SOLVE_EVERY)
        if due.any():
            s.since_solved[slot[due]] = 0
            self._solve(slot[due], enough[:, due].argmax(axis=0))

    def _take(self, positions: np.ndarray, corrected: np.ndarray, seen: np.ndarray, slots: np.ndarray,
              anchors: np.ndarray, learners: np.ndarray, hop: int) -> np.ndarray:
        """Add the correspondences of the ``learners`` views (views,) with the mean of the ``anchors`` views
        seeing the same joints to the sums of ``hop``; (views,) which views learned."""
        by_anchor = seen & anchors[None, :, None]
        count = by_anchor.sum(axis=1)
        anchored = count > 0
        if not anchored.any():
            return np.zeros(slots.size, dtype=bool)
        xyz = _by_axis(positions)
        anchor_pos = np.where(by_anchor, _by_axis(corrected), 0.0).sum(axis=2) / np.maximum(count, 1)
        both = seen & anchored[:, None] & learners[None, :, None]
        # Per view, a matrix over people x joints of its correspondences (zero where there is none): the
        # cell's points and a one; times the anchors' points and a one, it holds all sums at once.
        n_people, n_views, n_joints = both.shape
        cell = np.empty((n_views, 4, n_people, n_joints))
        cell[:, :3] = np.where(both, xyz, 0.0).transpose(2, 0, 1, 3)
        cell[:, 3] = both.transpose(1, 0, 2)
        reference = np.ones((n_people * n_joints, 4))
        reference[:, :3] = anchor_pos.reshape(3, -1).T
        sums = cell.reshape(n_views, 4, -1) @ reference
        learning = sums[:, 3, 3] >= _MIN_JOINTS
        if learning.any():
            s, slot, sums = self._slots, slots[learning], sums[learning]
            s.weight[hop, slot] = _FORGET * s.weight[hop, slot] + sums[:, 3, 3]
            s.p[hop, slot] = _FORGET * s.p[hop, slot] + sums[:, :3, 3]
            s.q[hop, slot] = _FORGET * s.q[hop, slot] + sums[:, 3, :3]
            s.pq[hop, slot] = _FORGET * s.pq[hop, slot] + sums[:, :3, :3]
        return learning

    def _note_unanchored(self, seen: np.ndarray, slots: np.ndarray, is_reference: np.ndarray,
                         cells: tuple[str, ...]) -> None:
        """Count the merges in which each view's cell sees someone with nothing learned yet, and say once
        when a cell has seen people for long without sharing one with a cell nearer the reference."""
        s = self._slots
        alone = seen.any(axis=(0, 2)) & ~is_reference & ~(s.weight[:, slots] > 0).any(axis=0)
        alone &= s.unanchored[slots] < _UNANCHORED_MERGES  # said once: no need to count on
        if not alone.any():
            return
        s.unanchored[slots[alone]] += 1
        for v in np.flatnonzero(alone & (s.unanchored[slots] >= _UNANCHORED_MERGES)):
            log.warning("cell %s has seen people in %d merges but never one that the master (%s) or a cell "
                        "corrected through it saw at the same time: its calibration error cannot be learned; "
                        "place the master where other sensors see the same people", cells[v],
                        _UNANCHORED_MERGES, ", ".join(sorted(self.reference)))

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

    def _solve(self, slot: np.ndarray, hop: np.ndarray) -> None:
        # Kabsch: the rotation best taking the cell's centred points onto the anchors', from the sums of hop.
        s = self._slots
        weight = s.weight[hop, slot][:, None]
        p_mean, q_mean = s.p[hop, slot] / weight, s.q[hop, slot] / weight
        covariance = s.pq[hop, slot] / weight[..., None] - p_mean[:, :, None] * q_mean[:, None, :]
        u, _, vt = np.linalg.svd(covariance)
        v, ut = vt.transpose(0, 2, 1), u.transpose(0, 2, 1)
        flip = np.ones((slot.size, 3))
        flip[:, 2] = np.sign(np.linalg.det(v @ ut))
        rotation = (v * flip[:, None, :]) @ ut
        shift = q_mean - np.einsum("nkl,nl->nk", rotation, p_mean)
        turn = np.arccos(np.clip((np.trace(rotation, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0))
        ok = (turn <= _MAX_TURN_RAD) & (np.linalg.norm(q_mean - p_mean, axis=-1) <= _MAX_SHIFT_M)
        s.rotation[slot[ok]], s.shift[slot[ok]], s.hops[slot[ok]] = rotation[ok], shift[ok], hop[ok] + 1


def _by_axis(positions: np.ndarray) -> np.ndarray:
    """(people, views, joints, 3) -> a view (3, people, views, joints): the fusion keeps its positions
    component-major, so that this is a contiguous array there and the sums over joints run over planes."""
    return positions.transpose(3, 0, 1, 2)
