"""Merge strategies: many views of each person -> one most probable pose per person.

A strategy is a function ``Views -> Merged``, vectorised over people and joints; the only loop a strategy
may have is over the (few) views.
"""

from __future__ import annotations

from dataclasses import dataclass
from types import MappingProxyType
from typing import Callable, Mapping

import numpy as np

from . import quaternion

__all__ = ["Views", "Merged", "Strategy", "STRATEGIES", "merge_paper", "strategy"]


@dataclass(frozen=True, slots=True, eq=False)
class Views:
    """The world-frame observations of ``people`` persons by ``views`` cells.

    positions: (people, views, joints, 3) metres; rotations: (people, views, joints, 4) xyzw;
    position_confidence, rotation_confidence, weights: (people, views, joints). A view that does not
    see a person has confidence 0 there (values NaN).
    """

    positions: np.ndarray
    rotations: np.ndarray
    position_confidence: np.ndarray
    rotation_confidence: np.ndarray
    weights: np.ndarray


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
Blend = Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]


def _lerp(a: np.ndarray, b: np.ndarray, t: np.ndarray) -> np.ndarray:
    return a + (b - a) * t[..., None]


def _paper_blend(
    values: np.ndarray, confidence: np.ndarray, weights: np.ndarray, blend: Blend
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The paper's per-joint rule over the views axis (axis 1).

    Keep only the values of the highest confidence present; the first kept value starts the result and
    each further one pulls it towards itself by ``w / (sum of weights so far + w)``.
    values (people, views, joints, D), confidence and weights (people, views, joints)
    -> values (people, joints, D), confidence (people, joints), weights (people, joints).
    """
    n_people, n_views, n_joints, dim = values.shape
    best = confidence.max(axis=1, initial=0.0)
    keep = (confidence == best[:, None, :]) & (best[:, None, :] > 0.0)
    result = np.full((n_people, n_joints, dim), np.nan)
    total = np.zeros((n_people, n_joints))
    for v in range(n_views):
        k = keep[:, v]
        w = np.where(k, weights[:, v], 0.0)
        new_total = total + w
        ratio = np.divide(w, new_total, out=np.zeros_like(w), where=new_total > 0.0)
        first = k & (total == 0.0)
        start = np.where(first[..., None], values[:, v], result)
        blended = blend(np.where(np.isnan(start), values[:, v], start), values[:, v], ratio)
        result = np.where((k & ~first)[..., None], blended, start)
        total = new_total
    return result, best, total


def merge_paper(views: Views) -> Merged:
    """Schönauer and Kaufmann (2011): highest confidence only, blended by sensor count."""
    positions, pconf, weights = _paper_blend(
        views.positions, views.position_confidence, views.weights, _lerp
    )
    rotations, rconf, _ = _paper_blend(
        views.rotations, views.rotation_confidence, views.weights, quaternion.slerp
    )
    return Merged(positions, rotations, pconf, rconf, weights)


STRATEGIES: Mapping[str, Strategy] = MappingProxyType({"paper": merge_paper})


def strategy(name: str) -> Strategy:
    """The merge strategy of that name; KeyError lists the known ones."""
    try:
        return STRATEGIES[name]
    except KeyError:
        raise KeyError(f"unknown merge strategy {name!r}; strategies are: {', '.join(STRATEGIES)}") from None
