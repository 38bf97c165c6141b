"""Simulated sensors: what they see, how noisy, in which frame, and with which user ids."""

from __future__ import annotations

import math

import numpy as np
import pytest
from simtools import single_view_median_error_m

from wamt import quaternion
from wamt.calibration import Transform
from wamt.joints import N_JOINTS, PARENTS, REST_OFFSETS_M, joint_index
from wamt.sensor import sensor_model
from wamt.simulation import SimulatedCell, World, observe

KINECT = sensor_model("kinect-v1")


class Standing:
    """A person standing still in the rest pose with the waist at ``waist``, facing ``heading_deg``
    (0: +Z, 180: -Z, towards a sensor at the origin that looks along +Z); ``away_after_s`` moves them."""

    def __init__(self, waist, heading_deg=180.0, away_after_s: float = math.inf, away_to=(50.0, 1.0, 50.0)):
        self.waist = np.asarray(waist, float)
        self.turn = quaternion.from_axis_angle(np.array([0.0, 1.0, 0.0]), np.radians(heading_deg))
        self.away_after_s = away_after_s
        self.away_to = np.asarray(away_to, float)
        self.duration_s = math.inf

    def pose_at(self, t_s: float):
        at = self.waist if t_s < self.away_after_s else self.away_to

        def place(j: int) -> np.ndarray:
            offset = quaternion.rotate(self.turn, REST_OFFSETS_M[j])
            return (at if PARENTS[j] < 0 else place(PARENTS[j])) + offset

        positions = np.stack([place(j) for j in range(N_JOINTS)])
        return positions, np.tile(self.turn, (N_JOINTS, 1))


def cell(world: World, seed: int = 0, placement: Transform | None = None, **timing) -> SimulatedCell:
    return SimulatedCell(
        "k", KINECT, placement or Transform.identity(), world, np.random.default_rng(seed), 30.0, **timing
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
    person = Standing(placement.apply_points([0.0, -0.1, 2.5]), heading_deg=210.0)
    f = cell(World((person,)), placement=placement).read(0.0)
    assert f.n_users == 1
    truth, _ = person.pose_at(0.0)
    world = placement.apply_points(f.positions[0])
    seen = f.position_confidence[0] == 1.0
    limit = 1.3 * single_view_median_error_m("kinect-v1", 2.5)
    assert np.median(np.linalg.norm(world[seen] - truth[seen], axis=-1)) < limit
    assert f.positions[0, joint_index("waist"), 2] == pytest.approx(2.5, abs=0.15)


def test_measured_noise_matches_the_model():
    depth = 3.0
    world = World((Standing([0.0, -0.2, depth]),))
    c = cell(world, seed=5)
    waist = np.stack([c.read(i / 30).positions[0, joint_index("waist")] for i in range(600)])
    sigma = KINECT.noise_m + KINECT.noise_per_m2 * depth**2
    np.testing.assert_allclose(waist.std(axis=0), sigma, rtol=0.12)
    # The tracker's fixed offset of this joint stays for as long as it keeps the user.
    bias = waist.mean(axis=0) - np.array([0.0, -0.2, depth])
    assert 0.0 < np.linalg.norm(bias) < 5 * KINECT.bias_m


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


def test_a_person_turning_their_back_is_reported_mirrored():
    facing = cell(World((Standing([0.0, -0.2, 2.5], heading_deg=180.0),))).read(0.0)
    away = cell(World((Standing([0.0, -0.2, 2.5], heading_deg=0.0),))).read(0.0)
    left, right = joint_index("left_hand"), joint_index("right_hand")
    # Facing the sensor, the person's left hand (their +X turned to -X) is at -X in the sensor frame.
    assert facing.positions[0, left, 0] < -0.5 < 0.5 < facing.positions[0, right, 0]
    # From behind, the true left hand is at +X, and the tracker calls it the right hand.
    assert away.positions[0, right, 0] > 0.5 and away.positions[0, left, 0] < -0.5


def test_a_hand_behind_the_body_is_inferred():
    # Seen from the (left) side, the far (right) arm and leg are behind the torso and the near leg.
    side = cell(World((Standing([0.0, -0.2, 2.5], heading_deg=100.0),))).read(0.0)
    conf = side.position_confidence[0]
    assert conf[joint_index("left_knee")] == 1.0 and conf[joint_index("left_hip")] == 1.0
    assert conf[joint_index("right_knee")] == 0.5 and conf[joint_index("right_elbow")] == 0.5


def test_one_person_hides_another():
    front, back = Standing([0.0, -0.2, 2.0]), Standing([0.02, -0.2, 3.2])
    f = cell(World((front, back))).read(0.0)
    if f.n_users == 2:
        assert (f.position_confidence[1] == 1.0).sum() < (f.position_confidence[0] == 1.0).sum()
    else:
        assert f.n_users == 1


def test_frames_show_the_world_latency_ago_stamped_by_an_offset_clock():
    person = Standing([0.0, -0.2, 2.5], away_after_s=1.0)
    c = cell(World((person,)), latency_s=0.09, clock_offset_s=5.0)
    f = c.read(1.05)
    assert f.n_users == 1
    assert abs(f.timestamp - (1.05 - 0.09 + 5.0)) < 0.02


def test_dropped_frames_are_lost_at_the_configured_rate():
    c = cell(World((Standing([0.0, -0.2, 2.5]),)), drop_rate=0.2)
    lost = sum(c.read(i / 30) is None for i in range(1000))
    assert 0.16 < lost / 1000 < 0.24
