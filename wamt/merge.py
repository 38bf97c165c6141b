"""Merge strategies: many views of each person -> one most probable pose per person.

A strategy is a callable ``Views -> Merged``, vectorised over people, views and joints: array operations,
or a compiled kernel (numba) where many small steps per joint would cost more in numpy's per-call overhead
than in arithmetic; never a Python loop over people or joints. A strategy may keep state from merge to
merge (filters, per-view decisions), so a node makes its own from a factory in :data:`STRATEGIES`.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any, Callable, Mapping, Protocol, runtime_checkable

import numpy as np

__all__ = ["Views", "Merged", "Strategy", "ProfilingStrategy", "STRATEGIES", "merge_paper", "strategy"]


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

    def joint_mean_m(self, joint: int) -> np.ndarray:
        """(people, 3) world metres: each person's ``joint`` averaged over the views that hold it, NaN where
        none does."""
        held = self.position_confidence[:, :, joint] > 0
        total = np.where(held[..., None], self.positions[:, :, joint], 0.0).sum(axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            return total / held.sum(axis=1)[:, None]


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


@runtime_checkable
class ProfilingStrategy(Protocol):
    """A strategy that learns each person's skeleton and can be given skeletons learned elsewhere."""

    def __call__(self, views: Views) -> Merged: ...

    def skeleton_profiles(self) -> dict[int, np.ndarray]:
        """Learned bone lengths (bones,) metres by person id (NaN for a bone never seen clearly)."""
        ...

    def adopt_profiles(self, profiles: Mapping[int, np.ndarray]) -> int:
        """Take these bone lengths for the people with these ids; how many of them are tracked."""
        ...


# Just below one: arccos then stays above 1.5e-8, where sin(t theta) / sin(theta) is t to rounding, so the
# slerp weights need no lerp fallback for (nearly) parallel quaternions and never divide by zero.
_BELOW_ONE = np.nextafter(1.0, 0.0)
_LOWEST = np.finfo(np.float64).min
_SMALLEST = np.finfo(np.float64).smallest_subnormal


def _by_view(a: np.ndarray) -> np.ndarray:
    """(people, views, joints, *components) -> (views, *components, people * joints): one row per
    (person, joint), components first so that per-row factors broadcast without a trailing axis."""
    n_people, n_views, n_joints = a.shape[:3]
    return a.transpose(1, *range(3, a.ndim), 0, 2).reshape(n_views, *a.shape[3:], n_people * n_joints)


@functools.cache
def _lower_ones(n: int) -> np.ndarray:
    """The n x n lower triangle of ones, read-only: its product with n values gives their running sums."""
    ones = np.tri(n)
    ones.setflags(write=False)
    return ones


def _highest(confidence: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The highest confidence per row over the views (axis 0), and which views have it (> 0)."""
    best = confidence.max(axis=0, initial=0.0)
    return best, (confidence == best) & (best > 0.0)


def _paper_positions(
    positions: np.ndarray, confidence: np.ndarray, weights: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The paper's rule for positions: pulling a running result towards each kept value by
    ``w / (weights so far + w)`` ends at the kept values' weighted mean, so it is computed as that.
    positions (views, 3, rows), confidence and weights (views, rows) -> positions (rows, 3), confidence
    and total weight (rows)."""
    best, keep = _highest(confidence)
    w = weights * keep
    total = w.sum(axis=0)
    # Unseen values are NaN, and NaN times a zero weight is NaN: finite stand-ins that weigh nothing.
    x = np.fmax(positions, _LOWEST)
    result = np.full((total.size, x.shape[1]), np.nan)
    np.divide(np.einsum("vn,vdn->dn", w, x), total, out=result.T, where=total > 0.0)
    # Kept values that all weigh nothing never pull the first one away. A total > 0 implies best > 0.
    if np.count_nonzero(total) < np.count_nonzero(best):
        rows = np.flatnonzero((total == 0.0) & (best > 0.0))
        result[rows] = x[keep.argmax(axis=0)[rows], :, rows]
    return result, best, total


def _paper_rotations(
    values: np.ndarray, confidence: np.ndarray, weights: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The paper's rule for rotations: keep the highest confidence; the first kept value starts the
    result and each further one pulls it towards itself by ``w / (weights so far + w)`` (slerp).
    values (views, 4, rows), confidence and weights (views, rows) -> rotations (rows, 4), confidence (rows).

    One slerp per view over every row: a row starts as its first view's value if it keeps it, else as zero,
    which the view of its first kept value pulls all the way there whatever its weight; views whose value
    a row does not keep pull it by 0, which leaves it exactly as it is.
    """
    n_views, _, n_rows = values.shape
    best, keep = _highest(confidence)
    w = weights * keep
    # Weights so far, as a product with a triangle of ones: np.cumsum along the views costs 3x as much.
    totals = _lower_ones(n_views) @ w
    pulls = np.empty((2, n_views, n_rows))  # 1 - t and t
    np.divide(w, np.maximum(totals, _SMALLEST, out=totals), out=pulls[1])
    pulls[1, keep.argmax(axis=0), np.arange(n_rows)] = 1.0  # even a first kept value that weighs nothing
    np.subtract(1.0, pulls[1], out=pulls[0])
    # Unseen values are NaN, and NaN times a zero pull is NaN: finite stand-ins (their pull is 0).
    q = np.fmin(values, 2.0)
    q[0] *= keep[0]
    # Each step leaves the result in place of the view it blended in, so a and b are neighbours.
    dot_terms, d = np.empty((4, n_rows)), np.empty(n_rows)
    # theta, (1 - t) theta and t theta, then their sines in place: one call for the three.
    x = np.empty((3, n_rows))
    sin_theta, ab_weights, b_weight = x[0], x[1:], x[2]
    for k in range(1, n_views):
        a, b = q[k - 1], q[k]
        # Summed from +0.0 like the reference, so that a zero dot is +0.0 and does not flip b.
        dot = np.multiply(a, b, out=dot_terms).sum(axis=0, initial=0.0)
        np.minimum(np.abs(dot, out=d), _BELOW_ONE, out=d)
        np.multiply(pulls[:, k], np.arccos(d, out=x[0]), out=ab_weights)
        np.sin(x, out=x)
        np.divide(ab_weights, sin_theta, out=ab_weights)
        # Towards -b where a.b < 0: the shorter arc.
        np.copysign(b_weight, dot, out=b_weight)
        pair = q[k - 1:k + 1]
        np.multiply(pair, ab_weights[:, None], out=pair)
        np.add(a, b, out=b)
    result = q[-1].T.copy()
    result[best == 0.0] = np.nan
    return result, best


def merge_paper(views: Views) -> Merged:
    """Schönauer and Kaufmann (2011): highest confidence only, blended by sensor count."""
    n_people, n_views, n_joints = views.weights.shape
    if n_views == 0:
        nothing = np.zeros((n_people, n_joints))
        return Merged(np.full((n_people, n_joints, 3), np.nan), np.full((n_people, n_joints, 4), np.nan),
                      nothing, nothing.copy(), nothing.copy())
    weights = _by_view(views.weights)
    positions, pconf, total = _paper_positions(
        _by_view(views.positions), _by_view(views.position_confidence), weights
    )
    rotations, rconf = _paper_rotations(_by_view(views.rotations), _by_view(views.rotation_confidence), weights)
    shape = (n_people, n_joints)
    return Merged(positions.reshape(*shape, 3), rotations.reshape(*shape, 4), pconf.reshape(shape),
                  rconf.reshape(shape), total.reshape(shape))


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
