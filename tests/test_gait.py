"""The procedural walk: alternating feet, rigid bones, feet on the floor, arms against legs."""

from __future__ import annotations

import numpy as np
import pytest

from wamt import quaternion as quat
from wamt.errors import ConfigError
from wamt.gait import Gait, GaitParams, walk_in_place
from wamt.joints import PARENTS, REST_OFFSETS_M, joint_index

PHASES = np.linspace(0.0, 2.0, 401)
LF, RF = joint_index("left_foot"), joint_index("right_foot")
LA, RA = joint_index("left_ankle"), joint_index("right_ankle")
WAIST = joint_index("waist")


def test_feet_alternate_left_ahead_then_right_ahead():
    pos, _ = Gait(1.3).pose(np.array([0.0, 0.5, 1.0, 1.5]))
    lead = pos[:, LF, 2] - pos[:, RF, 2]
    assert lead[0] > 0.4 and lead[1] < -0.4 and lead[2] > 0.4 and lead[3] < -0.4


def test_step_length_follows_speed_and_cadence():
    gait = Gait(1.0, params=GaitParams(cadence_steps_s=2.0))
    assert gait.stride_m == pytest.approx(1.0)
    pos, _ = gait.pose(np.array([0.0]))
    assert pos[0, LF, 2] - pos[0, RF, 2] == pytest.approx(0.5, abs=1e-9)


@pytest.mark.parametrize("height", [1.5, 1.75, 1.95])
def test_bone_lengths_stay_the_scaled_rest_offsets(height):
    pos, _ = Gait(1.2, height).pose(PHASES)
    child = np.flatnonzero(PARENTS >= 0)
    lengths = np.linalg.norm(pos[:, child] - pos[:, PARENTS[child]], axis=-1)
    rest = np.linalg.norm(REST_OFFSETS_M[child], axis=-1) * height / 1.75
    assert np.max(np.abs(lengths - rest)) < 1e-9


def test_feet_stay_near_the_floor_and_the_lower_one_touches_it():
    pos, _ = Gait(1.4).pose(PHASES)
    feet_y = pos[:, [LF, RF, LA, RA], 1]
    assert feet_y.min() > -1e-9
    np.testing.assert_allclose(feet_y.min(axis=1), 0.0, atol=1e-9)
    assert feet_y.max() < 0.25


def test_stance_foot_holds_still_on_the_floor_as_the_body_moves_on():
    speed = 1.2
    gait = Gait(speed)
    phase = np.linspace(0.05, 0.35, 31)
    pos, _ = gait.pose(phase)
    times = phase / (0.5 * gait.params.cadence_steps_s)
    world_z = pos[:, LF, 2] + speed * times
    assert np.ptp(world_z) < 1e-9 and np.all(np.abs(pos[:, LF, 1]) < 1e-9)


def test_walker_is_in_place_facing_plus_z_with_left_at_plus_x():
    pos, rot = Gait(1.3).pose(PHASES)
    np.testing.assert_allclose(pos[:, WAIST, [0, 2]], 0.0)
    np.testing.assert_allclose(rot[:, WAIST], np.broadcast_to(quat.IDENTITY, rot[:, WAIST].shape))
    assert np.all(pos[:, joint_index("left_hip"), 0] > 0)
    assert np.all(pos[:, joint_index("left_hand"), 0] > 0)
    assert np.all(pos[:, joint_index("right_hand"), 0] < 0)
    toes_forward = pos[:, LF, 2] - pos[:, LA, 2]
    assert np.all(toes_forward > 0)


def test_arms_swing_opposite_to_the_legs():
    pos, _ = Gait(1.3).pose(np.array([0.0, 0.5]))
    hand_lead = pos[:, joint_index("left_hand"), 2] - pos[:, joint_index("right_hand"), 2]
    foot_lead = pos[:, LF, 2] - pos[:, RF, 2]
    assert np.all(np.sign(hand_lead) == -np.sign(foot_lead))
    assert np.all(pos[:, joint_index("left_hand"), 1] < pos[:, joint_index("left_elbow"), 1])


def test_hips_flex_and_extend_and_knees_bend_in_swing():
    pos, _ = Gait(1.3).pose(PHASES[:200])
    thigh = pos[:, joint_index("left_knee")] - pos[:, joint_index("left_hip")]
    angle = np.degrees(np.arctan2(thigh[:, 2], -thigh[:, 1]))
    assert angle.max() > 15 and angle.min() < -10
    shank = pos[:, LA] - pos[:, joint_index("left_knee")]
    cos = np.sum(thigh * shank, -1) / np.linalg.norm(thigh, axis=-1) / np.linalg.norm(shank, axis=-1)
    knee = np.degrees(np.arccos(cos))
    assert knee.max() > 40 and knee.min() < 25


def test_pelvis_bobs_twice_per_stride():
    pos, _ = Gait(1.3).pose(np.linspace(0.0, 1.0, 200, endpoint=False))
    y = pos[:, WAIST, 1]
    peaks = np.flatnonzero((y > np.roll(y, 1)) & (y > np.roll(y, -1)))
    assert len(peaks) == 2 and np.ptp(y) > 0.01


def test_torso_twists_with_the_arms_and_the_head_faces_forward():
    _, rot = Gait(1.3).pose(np.array([0.0, 0.5]))
    forward = quat.rotate(rot[:, joint_index("torso")], np.array([1.0, 0.0, 0.0]))
    assert forward[0, 2] < 0 < forward[1, 2]
    head = quat.rotate(rot[:, joint_index("head")], np.array([0.0, 0.0, 1.0]))
    np.testing.assert_allclose(head, [[0.0, 0.0, 1.0]] * 2, atol=1e-12)


def test_taller_walkers_stand_taller_and_walk_in_place_matches_gait():
    short, tall = Gait(1.0, 1.5), Gait(1.0, 1.9)
    assert tall.root_height_m > short.root_height_m
    times = np.array([0.0, 0.3, 0.7])
    pos, rot = walk_in_place(times, 1.0, 1.9)
    expected, _ = tall.pose(times * 0.9)
    np.testing.assert_allclose(pos, expected)


def test_unreachable_speeds_and_bad_params_are_rejected():
    with pytest.raises(ConfigError, match="reach"):
        Gait(5.0)
    with pytest.raises(ConfigError, match="speed"):
        Gait(-1.0)
    with pytest.raises(ConfigError, match="stance_fraction"):
        GaitParams(stance_fraction=0.3)
    with pytest.raises(ConfigError, match="cadence"):
        GaitParams(cadence_steps_s=0.0)
