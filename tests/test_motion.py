"""Motions in world coordinates: the gait walking a path, BVH clips placed and interpolated."""

from __future__ import annotations

import math

import numpy as np
import pytest

from wamt import quaternion as quat
from wamt.bvh import load_bvh
from wamt.errors import ConfigError
from wamt.joints import PARENTS, REST_OFFSETS_M, joint_index
from wamt.kinematics import forward_kinematics
from wamt.motion import BvhMotion, GaitMotion, Motion, rest_alignment

WAIST = joint_index("waist")
LHIP, RHIP = joint_index("left_hip"), joint_index("right_hip")




@pytest.fixture
def clip(motion_dir):
    return load_bvh(motion_dir / "131_01.bvh")


def facing(rotations: np.ndarray) -> np.ndarray:
    return quat.rotate(rotations[WAIST], np.array([0.0, 0.0, 1.0]))


def test_gait_motion_is_a_motion_that_never_ends():
    walk = GaitMotion([(0.0, 0.0), (3.0, 0.0)], 1.0)
    assert isinstance(walk, Motion) and walk.duration_s == math.inf


@pytest.mark.parametrize("t", [-0.2, 0.0, 0.7, 2.9])
def test_gait_motion_is_speed_times_time_along_a_straight_path(t):
    walk = GaitMotion([(1.0, 2.0), (1.0, 8.0)], 1.5)
    pos, rot = walk.pose_at(t)
    np.testing.assert_allclose(pos[WAIST, [0, 2]], [1.0, 2.0 + 1.5 * t], atol=1e-12)
    np.testing.assert_allclose(facing(rot), [0.0, 0.0, 1.0], atol=1e-12)


