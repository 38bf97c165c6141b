"""Calibration refinement: a cell that is a little off is brought onto the reference cell, or onto cells
brought onto it already."""

from __future__ import annotations

import numpy as np

from wamt import quaternion
from wamt.refinement import CalibrationRefiner

UP = np.array([0.0, 1.0, 0.0])


def points(rng: np.random.Generator, n_people: int = 1) -> np.ndarray:
    """(people, 1, joints, 3): bodies standing somewhere on a 4 m floor, joints spread like a body's."""
    centre = rng.uniform([-2, 0.9, 1], [2, 0.9, 4], size=(n_people, 1, 1, 3))
    return centre + rng.normal(scale=[0.25, 0.45, 0.12], size=(n_people, 1, 24, 3))


def merge(refiner: CalibrationRefiner, views: np.ndarray, cells: tuple[str, ...], seen: np.ndarray | None = None):
    """One merge's use of the refiner, as the fusion makes it: correct the views, learn from both."""
    seen = np.ones(views.shape[:3], dtype=bool) if seen is None else seen
    corrected = refiner.correct(views, cells)
    refiner.learn(views, corrected, seen, cells)
    return corrected


def seen_by(cells: list[bool], views: np.ndarray) -> np.ndarray:
    """(people, views, joints): every joint seen by the views flagged, none by the others."""
    return np.broadcast_to(np.array(cells)[None, :, None], views.shape[:3])


def rigid(degrees: float, shift: list[float]):
    """A calibration error: points (..., 3) -> turned about the vertical and shifted."""
    turn = quaternion.to_matrix(quaternion.from_axis_angle(UP, np.radians(degrees)))
    return lambda p: p @ turn.T + np.array(shift)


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
        merge(refiner, views, ("master", "other"))
    truth = points(rng)
    corrected = refiner.correct(np.concatenate([truth, truth @ turn.T + shift], axis=1), ("master", "other"))
    np.testing.assert_allclose(corrected[:, :1], truth)
    assert np.abs(corrected[:, 1] - truth).max() < 0.01


def test_nothing_is_corrected_before_enough_joints_were_seen_together():
    rng = np.random.default_rng(2)
    refiner = CalibrationRefiner(frozenset({"master"}))
    truth = points(rng)
    views = np.concatenate([truth, truth + 0.1], axis=1)
    merge(refiner, views, ("master", "other"))
    np.testing.assert_array_equal(refiner.correct(views, ("master", "other")), views)


def test_a_shift_too_large_for_a_calibration_error_is_not_applied():
    rng = np.random.default_rng(3)
    refiner = CalibrationRefiner(frozenset({"master"}))
    for _ in range(60):
        truth = points(rng)
        views = np.concatenate([truth, truth + [1.5, 0.0, 0.0]], axis=1)
        merge(refiner, views, ("master", "other"))
    np.testing.assert_array_equal(refiner.correct(views, ("master", "other")), views)


def test_two_cells_without_the_reference_meet_halfway():
    rng = np.random.default_rng(4)
    refiner = CalibrationRefiner(frozenset({"master"}))
    for _ in range(120):
        truth = points(rng)
        views = np.concatenate([truth, truth + [0.06, 0.0, -0.04]], axis=1)
        merge(refiner, views, ("a", "b"))
    truth = points(rng)
    corrected = refiner.correct(np.concatenate([truth, truth + [0.06, 0.0, -0.04]], axis=1), ("a", "b"))
    np.testing.assert_allclose(corrected - truth, np.broadcast_to([0.03, 0.0, -0.02], corrected.shape), atol=1e-6)


def test_a_cell_that_never_shares_a_person_with_the_reference_is_corrected_through_one_that_does():
    rng = np.random.default_rng(5)
    near, far = rigid(1.5, [0.02, 0.0, -0.02]), rigid(-3.0, [-0.03, 0.01, 0.02])
    cells = ("master", "near", "far")
    refiner = CalibrationRefiner(frozenset({"master"}))
    for k in range(400):
        truth = points(rng)
        # People walk where the master and the near cell see them, or where the near and the far cell do.
        by = [True, True, False] if k % 2 == 0 else [False, True, True]
        views = np.concatenate([truth, near(truth), far(truth)], axis=1)
        views += rng.normal(scale=0.02, size=views.shape)
        merge(refiner, views, cells, seen_by(by, views))
    truth = points(rng)
    corrected = refiner.correct(np.concatenate([truth, near(truth), far(truth)], axis=1), cells)
    assert np.abs(far(truth) - truth).max() > 0.1
    assert np.abs(corrected[:, 2] - truth).max() < 0.02
    assert np.abs(corrected[:, 1] - truth).max() < 0.015


