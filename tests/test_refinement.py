"""Calibration refinement: a cell that is a little off is brought onto the reference cell."""

from __future__ import annotations

import numpy as np

from wamt import quaternion
from wamt.refinement import CalibrationRefiner

UP = np.array([0.0, 1.0, 0.0])


def points(rng: np.random.Generator, n_people: int = 1) -> np.ndarray:
    """(people, 1, joints, 3): bodies standing somewhere on a 4 m floor, joints spread like a body's."""
    centre = rng.uniform([-2, 0.9, 1], [2, 0.9, 4], size=(n_people, 1, 1, 3))
    return centre + rng.normal(scale=[0.25, 0.45, 0.12], size=(n_people, 1, 24, 3))


def test_a_cell_off_by_a_rigid_error_is_corrected_onto_the_reference():
    rng = np.random.default_rng(1)
    turn = quaternion.to_matrix(quaternion.from_axis_angle(UP, np.radians(2.0)))
    shift = np.array([0.03, -0.01, 0.02])
    refiner = CalibrationRefiner(frozenset({"master"}))
    for _ in range(60):
        truth = points(rng)
        seen_by_cell = truth @ turn.T + shift + rng.normal(scale=0.02, size=truth.shape)
        reference = truth + rng.normal(scale=0.02, size=truth.shape)
        views = np.concatenate([reference, seen_by_cell], axis=1)
        refiner.learn(views, np.ones(views.shape[:3], dtype=bool), ("master", "other"))
    truth = points(rng)
    corrected = refiner.correct(np.concatenate([truth, truth @ turn.T + shift], axis=1), ("master", "other"))
    np.testing.assert_allclose(corrected[:, :1], truth)
    assert np.abs(corrected[:, 1] - truth).max() < 0.01


def test_nothing_is_corrected_before_enough_joints_were_seen_together():
    rng = np.random.default_rng(2)
    refiner = CalibrationRefiner(frozenset({"master"}))
    truth = points(rng)
    views = np.concatenate([truth, truth + 0.1], axis=1)
    refiner.learn(views, np.ones(views.shape[:3], dtype=bool), ("master", "other"))
    np.testing.assert_array_equal(refiner.correct(views, ("master", "other")), views)


def test_a_shift_too_large_for_a_calibration_error_is_not_applied():
    rng = np.random.default_rng(3)
    refiner = CalibrationRefiner(frozenset({"master"}))
    for _ in range(60):
        truth = points(rng)
        views = np.concatenate([truth, truth + [1.5, 0.0, 0.0]], axis=1)
        refiner.learn(views, np.ones(views.shape[:3], dtype=bool), ("master", "other"))
    np.testing.assert_array_equal(refiner.correct(views, ("master", "other")), views)


def test_without_a_reference_view_nothing_is_learned():
    rng = np.random.default_rng(4)
    refiner = CalibrationRefiner(frozenset({"master"}))
    for _ in range(60):
        truth = points(rng)
        views = np.concatenate([truth, truth + 0.05], axis=1)
        refiner.learn(views, np.ones(views.shape[:3], dtype=bool), ("a", "b"))
    np.testing.assert_array_equal(refiner.correct(views, ("a", "b")), views)
