"""Merge strategies: many views of each person -> one most probable pose per person.

A strategy is a callable ``Views -> Merged``, vectorised over people and joints; the only loop a strategy
may have is over the (few) views. A strategy may keep state from merge to merge (filters, per-view
decisions), so a node makes its own from a factory in :data:`STRATEGIES`.
"""

from __future__ import annotations

from dataclasses import dataclass
from types import MappingProxyType
from typing import Any, Callable, Mapping

import numpy as np

from . import quaternion
from .joints import N_JOINTS

__all__ = ["Views", "Merged", "Strategy", "STRATEGIES", "merge_paper", "strategy"]


@dataclass(frozen=True, slots=True, eq=False)
class Views:
    """The world-frame observations of ``people`` persons by ``views`` cells, at merge time ``time``.

    positions: (people, views, joints, 3) metres; rotations: (people, views, joints, 4) xyzw;
    position_confidence, rotation_confidence, weights: (people, views, joints). A view that does not
    see a person has confidence 0 there (values NaN).
    person_ids: (people,) global ids; view_cells: the cell of each view; local_ids: (people, views)
    the cell's own user id, -1 where the view does not see the person; view_times: (views,) the frames'
    timestamps, seconds; sensor_positions: (views, 3) world metres; sensor_axes: (views, 3) unit view
    directions, world; noise_m, noise_per_m2: (views,) the
    sensor model's position noise (see :class:`wamt.sensor.SensorModel`). Sensor fields are NaN for a
    cell with no single sensor behind it (a node below).
    """

    positions: np.ndarray
    rotations: np.ndarray
    position_confidence: np.ndarray
    rotation_confidence: np.ndarray
    weights: np.ndarray
    person_ids: np.ndarray
    view_cells: tuple[str, ...]
    local_ids: np.ndarray
    view_times: np.ndarray
    sensor_positions: np.ndarray
    sensor_axes: np.ndarray
    noise_m: np.ndarray
    noise_per_m2: np.ndarray
    time: float

    @classmethod
    def of_poses(
        cls,
        positions: np.ndarray,
        rotations: np.ndarray,
        position_confidence: np.ndarray,
        rotation_confidence: np.ndarray,
        weights: np.ndarray,
        time: float = 0.0,
    ) -> Views:
        """Views of known poses alone: people 0.., views "0".. that saw everyone, no sensor model."""
        n_people, n_views = positions.shape[:2]
        return cls(
            positions, rotations, position_confidence, rotation_confidence, weights,
            person_ids=np.arange(n_people), view_cells=tuple(str(v) for v in range(n_views)),
            local_ids=np.tile(np.arange(n_people)[:, None], (1, n_views)),
            view_times=np.full(n_views, time), sensor_positions=np.full((n_views, 3), np.nan),
            sensor_axes=np.full((n_views, 3), np.nan),
            noise_m=np.full(n_views, np.nan), noise_per_m2=np.full(n_views, np.nan), time=time,
        )


@dataclass(frozen=True, slots=True, eq=False)
class Merged:
    """One pose per person: positions (people, joints, 3), rotations (people, joints, 4), and
    position_confidence, rotation_confidence, weights (people, joints)."""

    positions: np.ndarray
    rotations: np.ndarray
    position_confidence: np.ndarray
    rotation_confidence: np.ndarray
    weights: np.ndarray


Strategy = Callable[[Views], Merged]


def _highest(confidence: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The highest confidence per (person, joint) over the views, and which views have it (> 0)."""
    best = confidence.max(axis=1, initial=0.0)
    return best, (confidence == best[:, None, :]) & (best[:, None, :] > 0.0)


def _paper_positions(
    positions: np.ndarray, confidence: np.ndarray, weights: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The paper's rule for positions: pulling a running result towards each kept value by
    ``w / (weights so far + w)`` ends at the kept values' weighted mean, so it is computed as that."""
    best, keep = _highest(confidence)
    w = np.where(keep, weights, 0.0)
    total = w.sum(axis=1)
    mean = np.einsum("pvj,pvjd->pjd", w, np.where(keep[..., None], positions, 0.0))
    mean /= np.where(total > 0.0, total, 1.0)[..., None]
    # Kept values that all weigh nothing: like the running blend, the last one stands.
    last = keep.shape[1] - 1 - np.argmax(keep[:, ::-1], axis=1)
    last_value = np.take_along_axis(positions, last[:, None, :, None], axis=1)[:, 0]
    result = np.where((total > 0.0)[..., None], mean, np.where(keep.any(axis=1)[..., None], last_value, np.nan))
    return result, best, total


def _paper_rotations(
    values: np.ndarray, confidence: np.ndarray, weights: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The paper's rule for rotations: keep the highest confidence; the first kept value starts the
    result and each further one pulls it towards itself by ``w / (weights so far + w)`` (slerp).
    values (people, views, joints, 4), confidence and weights (people, views, joints)."""
    n_people, n_views, n_joints, dim = values.shape
    best, keep = _highest(confidence)
    result = np.full((n_people, n_joints, dim), np.nan)
    total = np.zeros((n_people, n_joints))
    for v in range(n_views):
        k = keep[:, v]
        w = np.where(k, weights[:, v], 0.0)
        new_total = total + w
        ratio = np.divide(w, new_total, out=np.zeros_like(w), where=new_total > 0.0)
        first = k & (total == 0.0)
        start = np.where(first[..., None], values[:, v], result)
        if (k & ~first).any():
            blended = quaternion.slerp(np.where(np.isnan(start), values[:, v], start), values[:, v], ratio)
            start = np.where((k & ~first)[..., None], blended, start)
        result = start
        total = new_total
    return result, best


def merge_paper(views: Views) -> Merged:
    """Schönauer and Kaufmann (2011): highest confidence only, blended by sensor count."""
    if views.positions.shape[1] == 0:
        n_people = views.positions.shape[0]
        nothing = np.zeros((n_people, N_JOINTS))
        return Merged(np.full((n_people, N_JOINTS, 3), np.nan), np.full((n_people, N_JOINTS, 4), np.nan),
                      nothing, nothing.copy(), nothing.copy())
    positions, pconf, weights = _paper_positions(views.positions, views.position_confidence, views.weights)
    rotations, rconf = _paper_rotations(views.rotations, views.rotation_confidence, views.weights)
    return Merged(positions, rotations, pconf, rconf, weights)


def _paper(settings: Any = None, reference: frozenset[str] = frozenset()) -> Strategy:
    return merge_paper


def _wamt(settings: Any = None, reference: frozenset[str] = frozenset()) -> Strategy:
    # wamt.fusion builds on this module's Views and Merged, so it is imported when first asked for.
    from .fusion import WamtFusion

    return WamtFusion(settings, reference)


#: Factories of the built-in strategies, by name; each takes the settings of strategy ``wamt``.
STRATEGIES: Mapping[str, Callable[..., Strategy]] = MappingProxyType({"paper": _paper, "wamt": _wamt})


def strategy(name: str, settings: Any = None, reference: frozenset[str] = frozenset()) -> Strategy:
    """A new strategy of that name (``wamt`` with ``settings``, a FusionSettings, or its defaults);
    ``reference`` names the cells whose calibration defines the world (the rig's master)."""
    try:
        factory = STRATEGIES[name]
    except KeyError:
        raise KeyError(f"unknown merge strategy {name!r}; strategies are: {', '.join(STRATEGIES)}") from None
    return factory(settings, reference)
