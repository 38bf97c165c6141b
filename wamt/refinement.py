"""Calibration refinement from the people themselves: a cell whose calibration is a little off sees
everyone a little off, the same way, all the time; the reference cell (the master) sees them where
the world says they are. Over many joints of many frames, the rigid motion that brings a cell's
views onto the reference's views of the same joints is its calibration error, and is undone. A cell
corrected so vouches for where people are as the reference does: a cell that never shares a person with the
reference learns from the cells that do, as its calibration was reached through them. Cells with no such path
are at least brought to agree with each other, all together (generalised Procrustes), and each group of them
that shares people is left where the mean of its cells' calibrations puts it: their errors being independent
and alike, that is on the whole nearer the world than one of them.

Every cell the refiner has met has a slot in a few arrays, so that a merge learns from all its views and
corrects them in a few array operations.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np
from scipy.sparse.csgraph import connected_components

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
# The hop count of a cell aligned only with cells that have no path to the reference either (its peers), and
# of one not corrected at all.
_PEERS = _HOPS + 1
_NONE = _HOPS + 2
# Rounds of the peers' alignment per solve. Each takes every peer halfway to where it and each cell it shares
# joints with would agree; started from the corrections in force, a few rounds follow them as they move.
_PEER_ROUNDS = 8
# Merges a cell may see people without ever sharing one with a cell nearer the reference before the refiner
# says that it cannot learn that cell's error (half a minute at 30 Hz).
_UNANCHORED_MERGES = 900


@dataclass
class _Slots:
    """Per cell (by slot), and per hop count (hops, cells, ...): exponentially forgotten sums over
    correspondences p (the cell) -> q (cells that many hops less one from the reference), world metres:
    weight (hops, cells), p and q (hops, cells, 3), pq (hops, cells, 3, 3); merges since the last solve; and
    the correction in force: rotation (cells, 3, 3), shift (cells, 3), and over how many hops it was learned
    (cells,), _PEERS for a cell aligned with its peers, _NONE for one not corrected. Between cells not reached
    (cells, cells, ...), sums over the joints both of a pair saw: weight, x and x x^T of the first, x_first
    x_second^T; and the merges since the peers were last solved."""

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
    pair_weight: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    pair_p: np.ndarray = field(default_factory=lambda: np.zeros((0, 0, 3)))
    pair_pp: np.ndarray = field(default_factory=lambda: np.zeros((0, 0, 3, 3)))
    pair_pq: np.ndarray = field(default_factory=lambda: np.zeros((0, 0, 3, 3)))
    peers_since_solved: int = 0

    def grow(self, n: int) -> None:
        """Add n slots: nothing learned, no correction."""
        self.weight = np.concatenate((self.weight, np.zeros((_HOPS, n))), axis=1)
        self.p = np.concatenate((self.p, np.zeros((_HOPS, n, 3))), axis=1)
        self.q = np.concatenate((self.q, np.zeros((_HOPS, n, 3))), axis=1)
        self.pq = np.concatenate((self.pq, np.zeros((_HOPS, n, 3, 3))), axis=1)
        self.since_solved = np.concatenate((self.since_solved, np.zeros(n, dtype=np.int64)))
        self.rotation = np.concatenate((self.rotation, np.tile(np.eye(3), (n, 1, 1))))
        self.shift = np.concatenate((self.shift, np.zeros((n, 3))))
        self.hops = np.concatenate((self.hops, np.full(n, _NONE, dtype=np.int64)))
        self.unanchored = np.concatenate((self.unanchored, np.zeros(n, dtype=np.int64)))
        pad = ((0, n), (0, n), (0, 0), (0, 0))
        self.pair_weight = np.pad(self.pair_weight, pad[:2])
        self.pair_p = np.pad(self.pair_p, pad[:3])
        self.pair_pp = np.pad(self.pair_pp, pad)
        self.pair_pq = np.pad(self.pair_pq, pad)


@dataclass
class CalibrationRefiner:
    """Learns a rigid correction (rotation (3, 3), translation (3,)) per cell against ``reference``."""

    reference: frozenset[str]
    _slot_of: dict[str, int] = field(default_factory=dict)
    _slots: _Slots = field(default_factory=_Slots)
    _cells: tuple[str, ...] | None = None
    _cell_slots: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.intp))
    _is_reference: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))

    def correct(self, positions: np.ndarray, cells: tuple[str, ...]) -> np.ndarray:
        """Views' positions (people, views, joints, 3) with every learned correction applied, in a copy, or
        positions itself if nothing applies."""
        slots, _ = self._of(cells)
        corrected = np.flatnonzero(self._slots.hops[slots] < _NONE)
        out = positions.copy() if corrected.size else positions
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
        # Each view's hops from the reference: 0 for a reference cell, more than _HOPS for one not reached.
        hops = np.where(is_reference, 0, s.hops[slots])
        learning = np.zeros(slots.size, dtype=bool)
        for hop in range(_HOPS):
            anchors, learners = hops == hop, hops > hop
            if anchors.any() and learners.any():
                learning |= self._take(positions, corrected, seen, slots, anchors, learners, hop)
        # Views of cells that have never shared a person with the reference or a cell reached from it (one that
        # has is soon reached too, and is nobody's peer).
        peers = ~is_reference & ~(s.weight[:, slots] > 0).any(axis=0)
        self._note_unanchored(seen, slots, peers, cells)
        if np.count_nonzero(peers) >= 2 and self._take_pairs(positions, seen, slots[peers], peers):
            s.peers_since_solved += 1
            if s.peers_since_solved >= _SOLVE_EVERY:
                s.peers_since_solved = 0
                self._solve_peers()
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

    def _take_pairs(self, positions: np.ndarray, seen: np.ndarray, slots: np.ndarray, peers: np.ndarray) -> bool:
        """Add the joints each two ``peers`` views (views,), of cells ``slots``, both see to their pair sums;
        whether any pair saw enough."""
        k = slots.size
        both = seen[:, peers].transpose(1, 0, 2).reshape(k, -1)  # (k, people x joints)
        x = np.where(seen[:, peers], _by_axis(positions)[:, :, peers], 0.0).transpose(2, 1, 3, 0).reshape(k, -1, 3)
        mask = both.astype(float)
        count = mask @ mask.T
        np.fill_diagonal(count, 0.0)
        a, b = np.nonzero(count >= _MIN_JOINTS)
        if not a.size:
            return False
        s, sa, sb = self._slots, slots[a], slots[b]
        s.pair_weight[sa, sb] = _FORGET * s.pair_weight[sa, sb] + count[a, b]
        s.pair_p[sa, sb] = _FORGET * s.pair_p[sa, sb] + np.einsum("anc,an->ac", x[a], mask[b])
        s.pair_pp[sa, sb] = _FORGET * s.pair_pp[sa, sb] + np.einsum("anc,and,an->acd", x[a], x[a], mask[b])
        s.pair_pq[sa, sb] = _FORGET * s.pair_pq[sa, sb] + np.einsum("anc,and->acd", x[a], x[b])
        return True

    def _solve_peers(self) -> None:
        """Align the cells not reached from the reference that have seen enough with others, each group of them
        joined by shared people kept where the mean of its calibrations puts it."""
        s = self._slots
        cells = np.flatnonzero(~(s.weight > 0).any(axis=0))  # the reference's cells have no pairs either
        weight = s.pair_weight[np.ix_(cells, cells)]
        cells = cells[weight.sum(axis=1) >= _MIN_SAMPLES]
        if cells.size < 2:
            return
        pair = np.ix_(cells, cells)
        w, p, pp, pq = s.pair_weight[pair], s.pair_p[pair], s.pair_pp[pair], s.pair_pq[pair]
        n_groups, group = connected_components(w > 0.0, directed=False)
        rotation, shift = s.rotation[cells], s.shift[cells]
        for _ in range(_PEER_ROUNDS):
            # Cell a's points (p[a, b]: its own, from the joints it shares with b) go halfway between where a and
            # b put those joints as corrected now: sums of that target, and of the points times it.
            q = np.einsum("acd,abd->abc", rotation, p) + np.einsum("bcd,bad->abc", rotation, p)
            q += w[:, :, None] * (shift[:, None, :] + shift[None, :, :])
            xq = np.einsum("abcd,aed->abce", pp, rotation) + np.einsum("abcd,bed->abce", pq, rotation)
            xq += p[:, :, :, None] * (shift[:, None, None, :] + shift[None, :, None, :])
            rotation, shift = _kabsch(w.sum(axis=1), p.sum(axis=1), 0.5 * q.sum(axis=1), 0.5 * xq.sum(axis=1))
            rotation, shift = _about_group_mean(rotation, shift, group, n_groups)
        p_mean = p.sum(axis=1) / w.sum(axis=1)[:, None]
        ok = _a_calibration_error(rotation, np.einsum("nkl,nl->nk", rotation, p_mean) + shift - p_mean)
        s.rotation[cells] = np.where(ok[:, None, None], rotation, np.eye(3))
        s.shift[cells] = np.where(ok[:, None], shift, 0.0)
        s.hops[cells] = np.where(ok, _PEERS, _NONE)

    def _note_unanchored(self, seen: np.ndarray, slots: np.ndarray, peers: np.ndarray,
                         cells: tuple[str, ...]) -> None:
        """Count the merges in which each ``peers`` view's cell sees someone, and say once when a cell has seen
        people for long without sharing one with a cell nearer the reference."""
        s = self._slots
        alone = seen.any(axis=(0, 2)) & peers
        alone &= s.unanchored[slots] < _UNANCHORED_MERGES  # said once: no need to count on
        if not alone.any():
            return
        s.unanchored[slots[alone]] += 1
        for v in np.flatnonzero(alone & (s.unanchored[slots] >= _UNANCHORED_MERGES)):
            log.warning("cell %s has seen people in %d merges but never one that the master (%s) or a cell "
                        "corrected through it saw at the same time: its calibration error cannot be learned, "
                        "only brought to agree with cells as far from the master; place the master where other "
                        "sensors see the same people", cells[v],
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
        s = self._slots
        weight = s.weight[hop, slot]
        rotation, shift = _kabsch(weight, s.p[hop, slot], s.q[hop, slot], s.pq[hop, slot])
        ok = _a_calibration_error(rotation, s.q[hop, slot] / weight[:, None] - s.p[hop, slot] / weight[:, None])
        s.rotation[slot[ok]], s.shift[slot[ok]], s.hops[slot[ok]] = rotation[ok], shift[ok], hop[ok] + 1


def _kabsch(weight: np.ndarray, p: np.ndarray, q: np.ndarray, pq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The rigid motions (rotation (n, 3, 3), shift (n, 3)) best taking points p onto points q, from sums over
    the pairs of points: weight (n,), p and q (n, 3), p q^T (n, 3, 3)."""
    p_mean, q_mean = p / weight[:, None], q / weight[:, None]
    covariance = pq / weight[:, None, None] - p_mean[:, :, None] * q_mean[:, None, :]
    u, _, vt = np.linalg.svd(covariance)
    v, ut = vt.transpose(0, 2, 1), u.transpose(0, 2, 1)
    flip = np.ones((weight.size, 3))
    flip[:, 2] = np.sign(np.linalg.det(v @ ut))
    rotation = (v * flip[:, None, :]) @ ut
    return rotation, q_mean - np.einsum("nkl,nl->nk", rotation, p_mean)