def test_cells_with_no_path_to_the_reference_agree_where_their_errors_average():
    rng = np.random.default_rng(6)
    errors = rigid(1.0, [0.02, 0.0, 0.0]), rigid(-2.0, [0.0, 0.0, 0.03]), rigid(2.5, [-0.03, 0.0, 0.01])
    cells = ("master", "a", "b", "c")
    refiner = CalibrationRefiner(frozenset({"master"}))
    for k in range(300):
        truth = points(rng)
        views = np.concatenate([truth] + [error(truth) for error in errors], axis=1)
        views += rng.normal(scale=0.02, size=views.shape)
        # People walk where a and b see them, or where b and c do; never where the master does.
        by = [False, True, True, False] if k % 2 else [False, False, True, True]
        merge(refiner, views, cells, seen_by(by, views))
    truth = points(rng)
    views = np.concatenate([truth] + [error(truth) for error in errors], axis=1)
    corrected = refiner.correct(views, cells)
    assert np.abs(corrected[:, 1:] - corrected[:, 1:2]).max() < 0.005
    # Where the three of them on the whole put people: with no anchor, nearer the truth than most of them.
    assert np.abs(corrected[:, 1:] - views[:, 1:].mean(axis=1, keepdims=True)).max() < 0.005
    assert np.abs(corrected[:, 1:] - truth).max() < 0.5 * np.abs(views[:, 1:] - truth).max()


def test_a_cell_alone_with_no_path_to_the_reference_is_left_as_it_is():
    rng = np.random.default_rng(8)
    refiner = CalibrationRefiner(frozenset({"master"}))
    for _ in range(200):
        truth = points(rng)
        views = np.concatenate([truth, truth + 0.05], axis=1)
        merge(refiner, views, ("master", "a"), seen_by([False, True], views))
    np.testing.assert_array_equal(refiner.correct(views, ("master", "a")), views)


def test_cells_brought_to_agree_are_taken_onto_the_reference_once_they_share_people_with_it():
    rng = np.random.default_rng(9)
    a, b = rigid(1.5, [0.02, 0.0, -0.02]), rigid(-2.0, [-0.03, 0.01, 0.02])
    cells = ("master", "a", "b")
    refiner = CalibrationRefiner(frozenset({"master"}))
    for k in range(600):
        truth = points(rng)
        views = np.concatenate([truth, a(truth), b(truth)], axis=1)
        views += rng.normal(scale=0.02, size=views.shape)
        merge(refiner, views, cells, seen_by([k >= 300, True, True], views))
    truth = points(rng)
    corrected = refiner.correct(np.concatenate([truth, a(truth), b(truth)], axis=1), cells)
    assert np.abs(corrected[:, 1:] - truth).max() < 0.015


def test_a_cell_seeing_people_no_anchor_sees_is_reported_once(caplog):
    rng = np.random.default_rng(7)
    cells = ("master", "a", "b")
    refiner = CalibrationRefiner(frozenset({"master"}))
    truth = points(rng)
    views = np.concatenate([truth, truth, truth], axis=1)
    with caplog.at_level("WARNING", logger="wamt.refinement"):
        for _ in range(1000):
            merge(refiner, views, cells, seen_by([False, True, True], views))
    warned = [r.getMessage() for r in caplog.records]
    assert len(warned) == 2 and {m.split()[1] for m in warned} == {"a", "b"}
    assert all("master" in m for m in warned)
    caplog.clear()
    # A cell that shares people with the master learns, and is not reported.
    refiner = CalibrationRefiner(frozenset({"master"}))
    with caplog.at_level("WARNING", logger="wamt.refinement"):
        for _ in range(1000):
            merge(refiner, views, cells, seen_by([True, True, False], views))
    assert not caplog.records