def test_gait_motion_turns_the_corner_of_a_polyline():
    walk = GaitMotion([(0.0, 0.0), (2.0, 0.0), (2.0, 3.0)], 1.0)
    pos, rot = walk.pose_at(3.0)
    np.testing.assert_allclose(pos[WAIST, [0, 2]], [2.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(facing(rot), [0.0, 0.0, 1.0], atol=1e-12)
    pos, rot = walk.pose_at(1.0)
    np.testing.assert_allclose(pos[WAIST, [0, 2]], [1.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(facing(rot), [1.0, 0.0, 0.0], atol=1e-12)


def test_gait_motion_comes_back_facing_the_other_way():
    walk = GaitMotion([(0.0, 0.0), (4.0, 0.0)], 2.0)
    pos, rot = walk.pose_at(2.5)
    np.testing.assert_allclose(pos[WAIST, [0, 2]], [3.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(facing(rot), [-1.0, 0.0, 0.0], atol=1e-12)
    pos, _ = walk.pose_at(4.0 + 0.25)
    np.testing.assert_allclose(pos[WAIST, [0, 2]], [0.5, 0.0], atol=1e-12)


@pytest.mark.parametrize(
    ("end", "t"), [((4.0, 0.0), 1.0), ((4.0, 0.0), 3.0), ((0.0, -4.0), 1.0), ((3.0, 3.0), 1.0)]
)
def test_left_hip_is_on_the_walkers_left_of_travel(end, t):
    walk = GaitMotion([(0.0, 0.0), end], 1.0)
    before, _ = walk.pose_at(t - 0.01)
    pos, _ = walk.pose_at(t)
    travel = (pos[WAIST] - before[WAIST]) * np.array([1.0, 0.0, 1.0])
    # Facing along travel with Y up, the walker's left is travel turned +90 deg about +Y.
    left = np.array([travel[2], 0.0, -travel[0]])
    assert (pos[LHIP] - pos[RHIP]) @ left > 0
    assert pos[joint_index("left_foot"), 1] > -1e-9


def test_gait_motion_feet_grip_the_floor_while_travelling():
    walk = GaitMotion([(0.0, 0.0), (10.0, 0.0)], 1.2)
    # Early stance of the left foot: phase 0.05..0.35 strides at 0.9 strides/s.
    xs = [walk.pose_at(t)[0][joint_index("left_foot"), 0] for t in np.linspace(0.06, 0.38, 9)]
    assert np.ptp(xs) < 2e-3


def test_gait_motion_rejects_degenerate_paths_and_speeds():
    with pytest.raises(ConfigError, match="two distinct"):
        GaitMotion([(1.0, 1.0), (1.0, 1.0)], 1.0)
    with pytest.raises(ConfigError, match="speed"):
        GaitMotion([(0.0, 0.0), (1.0, 0.0)], 0.0)
    with pytest.raises(ConfigError, match=r"\(x, z\)"):
        GaitMotion([(0.0, 0.0, 1.0)], 1.0)


def test_rest_alignment_of_the_canonical_rest_pose_is_identity():
    rest, _ = forward_kinematics(PARENTS, REST_OFFSETS_M, np.tile(quat.IDENTITY, (24, 1)), np.zeros(3))
    np.testing.assert_allclose(rest_alignment(rest), np.tile(quat.IDENTITY, (24, 1)), atol=1e-12)
    arms_down = rest.copy()
    elbow, shoulder = joint_index("left_elbow"), joint_index("left_shoulder")
    arms_down[elbow] = rest[shoulder] + [0.0, -0.29, 0.0]
    turned = rest_alignment(arms_down)[shoulder]
    np.testing.assert_allclose(quat.rotate(turned, [1.0, 0.0, 0.0]), [0.0, -1.0, 0.0], atol=1e-12)


def test_bvh_motion_starts_at_the_origin_keeping_its_height(clip):
    plain = BvhMotion(clip)
    placed = BvhMotion(clip, origin_xz_m=(3.0, -2.0))
    pos, _ = placed.pose_at(0.0)
    np.testing.assert_allclose(pos[WAIST, [0, 2]], [3.0, -2.0], atol=1e-12)
    assert pos[WAIST, 1] == pytest.approx(16.9002 * clip.scale_m, abs=1e-9)
    shift = np.broadcast_to([3.0, 0.0, -2.0], plain.positions.shape)
    np.testing.assert_allclose(placed.positions - plain.positions, shift, atol=1e-9)


def test_bvh_motion_heading_turns_the_walk_about_y(clip):
    plain = BvhMotion(clip)
    turned = BvhMotion(clip, heading_deg=90.0)
    walked = plain.positions[-1, WAIST] - plain.positions[0, WAIST]
    walked_turned = turned.positions[-1, WAIST] - turned.positions[0, WAIST]
    # +90 deg about Y takes +Z to +X and +X to -Z.
    np.testing.assert_allclose(walked_turned, [walked[2], walked[1], -walked[0]], atol=1e-9)
    quarter = quat.from_axis_angle(np.array([0.0, 1.0, 0.0]), np.pi / 2)
    expected = quat.multiply(quarter, plain.rotations[10, WAIST])
    assert quat.angle_between(turned.rotations[10, WAIST], expected) < 1e-6


def test_bvh_motion_interpolates_between_frames(clip):
    motion = BvhMotion(clip, loop=False)
    dt = clip.frame_time_s
    pos, rot = motion.pose_at(10.25 * dt)
    np.testing.assert_allclose(pos, 0.75 * motion.positions[10] + 0.25 * motion.positions[11], atol=1e-12)
    np.testing.assert_allclose(rot, quat.slerp(motion.rotations[10], motion.rotations[11], 0.25), atol=1e-12)
    pos, rot = motion.pose_at(7 * dt)
    np.testing.assert_allclose(pos, motion.positions[7], atol=1e-12)


def test_bvh_motion_loops_or_holds_its_last_frame(clip):
    looping = BvhMotion(clip)
    once = BvhMotion(clip, loop=False)
    assert looping.duration_s == math.inf
    assert once.duration_s == pytest.approx(993 * clip.frame_time_s)
    np.testing.assert_allclose(looping.pose_at(once.duration_s + 0.1)[0], looping.pose_at(0.1)[0], atol=1e-9)
    np.testing.assert_allclose(once.pose_at(once.duration_s + 5.0)[0], once.positions[-1])
    np.testing.assert_allclose(once.pose_at(-1.0)[0], once.positions[0])


def test_bvh_motion_rotations_point_canonical_limb_segments_along_the_bones(clip):
    motion = BvhMotion(clip, heading_deg=30.0)
    pos, rot = motion.positions, motion.rotations
    limbs = [("left_shoulder", "left_elbow"), ("right_knee", "right_ankle"), ("left_hip", "left_knee"),
             ("right_elbow", "right_wrist")]
    for joint, child in limbs:
        j, c = joint_index(joint), joint_index(child)
        bone = pos[:, c] - pos[:, j]
        pointed = quat.rotate(rot[:, j], np.broadcast_to(REST_OFFSETS_M[c], bone.shape))
        cos = np.sum(bone * pointed, -1) / np.linalg.norm(bone, axis=-1) / np.linalg.norm(pointed, axis=-1)
        assert cos.min() > 1 - 1e-9, joint


def test_bvh_motion_gives_every_canonical_joint_of_the_cmu_skeleton(clip):
    pos, rot = BvhMotion(clip).pose_at(1.0)
    assert np.all(np.isfinite(pos)) and np.all(np.isfinite(rot))
    assert pos[joint_index("head"), 1] > pos[WAIST, 1] > pos[joint_index("left_ankle"), 1]
