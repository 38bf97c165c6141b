"""Which poses belong to the same person: cells' local user ids -> global person ids.

Each cell's users are matched to the known people by the distance of their body centres in world
coordinates (optimal assignment with a gate); a cell keeps the person it was paired with before while
the pairing stays inside the gate, so identities do not hop between people who pass close by.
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
    forget_after_s: float = 1.0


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
    last_seen: float


@dataclass
class IdentityTracker:
    """Global ids for the users of many cells, kept from merge to merge."""

    params: IdentityParams = field(default_factory=IdentityParams)
    _people: dict[int, _Person] = field(default_factory=dict)
    _pairing: dict[tuple[str, int], int] = field(default_factory=dict)
    _next_id: int = 1

    def assign(self, frames: list[Frame], now: float) -> list[np.ndarray]:
        """Global id (users,) int64 for each frame's users, in the order of ``frames``."""
        self._forget(now)
        seen: dict[int, list[np.ndarray]] = {}
        result = []
        for frame in frames:
            centres = body_centres(frame)
            ids = self._match(frame, centres)
            for gid, centre in zip(ids, centres):
                seen.setdefault(int(gid), []).append(centre)
            result.append(ids)
        pairing = {}
        for frame, ids in zip(frames, result):
            pairing.update({(frame.cell, int(u)): int(g) for u, g in zip(frame.user_ids, ids)})
        self._pairing = pairing
        for gid, centres in seen.items():
            self._people[gid] = _Person(np.mean(centres, axis=0), now)
        return result

    def _match(self, frame: Frame, centres: np.ndarray) -> np.ndarray:
        known = list(self._people)
        ids = np.zeros(frame.n_users, dtype=np.int64)
        matched = np.zeros(frame.n_users, dtype=bool)
        if known and frame.n_users:
            cost = np.linalg.norm(
                centres[:, None, :] - np.stack([self._people[g].centre for g in known])[None], axis=-1
            )
            for u, uid in enumerate(frame.user_ids):
                previous = self._pairing.get((frame.cell, int(uid)))
                if previous in known:
                    cost[u, known.index(previous)] -= self.params.keep_bonus_m
            rows, cols = linear_sum_assignment(cost)
            ok = cost[rows, cols] <= self.params.gate_m
            ids[rows[ok]] = np.asarray(known)[cols[ok]]
            matched[rows[ok]] = True
        for u in np.flatnonzero(~matched):
            ids[u] = self._next_id
            self._people[self._next_id] = _Person(centres[u], -np.inf)
            self._next_id += 1
        return ids

    def _forget(self, now: float) -> None:
        horizon = now - self.params.forget_after_s
        self._people = {g: p for g, p in self._people.items() if p.last_seen >= horizon}