def _about_group_mean(rotation: np.ndarray, shift: np.ndarray, group: np.ndarray,
                      n_groups: int) -> tuple[np.ndarray, np.ndarray]:
    """Corrections (n, 3, 3), (n, 3) each followed by the inverse of its group's (n,) mean, so that within a
    group they agree as before and on the whole move nothing."""
    mean_rotation, mean_shift = np.zeros((n_groups, 3, 3)), np.zeros((n_groups, 3))
    np.add.at(mean_rotation, group, rotation)
    np.add.at(mean_shift, group, shift)
    mean_shift /= np.bincount(group, minlength=n_groups)[:, None]
    u, _, vt = np.linalg.svd(mean_rotation)
    flip = np.ones((n_groups, 3))
    flip[:, 2] = np.sign(np.linalg.det(u @ vt))
    back = ((u * flip[:, None, :]) @ vt).transpose(0, 2, 1)[group]  # the mean rotation's inverse
    return back @ rotation, np.einsum("nkl,nl->nk", back, shift - mean_shift[group])


def _a_calibration_error(rotation: np.ndarray, moved_m: np.ndarray) -> np.ndarray:
    """(n,) whether corrections turning by rotation (n, 3, 3) and moving the points they were learned on by
    moved_m (n, 3) on average are small enough to be calibration errors, not wrong matches."""
    turn_rad = np.arccos(np.clip((np.trace(rotation, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0))
    return (turn_rad <= _MAX_TURN_RAD) & (np.linalg.norm(moved_m, axis=-1) <= _MAX_SHIFT_M)


def _by_axis(positions: np.ndarray) -> np.ndarray:
    """(people, views, joints, 3) -> a view (3, people, views, joints): the fusion keeps its positions
    component-major, so that this is a contiguous array there and the sums over joints run over planes."""
    return positions.transpose(3, 0, 1, 2)
