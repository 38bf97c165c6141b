"""Which poses belong to the same person: cells' local user ids -> global person ids.

Each cell's users are matched to the known people by the distance of their body centres in world
coordinates from where each person is predicted to be (optimal assignment within a gate). A cell keeps
the person it was paired with before while the pairing stays inside the gate, so identities do not hop
between people who pass close by. A person's life: *tentative* when first seen, *confirmed* once seen in
``confirm_after`` merges (only confirmed people are reported), *lost* when unseen for ``lost_after_s``
and then *re-identified* if someone appears within ``reidentify_m`` of where they were predicted to be,
until they are forgotten after ``forget_after_s``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import linear_sum_assignment

from .joints import joint_index
from .pose import Frame

__all__ = ["IdentityParams", "IdentityTracker", "body_centres"]

_CORE = np.array([joint_index(n) for n in ("torso", "waist", "neck", "left_hip", "right_hip")])


@dataclass(frozen=True)
class IdentityParams:
    gate_m: float = 0.7
    keep_bonus_m: float = 0.3
    confirm_after: int = 3
    lost_after_s: float = 0.5
    reidentify_m: float = 1.5
    forget_after_s: float = 3.0
    max_speed_m_s: float = 3.0


def body_centres(frame: Frame) -> np.ndarray:
    """(users, 3) metres: mean of the tracked core joints (all tracked joints if no core joint is)."""
    core_ok = frame.position_confidence[:, _CORE] > 0
    core = np.where(core_ok[..., None], frame.positions[:, _CORE], 0.0).sum(axis=1)
    n_core = core_ok.sum(axis=1)
    all_ok = frame.position_confidence > 0
    every = np.where(all_ok[..., None], frame.positions, 0.0).sum(axis=1)
    n_all = all_ok.sum(axis=1)
    use_core = n_core > 0
    total = np.where(use_core[:, None], core, every)
    count = np.where(use_core, n_core, n_all)
    return total / np.maximum(count, 1)[:, None]


@dataclass
class _Person:
    centre: np.ndarray
    velocity: np.ndarray
    last_seen: float
    hits: int = 1

    def predicted(self, now: float, horizon_s: float) -> np.ndarray:
        # Extrapolate only briefly: someone out of sight may well have stopped or turned round.
        return self.centre + self.velocity * min(max(0.0, now - self.last_seen), horizon_s)


@dataclass
class IdentityTracker:
    """Global ids for the users of many cells, kept from merge to merge."""

    params: IdentityParams = field(default_factory=IdentityParams)
    _people: dict[int, _Person] = field(default_factory=dict)
    _pairing: dict[tuple[str, int], int] = field(default_factory=dict)
    _next_id: int = 1

    def assign(self, frames: list[Frame], now: float) -> list[np.ndarray]:
        """Global id (users,) int64 for each frame's users, in the order of ``frames``; -1 for users who
        are not yet confirmed people (they are left out of the merge)."""
        self._forget(now)
        predicted = {gid: p.predicted(now, self.params.lost_after_s) for gid, p in self._people.items()}
        seen: dict[int, list[np.ndarray]] = {}
        result = []
        for frame in frames:
            centres = body_centres(frame)
            ids = self._match(frame, centres, predicted, now)
            for gid, centre in zip(ids, centres):
                seen.setdefault(int(gid), []).append(centre)
            result.append(ids)
        self._pairing = {
            (frame.cell, int(u)): int(g) for frame, ids in zip(frames, result) for u, g in zip(frame.user_ids, ids)
        }
        for gid, centres in seen.items():
            self._update(gid, np.mean(centres, axis=0), now)
        confirmed = {g for g, p in self._people.items() if p.hits >= self.params.confirm_after}
        return [np.where(np.isin(ids, list(confirmed)), ids, -1) for ids in result]

    def _match(
        self, frame: Frame, centres: np.ndarray, predicted: dict[int, np.ndarray], now: float
    ) -> np.ndarray:
        known = list(predicted)
        ids = np.zeros(frame.n_users, dtype=np.int64)
        matched = np.zeros(frame.n_users, dtype=bool)
        if known and frame.n_users:
            where = np.stack([predicted[g] for g in known])
            cost = np.linalg.norm(centres[:, None, :] - where[None], axis=-1)
            lost = np.array([now - self._people[g].last_seen > self.params.lost_after_s for g in known])
            gate = np.where(lost, self.params.reidentify_m, self.params.gate_m)
            for u, uid in enumerate(frame.user_ids):
                previous = self._pairing.get((frame.cell, int(uid)))
                if previous in predicted:
                    cost[u, known.index(previous)] -= self.params.keep_bonus_m
            cost = np.where(cost <= gate[None, :], cost, 1e6)
            rows, cols = linear_sum_assignment(cost)
            ok = cost[rows, cols] < 1e6
            ids[rows[ok]] = np.asarray(known)[cols[ok]]
            matched[rows[ok]] = True
        for u in np.flatnonzero(~matched):
            # A newcomer: other cells that see the same person this merge will match it by position.
            ids[u] = self._next_id
            predicted[self._next_id] = centres[u]
            self._people[self._next_id] = _Person(centres[u], np.zeros(3), now, hits=0)
            self._next_id += 1
        return ids

    def _update(self, gid: int, centre: np.ndarray, now: float) -> None:
        person = self._people[gid]
        dt = now - person.last_seen
        if person.hits > 0 and dt > 1e-3:
            step = (centre - person.centre) / dt
            speed = float(np.linalg.norm(step))
            if speed > self.params.max_speed_m_s:
                step *= self.params.max_speed_m_s / speed
            person.velocity = 0.7 * person.velocity + 0.3 * step
        person.centre = centre
        person.last_seen = now
        person.hits += 1

    def _forget(self, now: float) -> None:
        horizon = now - self.params.forget_after_s
        self._people = {g: p for g, p in self._people.items() if p.last_seen >= horizon}
