"""Simulated sensors: what they see, how noisy, in which frame, and with which user ids."""

from __future__ import annotations

import math

import numpy as np
import pytest

from wamt import quaternion
from wamt.calibration import Transform
from wamt.joints import N_JOINTS, PARENTS, REST_OFFSETS_M, joint_index
from wamt.sensor import sensor_model
from wamt.simulation import SimulatedCell, World, observe

KINECT = sensor_model("kinect-v1")


class Standing:
    """A person standing still in the rest pose with the waist at ``waist``; ``away`` moves them."""

    def __init__(self, waist, away_after_s: float = math.inf, away_to=(50.0, 1.0, 50.0)) -> None:
        self.waist = np.asarray(waist, float)
        self.away_after_s = away_after_s
        self.away_to = np.asarray(away_to, float)
        self.duration_s = math.inf

    def pose_at(self, t_s: float):
        at = self.waist if t_s < self.away_after_s else self.away_to

        def place(j: int) -> np.ndarray:
            return (at if PARENTS[j] < 0 else place(PARENTS[j])) + REST_OFFSETS_M[j]

        return np.stack([place(j) for j in range(N_JOINTS)]), np.tile(quaternion.IDENTITY, (N_JOINTS, 1))


def cell(world: World, seed: int = 0, placement: Transform | None = None) -> SimulatedCell:
    return SimulatedCell(
        "k", KINECT, placement or Transform.identity(), world, np.random.default_rng(seed), 30.0
    )


def test_joints_outside_the_view_are_never_reported():
    rng = np.random.default_rng(1)
    points = rng.uniform(-8, 8, size=(1, 5000, 3))
    conf, _ = observe(KINECT, points)
    depth = points[..., 2]
    az = np.degrees(np.abs(np.arctan2(points[..., 0], depth)))
    el = np.degrees(np.abs(np.arctan2(points[..., 1], depth)))
    margin = KINECT.inferred_margin_deg
    outside = (depth <= 0) | (az > KINECT.fov_h_deg / 2 + margin) | (el > KINECT.fov_v_deg / 2 + margin)
    outside |= (depth < KINECT.range_min_m - 0.3) | (depth > KINECT.range_max_m + 0.3)
    assert np.all(conf[outside] == 0.0)
    inside = (depth > 0) & (az <= KINECT.fov_h_deg / 2) & (el <= KINECT.fov_v_deg / 2)
    inside &= (depth >= KINECT.range_min_m) & (depth <= KINECT.range_max_m)
    assert np.all(conf[inside] == 1.0)
    edge = ~outside & ~inside
    assert edge.any() and np.all(conf[edge] == 0.5)


def test_reported_joints_are_in_the_sensor_frame():
    placement = Transform.from_position_orientation([1.0, 1.0, -1.0], [30.0, 5.0, 0.0])
    person = Standing(placement.apply_points([0.0, -0.1, 2.5]))
    f = cell(World((person,)), placement=placement).read(0.0)
    assert f.n_users == 1
    truth, _ = person.pose_at(0.0)
    world = placement.apply_points(f.positions[0])
    seen = f.position_confidence[0] > 0
    assert np.median(np.linalg.norm(world[seen] - truth[seen], axis=-1)) < 0.06
    assert f.positions[0, joint_index("waist"), 2] == pytest.approx(2.5, abs=0.15)


def test_measured_noise_matches_the_model():
    depth = 3.0
    world = World((Standing([0.0, -0.2, depth]),))
    c = cell(world, seed=5)
    waist = np.stack([c.read(i / 30).positions[0, joint_index("waist")] for i in range(600)])
    sigma = KINECT.noise_m + KINECT.noise_per_m2 * depth**2
    np.testing.assert_allclose(waist.std(axis=0), sigma, rtol=0.12)


def test_same_seed_gives_identical_frames_and_another_seed_does_not():
    world = World((Standing([0.2, -0.2, 2.5]),))
    a = [cell(world, seed=7).read(i / 30).positions for i in range(3)]
    b = [cell(world, seed=7).read(i / 30).positions for i in range(3)]
    c = [cell(world, seed=8).read(i / 30).positions for i in range(3)]
    for x, y, z in zip(a, b, c):
        np.testing.assert_array_equal(x, y)
        assert not np.array_equal(x, z)


def test_nobody_in_view_gives_an_empty_frame():
    f = cell(World((Standing([0.0, 0.0, -3.0]),))).read(0.0)
    assert f.is_empty and f.cell == "k"


def test_user_keeps_its_id_while_tracked_and_gets_a_new_one_when_found_again():
    person = Standing([0.0, -0.2, 2.5], away_after_s=1.0)
    c = cell(World((person,)))
    first = [c.read(t).user_ids.tolist() for t in (0.0, 0.5)]
    assert first == [[1], [1]]
    assert c.read(1.5).is_empty
    person.away_after_s = math.inf
    assert c.read(2.0).user_ids.tolist() == [2]


def test_sequence_counts_frames():
    c = cell(World(()))
    assert [c.read(t).sequence for t in (0.0, 0.1, 0.2)] == [1, 2, 3]
