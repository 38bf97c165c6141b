"""The parts of strategy ``wamt`` on constructed cases, and its advantage over the paper on a scenario."""

from __future__ import annotations

import dataclasses
import math
import re
from pathlib import Path

import numpy as np
import pytest

from wamt import quaternion
from wamt.errors import ConfigError
from wamt.evaluation import evaluate
from wamt.fusion import FusionSettings, WamtFusion, _unless_turning
from wamt.joints import MIRROR, N_JOINTS, PARENTS, REST_OFFSETS_M, joint_index
from wamt.merge import Views
from wamt.metrics import score
from wamt.rig import load_rig
from wamt.scenario import load_scenario
from wamt.temporal import TRACK_DEFAULTS, Tracks, make_filter

HAND, LEFT_HAND = joint_index("right_hand"), joint_index("left_hand")
WAIST = joint_index("waist")
UP = np.array([0.0, 1.0, 0.0])


def standing(waist=(0.0, 1.0, 2.0), heading_deg=180.0) -> np.ndarray:
    """(joints, 3) the rest pose turned to face heading_deg (180: towards -Z), waist at ``waist``."""
    turn = quaternion.from_axis_angle(UP, math.radians(heading_deg))

    def place(j: int) -> np.ndarray:
        base = np.asarray(waist, float) if PARENTS[j] < 0 else place(PARENTS[j])
        return base + quaternion.rotate(turn, REST_OFFSETS_M[j])

    return np.stack([place(j) for j in range(N_JOINTS)])


def views(poses, sensors, conf=None, times=None, t=0.0, local_ids=None) -> Views:
    """One person seen by len(poses) views from sensors at ``sensors`` (views, 3), Kinect-v1-like noise."""
    pos = np.stack(poses)[None]
    n_views = pos.shape[1]
    c = np.ones((1, n_views, N_JOINTS)) if conf is None else np.asarray(conf, float).reshape(1, n_views, -1)
    c = np.broadcast_to(c, (1, n_views, N_JOINTS)).copy()
    pos = np.where(c[..., None] > 0, pos, np.nan)
    rot = np.where(c[..., None] > 0, np.tile(quaternion.IDENTITY, (1, n_views, N_JOINTS, 1)), np.nan)
    sensors = np.asarray(sensors, float)
    axes = np.tile([0.0, 0.0, 1.0], (n_views, 1))
    return Views(
        pos, rot, c, c.copy(), (c > 0).astype(float),
        person_ids=np.array([1]), view_cells=tuple(f"c{v}" for v in range(n_views)),
        local_ids=np.ones((1, n_views), dtype=np.int64) if local_ids is None else np.asarray(local_ids),
        view_times=np.full(n_views, t) if times is None else np.asarray(times, float),
        sensor_positions=sensors, sensor_axes=axes,
        noise_m=np.full(n_views, 0.008), noise_per_m2=np.full(n_views, 0.0025), time=t,
    )


def plain(**changes) -> FusionSettings:
    """Settings with every part off except those named."""
    off = dict(unmirror=False, time_align=False, quality_weights=False, reject_outliers=False,
               filter="none", skeleton_profile=False, complete_skeleton=False)
    return FusionSettings(**{**off, **changes})


def test_a_near_view_weighs_more_than_a_far_one():
    truth = standing()
    near, far = truth.copy(), truth.copy()
    near[HAND] += [0.05, 0.0, 0.0]
    far[HAND] -= [0.05, 0.0, 0.0]
    sensors = [[0.0, 1.0, 1.0], [0.0, 1.0, 5.5]]
    fused = WamtFusion(plain(quality_weights=True))(views([near, far], sensors))
    assert fused.positions[0, HAND, 0] > truth[HAND, 0] + 0.02
    even = WamtFusion(plain())(views([near, far], sensors))
    assert even.positions[0, HAND, 0] == pytest.approx(truth[HAND, 0], abs=1e-9)


def test_a_view_far_from_the_consensus_is_left_out():
    truth = standing()
    good = [truth + d for d in ([0.01, 0, 0], [-0.01, 0, 0], [0, 0.01, 0])]
    bad = truth.copy()
    bad[HAND] += [0.8, 0.0, 0.0]
    sensors = [[x, 1.0, 0.0] for x in (-1.0, 0.0, 1.0, 2.0)]
    robust = WamtFusion(plain(reject_outliers=True))(views([*good, bad], sensors))
    naive = WamtFusion(plain())(views([*good, bad], sensors))
    assert np.linalg.norm(robust.positions[0, HAND] - truth[HAND]) < 0.02
    assert np.linalg.norm(naive.positions[0, HAND] - truth[HAND]) > 0.15
    assert robust.weights[0, HAND] == 3.0


def test_inferred_values_are_used_when_nothing_better_exists_and_say_so():
    truth = standing()
    conf = np.ones((2, N_JOINTS))
    conf[:, HAND] = 0.5
    fused = WamtFusion(FusionSettings())(views([truth, truth], [[0, 1, 0], [1, 1, 0]], conf=conf))
    assert fused.position_confidence[0, HAND] == 0.5
    assert np.all(np.isfinite(fused.positions[0, HAND]))
    assert fused.position_confidence[0, WAIST] == 1.0


def test_a_mirrored_view_is_detected_and_undone():
    # The person faces -Z (towards the sensor at z = 0); the sensor at z = 4 sees the back and swaps sides.
    truth = standing(heading_deg=180.0)
    mirrored = truth[MIRROR]
    sensors = [[0.0, 1.0, 0.0], [0.0, 1.0, 4.0]]
    fusion = WamtFusion(plain(unmirror=True))
    for k in range(5):
        fused = fusion(views([truth, mirrored], sensors, t=k / 30))
    assert np.linalg.norm(fused.positions[0, LEFT_HAND] - truth[LEFT_HAND]) < 0.01
    naive = WamtFusion(plain())(views([truth, mirrored], sensors))
    assert np.linalg.norm(naive.positions[0, LEFT_HAND] - truth[LEFT_HAND]) > 0.5


def settled(seen: np.ndarray, sensors: list[list[float]]) -> WamtFusion:
    """A mirror-aware fusion after ten frames (30 Hz) of one sensor's view ``seen`` of one person."""
    fusion = WamtFusion(plain(unmirror=True))
    for k in range(10):
        fusion(views([seen], sensors, t=k / 30))
    return fusion


def test_a_single_noisy_toe_reading_does_not_flip_a_view():
    truth = standing(heading_deg=180.0)
    sensors = [[0.0, 1.0, 0.0]]
    fusion = settled(truth, sensors)
    odd = truth.copy()
    foot, ankle = joint_index("left_foot"), joint_index("left_ankle")
    odd[foot] = odd[ankle] - (odd[foot] - odd[ankle])
    fused = fusion(views([odd], sensors, t=10 / 30))
    assert np.linalg.norm(fused.positions[0, LEFT_HAND] - truth[LEFT_HAND]) < 0.01


def test_a_view_whose_labels_stay_steady_keeps_its_mirror_decision_against_one_odd_frame():
    # The sensor at z = 4 sees the back of a person facing -Z and reports left and right swapped.
    truth = standing(heading_deg=180.0)
    sensors = [[0.0, 1.0, 4.0]]
    fusion = settled(truth[MIRROR], sensors)
    odd = truth[MIRROR]
    for side in ("left", "right"):
        foot, ankle = joint_index(f"{side}_foot"), joint_index(f"{side}_ankle")
        odd[foot] = odd[ankle] - (odd[foot] - odd[ankle])
    fused = fusion(views([odd], sensors, t=10 / 30))
    assert np.linalg.norm(fused.positions[0, LEFT_HAND] - truth[LEFT_HAND]) < 0.01


def test_a_settled_view_half_out_of_sight_keeps_its_decision_against_guessed_cues():
    # The sensor at z = 4 sees the back of a person facing -Z and reports left and right swapped. Then the
    # person is half out of its view: it guesses the hips and one leg only, too few limbs to show a jump, and
    # that leg's knee, guessed bent backwards, reads as labels the right way round, frame after frame.
    truth = standing(heading_deg=180.0)
    sensors = [[0.0, 1.0, 4.0]]
    fusion = settled(truth[MIRROR], sensors)
    knee = joint_index("right_knee")
    pose = truth.copy()
    pose[knee, 2] += 0.08
    half = np.zeros(N_JOINTS)
    # As the tracker labels them: its left leg is the person's right.
    half[[WAIST, joint_index("torso"), joint_index("neck"), joint_index("head"), joint_index("left_hip"),
          joint_index("right_hip"), joint_index("left_knee"), joint_index("left_ankle")]] = 0.5
    for k in range(10, 20):
        fused = fusion(views([pose[MIRROR]], sensors, conf=half, t=k / 30))
        assert np.linalg.norm(fused.positions[0, knee] - pose[knee]) < 0.01


def test_a_tracker_that_swaps_its_labels_is_followed_at_once():
    truth = standing(heading_deg=180.0)
    sensors = [[0.0, 1.0, 0.0]]
    fusion = settled(truth, sensors)
    fused = fusion(views([truth[MIRROR]], sensors, t=10 / 30))
    assert np.linalg.norm(fused.positions[0, LEFT_HAND] - truth[LEFT_HAND]) < 0.01


def test_bent_knees_tell_a_view_from_behind_whose_feet_are_out_of_sight():
    # The person faces -Z, knees bent forwards; the sensor at z = 4 sees the back, swaps the labels, and
    # sees neither foot, so the toes tell nothing.
    truth = standing(heading_deg=180.0)
    sensors = [[0.0, 1.0, 4.0]]
    no_feet = np.ones(N_JOINTS)
    no_feet[[joint_index("left_foot"), joint_index("right_foot")]] = 0.0
    left_hand_error_m = {}
    for bend_m in (0.0, 0.08):
        pose = truth.copy()
        pose[[joint_index("left_knee"), joint_index("right_knee")], 2] -= bend_m
        fused = WamtFusion(plain(unmirror=True))(views([pose[MIRROR]], sensors, conf=no_feet))
        left_hand_error_m[bend_m] = np.linalg.norm(fused.positions[0, LEFT_HAND] - truth[LEFT_HAND])
    # Straight legs leave the labels as given; bent ones show where the person faces.
    assert left_hand_error_m[0.0] > 0.3
    assert left_hand_error_m[0.08] < 0.01


def test_bent_elbows_tell_a_view_from_behind_too_close_to_see_the_legs():
    # The person faces -Z; the sensor at z = 2.6, just behind them, sees the back, swaps the labels, and
    # sees no joint below the hips.
    truth = standing(heading_deg=180.0)
    sensors = [[0.0, 1.0, 2.6]]
    no_legs = np.ones(N_JOINTS)
    no_legs[[joint_index(f"{side}_{j}") for side in ("left", "right") for j in ("knee", "ankle", "foot")]] = 0.0
    left_hand_error_m = {}
    for bend_m in (0.0, 0.05):
        pose = truth.copy()
        # Elbows bend backwards: towards +Z for someone facing -Z.
        pose[[joint_index("left_elbow"), joint_index("right_elbow")], 2] += bend_m
        fused = WamtFusion(plain(unmirror=True))(views([pose[MIRROR]], sensors, conf=no_legs))
        left_hand_error_m[bend_m] = np.linalg.norm(fused.positions[0, LEFT_HAND] - truth[LEFT_HAND])
    assert left_hand_error_m[0.0] > 0.3
    assert left_hand_error_m[0.05] < 0.01


def test_a_slight_bend_read_off_inferred_joints_is_no_evidence_of_mirroring():
    # As above, a view from behind that sees no leg, the elbows bent backwards by a little: tracked, the
    # bend says the labels are swapped; inferred (a guessed arm, three times noisier), it says nothing.
    truth = standing(heading_deg=180.0)
    sensors = [[0.0, 1.0, 2.6]]
    arms = [joint_index(f"{side}_{j}") for side in ("left", "right") for j in ("elbow", "wrist")]
    left_hand_error_m = {}
    for arm_confidence in (1.0, 0.5):
        conf = np.ones(N_JOINTS)
        conf[[joint_index(f"{side}_{j}") for side in ("left", "right") for j in ("knee", "ankle", "foot")]] = 0.0
        conf[arms] = arm_confidence
        pose = truth.copy()
        pose[[joint_index("left_elbow"), joint_index("right_elbow")], 2] += 0.015
        fused = WamtFusion(plain(unmirror=True))(views([pose[MIRROR]], sensors, conf=conf))
        left_hand_error_m[arm_confidence] = np.linalg.norm(fused.positions[0, LEFT_HAND] - truth[LEFT_HAND])
    assert left_hand_error_m[1.0] < 0.01
    assert left_hand_error_m[0.5] > 0.3


def test_a_view_joining_views_settled_on_their_labels_trusts_their_pose_over_its_own_toes():
    truth = standing(heading_deg=180.0)
    sensors = [[0.0, 1.0, 0.0], [-3.0, 1.0, 2.0], [0.0, 1.0, 4.0]]
    # The third sensor sees the back and swaps the labels, and its feet point backwards: toes that say
    # the labels are right.
    joining = truth[MIRROR]
    for side in ("left", "right"):
        foot, ankle = joint_index(f"{side}_foot"), joint_index(f"{side}_ankle")
        joining[foot] = joining[ankle] - (joining[foot] - joining[ankle])
    alone = WamtFusion(plain(unmirror=True))(views([joining], sensors[2:]))
    assert np.linalg.norm(alone.positions[0, LEFT_HAND] - truth[LEFT_HAND]) > 0.3
    fusion = WamtFusion(plain(unmirror=True))
    for k in range(10):
        fusion(views([truth, truth], sensors[:2], t=k / 30))
    fused = fusion(views([truth, truth, joining], sensors, t=10 / 30))
    assert np.linalg.norm(fused.positions[0, LEFT_HAND] - truth[LEFT_HAND]) < 0.01


def test_a_view_that_takes_a_person_over_under_a_new_id_goes_by_the_pose_of_the_view_gone():
    # A person facing away from the sensor (+Z) steps back towards it (-Z) at 1 m/s. The tracker's first
    # user has the labels right (the toes say so); it loses the person and finds them again as a new
    # user with left and right swapped, feet and knees out of its view and arms straight: only the fused
    # pose tells, and the walking direction says the swapped labels are right.
    sensors = [[0.0, 1.0, -3.0]]
    fusion = WamtFusion(plain(unmirror=True, filter="kalman"))
    for k in range(30):
        pose = standing(waist=(0.0, 1.0, 2.0 - k / 30), heading_deg=0.0)
        fusion(views([pose], sensors, t=k / 30, local_ids=[[1]]))
    no_legs = np.ones(N_JOINTS)
    no_legs[[joint_index(f"{side}_{j}") for side in ("left", "right") for j in ("knee", "ankle", "foot")]] = 0.0
    for k in range(31, 37):
        pose = standing(waist=(0.0, 1.0, 2.0 - k / 30), heading_deg=0.0)
        fused = fusion(views([pose[MIRROR]], sensors, conf=no_legs, t=k / 30, local_ids=[[2]]))
        assert np.linalg.norm(fused.positions[0, LEFT_HAND] - pose[LEFT_HAND]) < 0.05, k


def test_a_view_taking_over_from_one_that_never_settled_goes_by_its_own_cues():
    # A person stands with their back to the sensor. The tracker's first user, seen for one frame with
    # straight limbs and no feet, gives no cue, so its swapped labels stand; its second user shows the
    # feet, which say the labels are swapped: that first frame's pose is no reason to doubt them.
    truth = standing(heading_deg=0.0)
    sensors = [[0.0, 1.0, -1.0]]
    fusion = WamtFusion(plain(unmirror=True))
    no_feet = np.ones(N_JOINTS)
    no_feet[[joint_index("left_foot"), joint_index("right_foot")]] = 0.0
    fusion(views([truth[MIRROR]], sensors, conf=no_feet, t=0.0, local_ids=[[1]]))
    fused = fusion(views([truth[MIRROR]], sensors, t=1 / 30, local_ids=[[2]]))
    assert np.linalg.norm(fused.positions[0, LEFT_HAND] - truth[LEFT_HAND]) < 0.05


def test_where_someone_walked_says_nothing_of_where_they_face_while_they_turn():
    # Smoothed velocities of three walkers, and their waists' filtered ones this merge: one walks on, one
    # turns round (its waist already goes the other way), one turns a corner by 90 degrees.
    smoothed = np.array([[1.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.2]])
    waist = np.array([[1.1, 0.1, 0.1], [-0.8, 0.0, 0.2], [1.2, 0.0, 0.0]])
    walk = _unless_turning(smoothed, waist)
    np.testing.assert_array_equal(walk[0], smoothed[0])
    np.testing.assert_array_equal(walk[1:], 0.0)
    # A waist hardly moving (someone stopping) is no turn.
    np.testing.assert_array_equal(_unless_turning(smoothed[:1], np.array([[-0.2, 0.0, 0.0]])), smoothed[:1])


@pytest.mark.parametrize("aside_deg", [0.0, 63.0])
def test_a_walker_just_found_from_behind_is_told_by_the_way_they_walk_within_a_few_frames(aside_deg):
    # A person facing away from the sensor (+Z), walking at 1 m/s that many degrees to their side of it, is
    # found by a tracker that swaps the labels; feet and knees out of view, arms straight: only the walking
    # direction tells, however faintly, and the pose the view's own first frames made is no counter-evidence.
    sensors = [[0.0, 1.0, -1.0]]
    fusion = WamtFusion(plain(unmirror=True, filter="kalman"))
    no_legs = np.ones(N_JOINTS)
    no_legs[[joint_index(f"{side}_{j}") for side in ("left", "right") for j in ("knee", "ankle", "foot")]] = 0.0
    errors_m = []
    walk = np.array([math.sin(math.radians(aside_deg)), 0.0, math.cos(math.radians(aside_deg))])
    for k in range(12):
        pose = standing(waist=np.array([0.0, 1.0, 1.0]) + walk * k / 30, heading_deg=0.0)
        fused = fusion(views([pose[MIRROR]], sensors, conf=no_legs, t=k / 30))
        errors_m.append(np.linalg.norm(fused.positions[0, LEFT_HAND] - pose[LEFT_HAND]))
    assert max(errors_m[4:]) < 0.05, np.round(errors_m, 2)


def test_a_walker_found_from_behind_close_by_is_told_by_the_view_s_own_pace_before_the_filters_know_it():
    # A Kinect v1 at 1 m finds a person walking away from it at 1.35 m/s: labels swapped, only the upper
    # body in its view (no waist, so no fused pace), arms straight. The view's own torso, a centimetre's
    # noise at that range, has moved well beyond its noise by the third frame.
    sensors = [[0.0, 1.0, -1.0]]
    fusion = WamtFusion(plain(unmirror=True, filter="kalman"))
    upper = upper_body_only()
    errors_m = []
    for k in range(8):
        pose = standing(waist=(0.0, 1.0, 1.35 * k / 30), heading_deg=0.0)
        fused = fusion(views([pose[MIRROR]], sensors, conf=upper, t=k / 30))
        errors_m.append(np.linalg.norm(fused.positions[0, LEFT_HAND] - pose[LEFT_HAND]))
    assert max(errors_m[2:]) < 0.05, np.round(errors_m, 2)


def test_a_view_side_on_to_a_walker_holding_only_the_near_side_is_told_by_that_side():
    # A tracker side-on to someone walking away from it (+Z), labels swapped, holds the hip, shoulder and
    # arm of the side facing it only, as labelled: the line across the body is what that side shows of it,
    # from the waist and the neck, and the walking direction and the toes tell the rest.
    sensors = [[-1.5, 1.0, 1.0]]
    fusion = WamtFusion(plain(unmirror=True, filter="kalman"))
    near_side = np.ones(N_JOINTS)
    near_side[[joint_index(f"left_{j}") for j in ("hip", "shoulder", "collar", "elbow", "wrist", "hand",
                                                  "fingertip")]] = 0.0
    errors_m = []
    for k in range(8):
        pose = standing(waist=(0.0, 1.0, 1.0 + 1.35 * k / 30), heading_deg=0.0)
        fused = fusion(views([pose[MIRROR]], sensors, conf=near_side, t=k / 30))
        # The hand the view holds is the left one.
        errors_m.append(np.linalg.norm(fused.positions[0, LEFT_HAND] - pose[LEFT_HAND]))
    assert max(errors_m[2:]) < 0.05, np.round(errors_m, 2)


@pytest.mark.parametrize("gap_s, predicted", [(0.4, False), (1.5, False), (0.8, True)])
def test_someone_back_after_a_gap_is_judged_afresh_not_by_how_they_walked_before(gap_s, predicted):
    # A walker heading +X, watched from ahead, is gone for gap_s (0.4 s: still within the bridge, time
    # enough to turn round), out of the merge or kept in it unseen (hidden behind someone), and is found
    # where they were lost, facing -X, watched from ahead again, labels right and feet out of view, a new
    # user of its tracker: the old walking direction and pose would call the view mirrored.
    settings = plain(unmirror=True, filter="kalman")
    fusion = WamtFusion(settings)
    for k in range(30):
        pose = standing(waist=(-2.0 + 1.2 * k / 30, 1.0, 0.0), heading_deg=90.0)
        fusion(views([pose], [[4.0, 1.0, 0.0]], t=k / 30))
    for k in range(30, 29 + round(gap_s * 30)) if predicted else ():
        unseen = fusion(views([pose], [[4.0, 1.0, 0.0]], conf=np.zeros(N_JOINTS), t=k / 30))
        assert (unseen.position_confidence[0] == 0.25).all()
    no_feet = np.ones(N_JOINTS)
    no_feet[[joint_index("left_foot"), joint_index("right_foot")]] = 0.0
    back = standing(waist=(pose[WAIST, 0], 1.0, 0.0), heading_deg=270.0)
    fused = fusion(views([back], [[-3.0, 1.0, 0.0]], conf=no_feet, t=29 / 30 + gap_s, local_ids=[[2]]))
    assert np.linalg.norm(fused.positions[0, LEFT_HAND] - back[LEFT_HAND]) < 0.05


def upper_body_only() -> np.ndarray:
    """(joints,) confidence of a view too close to hold more than the upper body: no waist, hips or legs."""
    upper = np.ones(N_JOINTS)
    legs = ("hip", "knee", "ankle", "foot")
    upper[[joint_index(f"{side}_{j}") for side in ("left", "right") for j in legs] + [WAIST]] = 0.0
    return upper


def walked_then_kept_unseen(sensors: list[list[float]], unseen_merges: int = 12) -> tuple[WamtFusion, np.ndarray]:
    """A mirror-aware fusion after a walker heading +X was seen for a second by a view settled on its labels
    and then kept unseen for that many merges at 30 Hz (no view holds them), and their last pose seen."""
    fusion = WamtFusion(plain(unmirror=True, filter="kalman"))
    for k in range(30):
        pose = standing(waist=(-2.0 + 1.2 * k / 30, 1.0, 0.0), heading_deg=90.0)
        fusion(views([pose], sensors, t=k / 30))
    for k in range(30, 30 + unseen_merges):
        fusion(views([pose], sensors, conf=np.zeros(N_JOINTS), t=k / 30, local_ids=[[-1]]))
    return fusion, pose


@pytest.mark.parametrize("unseen_merges", [12, 18])
def test_a_view_that_finds_someone_kept_out_of_sight_long_enough_to_turn_does_not_settle_on_the_old_pose(
        unseen_merges):
    # A walker heading +X, watched from ahead by a view settled on its labels, is kept unseen for 0.4 or 0.6 s
    # (as the node keeps someone its tracker dropped close by) and turns round meanwhile. The tracker finds
    # them again under a new id, from behind now, labels swapped, feet in view: the toes tell. The pose kept
    # for them faces the old way: after 0.4 s it may decide the first frame (mostly a walker has not turned
    # yet), after 0.6 s not even that, and the toes have it from the second frame on.
    sensors = [[4.0, 1.0, 0.0]]
    fusion, pose = walked_then_kept_unseen(sensors, unseen_merges)
    back = standing(waist=(pose[WAIST, 0], 1.0, 0.0), heading_deg=270.0)
    errors_m = []
    for k in range(30 + unseen_merges, 34 + unseen_merges):
        fused = fusion(views([back[MIRROR]], sensors, t=k / 30, local_ids=[[2]]))
        errors_m.append(np.linalg.norm(fused.positions[0, LEFT_HAND] - back[LEFT_HAND]))
    assert max(errors_m[1:]) < 0.05, np.round(errors_m, 2)
    if unseen_merges > 15:
        assert errors_m[0] < 0.05, np.round(errors_m, 2)


def test_a_view_that_finds_someone_a_settled_view_held_half_a_second_ago_goes_by_that_pose_at_first():
    # Someone stands facing +X, seen for a second from ahead by a view settled on its labels, then kept
    # unseen for 0.4 s. A tracker finds them again under a new id from behind, labels swapped, with only the
    # upper body in view and arms straight: its first frame holds no cue, standing still no pace; the pose
    # kept for them says which side is which.
    fusion = WamtFusion(plain(unmirror=True, filter="kalman"))
    pose = standing(waist=(0.0, 1.0, 0.0), heading_deg=90.0)
    for k in range(30):
        fusion(views([pose], [[4.0, 1.0, 0.0]], t=k / 30))
    for k in range(30, 42):
        fusion(views([pose], [[4.0, 1.0, 0.0]], conf=np.zeros(N_JOINTS), t=k / 30, local_ids=[[-1]]))
    fused = fusion(views([pose[MIRROR]], [[-2.0, 1.0, 0.0]], conf=upper_body_only(), t=42 / 30, local_ids=[[2]]))
    assert np.linalg.norm(fused.positions[0, LEFT_HAND] - pose[LEFT_HAND]) < 0.05


def test_a_view_on_its_own_goes_by_its_own_pace_not_the_pace_kept_for_someone_out_of_sight():
    # As above, but the view finds the walker with only their upper body in view, arms straight: no toes,
    # no knees, 1.8 m from a sensor ahead. The pace kept for them is the old one, +X; the view's own torso
    # moves -X.
    sensors = [[1.0, 1.0, 0.0]]
    fusion, pose = walked_then_kept_unseen(sensors)
    upper = upper_body_only()
    errors_m = []
    for k in range(42, 50):
        back = standing(waist=(pose[WAIST, 0] - 1.2 * (k - 42) / 30, 1.0, 0.0), heading_deg=270.0)
        fused = fusion(views([back[MIRROR]], sensors, conf=upper, t=k / 30, local_ids=[[2]]))
        errors_m.append(np.linalg.norm(fused.positions[0, LEFT_HAND] - back[LEFT_HAND]))
    assert max(errors_m[4:]) < 0.05, np.round(errors_m, 2)


@pytest.mark.parametrize("gap_s, back_m", [(0.6, 0.5), (1.2, 0.2)])
def test_someone_back_after_a_gap_walks_the_way_they_went_meanwhile(gap_s, back_m):
    # A walker heading +X, watched from ahead, is lost for gap_s and found back_m back where they came from,
    # turned round: the sensor ahead now sees their back and its tracker swaps their labels. Legs out of
    # view, arms straight: from the first frame, only the way they went while unseen tells. After 0.6 s,
    # 0.5 m back is a walk; after 1.2 s, 0.2 m back is too little for one: they walked on, turned round and
    # came back.
    fusion = WamtFusion(plain(unmirror=True, filter="kalman"))
    sensors = [[4.0, 1.0, 0.0]]
    for k in range(30):
        pose = standing(waist=(-2.0 + 1.2 * k / 30, 1.0, 0.0), heading_deg=90.0)
        fusion(views([pose], sensors, t=k / 30))
    no_legs = np.ones(N_JOINTS)
    no_legs[[joint_index(f"{side}_{j}") for side in ("left", "right") for j in ("knee", "ankle", "foot")]] = 0.0
    back = standing(waist=(pose[WAIST, 0] - back_m, 1.0, 0.0), heading_deg=270.0)
    fused = fusion(views([back[MIRROR]], sensors, conf=no_legs, t=29 / 30 + gap_s, local_ids=[[2]]))
    assert np.linalg.norm(fused.positions[0, LEFT_HAND] - back[LEFT_HAND]) < 0.05


def test_a_tracker_that_turns_its_labels_with_the_person_is_corrected_within_a_few_frames():
    # The person turns round from facing the sensor (-Z) to facing away in one frame, and the tracker
    # swaps its labels as it does: the limbs stay where they were labelled, so no jump shows, but the
    # toes and the bent knees point the other way from then on.
    knees = [joint_index("left_knee"), joint_index("right_knee")]
    facing = standing(heading_deg=180.0)
    facing[knees, 2] -= 0.08
    away = standing(heading_deg=0.0)
    away[knees, 2] += 0.08
    sensors = [[0.0, 1.0, -3.0]]
    fusion = settled(facing, sensors)
    fused = [fusion(views([away[MIRROR]], sensors, t=(10 + k) / 30)) for k in range(3)]
    assert np.linalg.norm(fused[-1].positions[0, LEFT_HAND] - away[LEFT_HAND]) < 0.01


def test_a_frame_fused_before_does_not_pull_a_walker_back():
    # A walker at 1 m/s seen by the first cell only; 10 ms after its last frame, a merge brings another
    # cell's frame (of someone else) and the first cell's last frame once more: the walker moves on.
    fusion = WamtFusion(plain(filter="kalman"))
    sensors = [[0.0, 1.0, -2.0], [3.0, 1.0, -2.0]]
    first_only = np.stack([np.ones(N_JOINTS), np.zeros(N_JOINTS)])
    for k in range(30):
        t = k / 30
        pose = standing(waist=(t, 1.0, 2.0))
        last = fusion(views([pose, pose], sensors, conf=first_only, times=[t, t], t=t))
    t_new = 29 / 30 + 0.010
    again = fusion(views([pose, pose], sensors, conf=first_only, times=[29 / 30, t_new], t=t_new))
    # As a new measurement the old frame would pull the walker back to where it was (here by half).
    assert again.positions[0, WAIST, 0] - last.positions[0, WAIST, 0] == pytest.approx(0.010, abs=0.001)


def test_an_old_view_is_brought_forward_with_the_person_s_motion():
    fusion = WamtFusion(plain(time_align=True, filter="kalman"))
    sensors = [[0.0, 1.0, -2.0], [0.5, 1.0, -2.0]]
    for k in range(60):
        t = k / 30
        pose = standing(waist=(t * 1.0, 1.0, 2.0))
        stale = standing(waist=((t - 0.1) * 1.0, 1.0, 2.0))
        fused = fusion(views([pose, stale], sensors, times=[t, t - 0.1], t=t))
    assert fused.positions[0, WAIST, 0] == pytest.approx(59 / 30, abs=0.02)
    unaligned = WamtFusion(plain(filter="kalman"))
    for k in range(60):
        t = k / 30
        pose = standing(waist=(t * 1.0, 1.0, 2.0))
        stale = standing(waist=((t - 0.1) * 1.0, 1.0, 2.0))
        late = unaligned(views([pose, stale], sensors, times=[t, t - 0.1], t=t))
    assert late.positions[0, WAIST, 0] < 59 / 30 - 0.03


@pytest.mark.parametrize("name, most", [("kalman", 0.85), ("one-euro", 0.6)])
def test_the_filters_smooth_jitter(name, most):
    rng = np.random.default_rng(2)
    truth = standing()
    fusion = WamtFusion(plain(filter=name))
    out = []
    for k in range(120):
        noisy = truth + rng.normal(scale=0.02, size=truth.shape)
        out.append(fusion(views([noisy], [[0, 1, 0]], t=k / 30)).positions[0, HAND])
    assert np.std(np.array(out[30:]), axis=0).max() < most * 0.02


@pytest.mark.parametrize("name", ["kalman", "one-euro", "none"])
def test_the_filters_treat_each_person_on_their_own(name):
    """People filtered together, with their own time steps and gaps, come out as each filtered alone."""
    rng = np.random.default_rng(4)
    filt = make_filter(dataclasses.replace(FusionSettings(), filter=name))
    shape = (2, N_JOINTS)
    together = Tracks(**{k: np.broadcast_to(v, (*shape[:1], *v.shape)).copy() for k, v in TRACK_DEFAULTS.items()})
    alone = [Tracks(**{k: v[None].copy() for k, v in TRACK_DEFAULTS.items()}) for _ in range(2)]
    for k in range(40):
        measured = standing()[None] + rng.normal(scale=0.02, size=(2, N_JOINTS, 3))
        measured[1, :5] = np.nan if k % 7 == 0 else measured[1, :5]
        variance = np.full(shape, 0.02**2)
        guessed = rng.random(shape) < 0.2
        dt = np.array([1 / 30, 1 / 15 if k % 3 else 0.0])
        bridge_s = np.array([0.2, 0.1])
        together, bridged = filt.update(together, measured, variance, guessed, dt, bridge_s)
        for p in range(2):
            alone[p], alone_bridged = filt.update(alone[p], measured[p:p + 1], variance[p:p + 1],
                                                  guessed[p:p + 1], dt[p:p + 1], bridge_s[p:p + 1])
            np.testing.assert_allclose(together.position[p], alone[p].position[0], equal_nan=True)
            assert (bridged[p] == alone_bridged[0]).all()
    assert np.isfinite(together.position).all()


def test_the_filter_takes_the_labels_the_views_give_when_they_change():
    # Someone stands, feet 18 cm apart, seen with their labels the right way round; then the views (no
    # mirror decision here) give them the other way. The tracks change sides with them: a filter smoothing
    # from one labelling to the other would show each foot halfway across for a frame or two.
    truth = standing()
    fusion = WamtFusion(plain(filter="kalman"))
    for k in range(30):
        fusion(views([truth], [[0, 1, 0]], t=k / 30))
    fused = fusion(views([truth[MIRROR]], [[0, 1, 0]], t=30 / 30))
    foot = joint_index("left_foot")
    assert np.linalg.norm(fused.positions[0, foot] - truth[MIRROR][foot]) < 0.005


def test_a_joint_far_off_a_body_where_predicted_goes_on_as_predicted_unless_its_mirror_was_there():
    # A far Kinect's inferred guess a metre out is no reason to restart a hand's track while the rest of the
    # body is where predicted; a body found somewhere new restarts every joint, and a hand measured where
    # its mirror was predicted (the labels changed) follows the labels.
    filt = make_filter(FusionSettings())
    tracks = Tracks(**{k: v[None].copy() for k, v in TRACK_DEFAULTS.items()})
    truth = standing()[None]
    variance, dt, bridge_s = np.full((1, N_JOINTS), 0.02**2), np.array([1 / 30]), np.array([0.5])
    guessed = np.zeros((1, N_JOINTS), dtype=bool)
    for _ in range(30):
        tracks, _ = filt.update(tracks, truth, variance, guessed, dt, bridge_s)
    stray = truth.copy()
    stray[0, HAND] += [0.0, 0.0, 1.0]
    out, _ = filt.update(tracks, stray, variance, guessed, dt, bridge_s)
    assert np.linalg.norm(out.position[0, HAND] - truth[0, HAND]) < 0.01
    moved = truth + [3.0, 0.0, 0.0]
    out, _ = filt.update(tracks, moved, variance, guessed, dt, bridge_s)
    np.testing.assert_allclose(out.position[0], moved[0])
    relabelled = truth.copy()
    relabelled[0, HAND] = truth[0, MIRROR[HAND]]
    out, _ = filt.update(tracks, relabelled, variance, guessed, dt, bridge_s)
    np.testing.assert_allclose(out.position[0, HAND], truth[0, MIRROR[HAND]])


def test_a_guessed_joint_far_off_is_smoothed_as_the_noisy_guess_it_is():
    # A hand placed from an inferred forearm's rotation lands decimetres off at random: restarted at each
    # draw further than RESET_M, it would jump frame after frame. Short of GUESS_RESET_M it is smoothed;
    # found where its mirror was predicted, or with the body somewhere new, it restarts all the same.
    filt = make_filter(FusionSettings())
    tracks = Tracks(**{k: v[None].copy() for k, v in TRACK_DEFAULTS.items()})
    truth = standing()[None]
    variance, dt, bridge_s = np.full((1, N_JOINTS), 0.02**2), np.array([1 / 30]), np.array([0.5])
    guessed = np.eye(N_JOINTS, dtype=bool)[HAND][None]
    variance[guessed] = 0.3**2
    for _ in range(30):
        tracks, _ = filt.update(tracks, truth, variance, guessed, dt, bridge_s)
    off = truth.copy()
    off[0, HAND] += [0.0, 0.0, 0.7]
    out, _ = filt.update(tracks, off, variance, guessed, dt, bridge_s)
    moved = np.linalg.norm(out.position[0, HAND] - truth[0, HAND])
    assert 0.02 < moved < 0.35
    relabelled = truth.copy()
    relabelled[0, HAND] = truth[0, MIRROR[HAND]]
    out, _ = filt.update(tracks, relabelled, variance, guessed, dt, bridge_s)
    np.testing.assert_allclose(out.position[0, HAND], truth[0, MIRROR[HAND]])
    elsewhere = truth + [3.0, 0.0, 0.0]
    out, _ = filt.update(tracks, elsewhere, variance, guessed, dt, bridge_s)
    np.testing.assert_allclose(out.position[0], elsewhere[0])


def test_the_filter_bridges_short_gaps_only():
    truth = standing()
    fusion = WamtFusion(plain(filter="kalman", bridge_s=0.2))
    for k in range(90):
        fusion(views([truth], [[0, 1, 0]], t=k / 30))
    conf = np.ones((1, N_JOINTS))
    conf[0, HAND] = 0.0
    bridged = fusion(views([truth], [[0, 1, 0]], conf=conf, t=90 / 30))
    assert bridged.position_confidence[0, HAND] == 0.25 and np.isfinite(bridged.positions[0, HAND]).all()
    for k in range(91, 100):
        gone = fusion(views([truth], [[0, 1, 0]], conf=conf, t=k / 30))
    assert gone.position_confidence[0, HAND] == 0.0 or not np.isfinite(gone.positions[0, HAND]).all()


def test_an_inferred_joint_far_off_its_seen_parent_is_placed_by_the_skeleton():
    # A tracker's guess at a hip hidden at its view's edge can land a body's width out: held to its bone's
    # length there, the leg would hang from it askew. Placed from the waist it hangs from, it is where a hip
    # belongs. A guess near its bone's length stays as measured, and so does one far off a parent that no view
    # sees clearly either: there is no sure joint to place it from.
    truth = standing(heading_deg=0.0)
    hip, other = joint_index("right_hip"), joint_index("left_hip")
    assert PARENTS[hip] == WAIST
    conf = np.ones(N_JOINTS)
    conf[hip] = 0.5
    far = truth.copy()
    far[hip] = truth[hip] + 2.0 * (truth[hip] - truth[other])
    fused = WamtFusion(plain(complete_skeleton=True))(views([far], [[0.0, 1.0, 0.0]], conf=conf))
    np.testing.assert_allclose(fused.positions[0, hip], truth[hip], atol=1e-9)
    assert fused.position_confidence[0, hip] < 0.5
    near = truth.copy()
    near[hip] += [0.0, 0.0, 0.05]
    kept = WamtFusion(plain(complete_skeleton=True))(views([near], [[0.0, 1.0, 0.0]], conf=conf))
    np.testing.assert_allclose(kept.positions[0, hip], near[hip])
    conf[WAIST] = 0.5
    unsure = WamtFusion(plain(complete_skeleton=True))(views([far], [[0.0, 1.0, 0.0]], conf=conf))
    np.testing.assert_allclose(unsure.positions[0, hip], far[hip])


def test_an_inferred_hip_or_knee_on_the_other_side_of_the_seen_shoulders_is_placed_by_the_skeleton():
    # A hip a view only infers, lying where the other hip is, is as far from the waist as a hip should be,
    # but the shoulders that view sees clearly say it is on the wrong side; the leg below it would follow.
    # Placed from the waist, it is where a hip belongs; so is a knee inferred under the other hip. Without
    # clear shoulders there is nothing to tell.
    truth = standing(heading_deg=0.0)
    for joint, other in (("right_hip", "left_hip"), ("left_knee", "right_knee")):
        joint, other = joint_index(joint), joint_index(other)
        conf = np.ones(N_JOINTS)
        conf[joint] = 0.5
        swapped = truth.copy()
        swapped[joint] = truth[other]
        fused = WamtFusion(plain(complete_skeleton=True))(views([swapped], [[0.0, 1.0, 0.0]], conf=conf))
        np.testing.assert_allclose(fused.positions[0, joint], truth[joint], atol=1e-9)
        conf[joint_index("left_shoulder")] = 0.5
        unsure = WamtFusion(plain(complete_skeleton=True))(views([swapped], [[0.0, 1.0, 0.0]], conf=conf))
        np.testing.assert_allclose(unsure.positions[0, joint], swapped[joint])


def below_the_view(truth, turn, rotations, no_rotation=()) -> Views:
    """A view of ``truth`` that sees neither the left ankle nor the left foot; every segment turned by ``turn``
    but those in ``rotations`` (joint: quaternion), and no rotation given for the joints ``no_rotation``."""
    conf = np.ones(N_JOINTS)
    conf[[joint_index("left_ankle"), joint_index("left_foot")]] = 0.0
    seen = views([truth], [[0.0, 1.0, 0.0]], conf=conf)
    turned = np.tile(turn, (1, 1, N_JOINTS, 1))
    for joint, rotation in rotations.items():
        turned[0, 0, joint] = rotation
    rotation_conf = seen.rotation_confidence.copy()
    rotation_conf[0, 0, list(no_rotation)] = 0.0
    return dataclasses.replace(seen, rotations=np.where(rotation_conf[..., None] > 0, turned, np.nan),
                               rotation_confidence=rotation_conf)


def test_a_joint_no_view_holds_is_placed_from_its_parent_and_its_rotation():
    turn = quaternion.from_axis_angle(UP, math.pi)
    # The left shin swung 30 degrees forward: the knee's rotation says so, while no view sees the ankle or
    # the foot (below a near sensor's view), nor gives the ankle a rotation: the foot stands flat.
    shin = quaternion.multiply(turn, quaternion.from_axis_angle(np.array([1.0, 0.0, 0.0]), math.radians(-30)))
    knee, ankle, foot = (joint_index(f"left_{n}") for n in ("knee", "ankle", "foot"))
    truth = standing()
    truth[ankle] = truth[knee] + quaternion.rotate(shin, REST_OFFSETS_M[ankle])
    truth[foot] = truth[ankle] + quaternion.rotate(turn, REST_OFFSETS_M[foot])
    seen = below_the_view(truth, turn, {knee: shin})
    fused = WamtFusion(plain(complete_skeleton=True))(seen)
    for j in (ankle, foot):
        np.testing.assert_allclose(fused.positions[0, j], truth[j], atol=1e-9)
        assert fused.position_confidence[0, j] == 0.1 and fused.weights[0, j] == 0.0
    assert fused.position_confidence[0, knee] == 1.0
    assert (truth[ankle] - truth[knee])[2] < -0.15  # swung forward (the person faces -Z), not straight down
    bare = WamtFusion(plain())(seen)
    assert not np.isfinite(bare.positions[0, [ankle, foot]]).any()
    assert (bare.position_confidence[0, [ankle, foot]] == 0).all()


def test_a_lower_leg_with_no_rotation_known_hangs_from_the_knee_not_along_the_thigh():
    # Mid-stride, the left thigh swung 30 degrees forward; the view sees the knee but gives it no
    # rotation, and sees neither the ankle nor the foot. A walker's shin swings back and forth about the
    # vertical, so the best guess hangs it straight down from the knee, the foot flat; the thigh's line
    # would put the ankle 0.2 m forward.
    turn = quaternion.from_axis_angle(UP, math.pi)
    thigh = quaternion.multiply(turn, quaternion.from_axis_angle(np.array([1.0, 0.0, 0.0]), math.radians(-30)))
    hip, knee, ankle, foot = (joint_index(f"left_{n}") for n in ("hip", "knee", "ankle", "foot"))
    truth = standing()
    truth[knee] = truth[hip] + quaternion.rotate(thigh, REST_OFFSETS_M[knee])
    truth[ankle] = truth[knee] + quaternion.rotate(turn, REST_OFFSETS_M[ankle])
    truth[foot] = truth[ankle] + quaternion.rotate(turn, REST_OFFSETS_M[foot])
    seen = below_the_view(truth, turn, {hip: thigh}, no_rotation=[knee])
    fused = WamtFusion(plain(complete_skeleton=True))(seen)
    for j in (ankle, foot):
        np.testing.assert_allclose(fused.positions[0, j], truth[j], atol=1e-9)
        assert fused.position_confidence[0, j] == 0.1


@pytest.mark.parametrize("seen_frames", [2, 30])
def test_a_person_is_predicted_no_longer_than_they_were_seen(seen_frames):
    # A walker glimpsed for two frames (at the edge of a view, say) says little of where they go next: they
    # are predicted for no longer than that; one seen for a second is bridged for the full 0.5 s.
    fusion = WamtFusion(plain(filter="kalman"))
    sensors = [[0.0, 1.0, 0.0]]
    for k in range(seen_frames):
        fusion(views([standing(waist=(0.0, 1.0, 3.0 - k / 30))], sensors, t=k / 30))
    nobody = np.zeros(N_JOINTS)
    predicted = []
    for k in range(seen_frames, seen_frames + 6):
        fused = fusion(views([standing()], sensors, conf=nobody, t=k / 30))
        held = np.isfinite(fused.positions[0]).all() and (fused.position_confidence[0] == 0.25).all()
        predicted.append(bool(held))
    assert predicted == ([True, False, False, False, False, False] if seen_frames == 2 else [True] * 6)


def test_a_person_no_view_holds_is_bridged_longer_than_a_joint_no_view_holds_of_someone_in_view():
    # A node keeps someone no view holds for longer only while they are hidden behind another body.
    sensors, hidden_s = [[0.0, 1.0, 0.0]], []
    for conf in (np.eye(N_JOINTS)[HAND] == 0, np.zeros(N_JOINTS)):
        fusion = WamtFusion(plain(filter="kalman"))
        for k in range(60):
            fusion(views([standing()], sensors, t=k / 30))
        held = [np.isfinite(fusion(views([standing()], sensors, conf=conf, t=k / 30)).positions[0, HAND]).all()
                for k in range(60, 120)]
        hidden_s.append(held.index(False) / 30)
    hand_s, body_s = hidden_s
    settings = FusionSettings()
    assert hand_s == pytest.approx(settings.bridge_s, abs=0.04)
    assert body_s == pytest.approx(settings.bridge_hidden_s, abs=0.04)


def test_a_person_no_view_holds_moves_as_one_body_and_relaxes_to_a_symmetric_stance():
    left_foot, right_foot = joint_index("left_foot"), joint_index("right_foot")
    left_hip, right_hip = joint_index("left_hip"), joint_index("right_hip")
    fusion = WamtFusion(plain(filter="kalman"))
    speed = np.array([0.0, 0.0, -1.0])  # walking towards -Z, facing it
    for k in range(45):
        pose = standing(waist=(0.0, 1.0, 4.0)) + speed * k / 30
        # The left foot swings forward fast as the last frames come in.
        pose[left_foot] += speed * max(0, k - 35) * 0.03
        last = fusion(views([pose], [[0.0, 1.0, 0.0]], t=k / 30))
    for k in range(45, 57):
        gone = fusion(views([pose], [[0.0, 1.0, 0.0]], conf=np.zeros(N_JOINTS), t=k / 30))
    assert (gone.position_confidence[0] == 0.25).all()
    waist_moved = gone.positions[0, WAIST] - last.positions[0, WAIST]
    assert waist_moved[2] < -0.2 and abs(waist_moved[0]) < 0.05  # on along the walk
    # The body keeps its heading and width.
    np.testing.assert_allclose(gone.positions[0, left_hip] - gone.positions[0, right_hip],
                               last.positions[0, left_hip] - last.positions[0, right_hip], atol=0.02)
    # The swinging foot neither runs ahead of the body nor stays out in front: both feet meet under it.
    ahead_before = (last.positions[0, right_foot] - last.positions[0, left_foot])[2]
    ahead_after = (gone.positions[0, right_foot] - gone.positions[0, left_foot])[2]
    assert ahead_before > 0.2 and abs(ahead_after) < 0.25 * ahead_before


def test_a_walker_no_view_holds_relaxes_with_the_feet_under_the_hips():
    # A walker puts each foot down near the midline; relaxed to a stance, the feet stand under the hips,
    # as someone standing does, on the sides the labels give them.
    legs = {side: [joint_index(f"{side}_{j}") for j in ("knee", "ankle", "foot")] for side in ("left", "right")}
    left_hip, right_hip = joint_index("left_hip"), joint_index("right_hip")
    fusion = WamtFusion(plain(filter="kalman"))
    speed = np.array([0.0, 0.0, -1.0])  # walking towards -Z, facing it
    for k in range(45):
        pose = standing(waist=(0.0, 1.0, 4.0)) + speed * k / 30
        pose[legs["left"] + legs["right"], 0] = pose[WAIST, 0]
        last = fusion(views([pose], [[0.0, 1.0, 0.0]], t=k / 30))
    for k in range(45, 57):
        gone = fusion(views([pose], [[0.0, 1.0, 0.0]], conf=np.zeros(N_JOINTS), t=k / 30))
    assert np.abs(last.positions[0, legs["left"], 0] - last.positions[0, WAIST, 0]).max() < 0.02
    for side, hip in (("left", left_hip), ("right", right_hip)):
        np.testing.assert_allclose(gone.positions[0, legs[side], 0], gone.positions[0, hip, 0], atol=0.02)


def test_a_walker_last_seen_in_a_bad_guess_relaxes_about_the_way_they_walk():
    # A tracker's last frames of someone at its view's edge put the hips and shoulders on the wrong sides;
    # the walker faces where they walk, and their feet come to stand on the sides the labels give them.
    legs = {side: [joint_index(f"{side}_{j}") for j in ("knee", "ankle", "foot")] for side in ("left", "right")}
    core = [joint_index(f"{side}_{j}") for side in ("left", "right") for j in ("hip", "shoulder")]
    fusion = WamtFusion(plain(filter="kalman"))
    speed = np.array([0.0, 0.0, -1.5])  # walking towards -Z, facing it: the left is at -X
    for k in range(60):
        pose = standing(waist=(0.0, 1.0, 6.0)) + speed * k / 30
        if k >= 50:
            pose[core] = pose[core][[2, 3, 0, 1]]
        fusion(views([pose], [[0.0, 1.0, 0.0]], t=k / 30))
    for k in range(60, 72):
        gone = fusion(views([pose], [[0.0, 1.0, 0.0]], conf=np.zeros(N_JOINTS), t=k / 30))
    waist_x = gone.positions[0, WAIST, 0]
    assert (gone.positions[0, legs["left"], 0] < waist_x - 0.05).all()
    assert (gone.positions[0, legs["right"], 0] > waist_x + 0.05).all()


def test_someone_standing_whom_no_view_holds_for_a_moment_keeps_their_pose():
    pose = standing()
    pose[LEFT_HAND] += [0.0, 0.4, 0.1]  # a raised hand: nothing symmetric about it
    fusion = WamtFusion(plain(filter="kalman"))
    for k in range(45):
        last = fusion(views([pose], [[0.0, 1.0, 0.0]], t=k / 30))
    for k in range(45, 51):
        gone = fusion(views([pose], [[0.0, 1.0, 0.0]], conf=np.zeros(N_JOINTS), t=k / 30))
    np.testing.assert_allclose(gone.positions[0], last.positions[0], atol=0.01)
    # Unseen for long enough to have turned round, they may face either way: which hand is up is unknown.
    for k in range(51, 66):
        gone = fusion(views([pose], [[0.0, 1.0, 0.0]], conf=np.zeros(N_JOINTS), t=k / 30))
    raised = gone.positions[0, [LEFT_HAND, HAND], 1] - last.positions[0, HAND, 1]
    np.testing.assert_allclose(raised, [0.2, 0.2], atol=0.02)


def test_bones_are_held_to_the_learned_profile():
    truth = standing()
    fusion = WamtFusion(plain(skeleton_profile=True, profile_seconds=0.5))
    for k in range(20):
        fusion(views([truth], [[0, 1, 0]], t=k / 30))
    assert 1 in fusion.skeleton_profiles()
    stretched = truth.copy()
    elbow, wrist = joint_index("left_elbow"), joint_index("left_wrist")
    stretched[wrist] += (truth[wrist] - truth[elbow]) * 0.3
    fused = fusion(views([stretched], [[0, 1, 0]], t=1.0))
    true_length = np.linalg.norm(truth[wrist] - truth[elbow])
    raw_length = np.linalg.norm(stretched[wrist] - stretched[elbow])
    fused_length = np.linalg.norm(fused.positions[0, wrist] - fused.positions[0, elbow])
    assert abs(fused_length - true_length) < 0.5 * abs(raw_length - true_length)


def test_a_bone_is_held_by_moving_its_less_sure_end():
    # An inferred hand (wrist to fingertip) a third of a forearm too far out goes back towards the profile's
    # forearm length, and the elbow a view sees goes out to meet it by less: half each, they would meet
    # halfway.
    truth = standing()
    fusion = WamtFusion(plain(skeleton_profile=True, profile_seconds=0.5))
    for k in range(20):
        fusion(views([truth], [[0, 1, 0]], t=k / 30))
    elbow = joint_index("left_elbow")
    hand = [joint_index(f"left_{j}") for j in ("wrist", "hand", "fingertip")]
    stretched = truth.copy()
    stretched[hand] += (truth[hand[0]] - truth[elbow]) * 0.3
    conf = np.ones(N_JOINTS)
    conf[hand] = 0.5
    fused = fusion(views([stretched], [[0, 1, 0]], conf=conf, t=1.0))
    assert fused.position_confidence[0, hand[0]] < fused.position_confidence[0, elbow]
    elbow_moved = np.linalg.norm(fused.positions[0, elbow] - stretched[elbow])
    wrist_moved = np.linalg.norm(fused.positions[0, hand[0]] - stretched[hand[0]])
    assert wrist_moved > 0.02
    assert elbow_moved < 0.7 * wrist_moved


def test_a_profile_handed_down_holds_the_bones_at_once():
    truth = standing()
    elbow, wrist = joint_index("left_elbow"), joint_index("left_wrist")
    learner = WamtFusion(plain(skeleton_profile=True, profile_seconds=0.5))
    for k in range(20):
        learner(views([truth], [[0, 1, 0]], t=k / 30))
    profile = learner.skeleton_profiles()[1]
    # A node below that has seen the person for one frame only, with a wrong forearm.
    below = WamtFusion(plain(skeleton_profile=True, profile_seconds=2.0))
    stretched = truth.copy()
    stretched[wrist] += (truth[wrist] - truth[elbow]) * 0.3
    below(views([stretched], [[0, 1, 0]], t=0.0))
    assert below.skeleton_profiles() == {}
    assert below.adopt_profiles({1: profile, 99: profile}) == 1
    np.testing.assert_array_equal(below.skeleton_profiles()[1], profile)
    fused = below(views([stretched], [[0, 1, 0]], t=1 / 30))
    true_length = np.linalg.norm(truth[wrist] - truth[elbow])
    raw_length = np.linalg.norm(stretched[wrist] - stretched[elbow])
    fused_length = np.linalg.norm(fused.positions[0, wrist] - fused.positions[0, elbow])
    assert abs(fused_length - true_length) < 0.5 * abs(raw_length - true_length)


def test_an_unknown_filter_is_a_config_error_naming_the_choices():
    with pytest.raises(ConfigError, match="kalman"):
        make_filter(dataclasses.replace(FusionSettings(), filter="wiener"))


def test_wamt_beats_the_paper_where_a_sensor_sees_the_back(motion_dir: Path):
    scenario = load_scenario("back-facing", (motion_dir,))
    scenario = dataclasses.replace(scenario, duration_s=20.0)
    traces, _ = evaluate(scenario, ["paper", "wamt"])
    results = {t.strategy: score(t) for t in traces}
    paper, wamt = results["paper"], results["wamt"]
    assert wamt["mpjpe_mm_multiview"] < 0.7 * paper["mpjpe_mm_multiview"]
    assert wamt["mpjpe_mm"] < paper["mpjpe_mm"]
    assert paper["lr_swap_rate"] > 0.1 > 0.002 >= wamt["lr_swap_rate"]
    assert wamt["completeness"] >= 0.99
    assert wamt["jitter_mm_s2"] < 0.6 * paper["jitter_mm_s2"]
    assert wamt["id_switches"] == 0


def test_four_people_crossing_the_hall_keep_their_ids_and_labels():
    scenario = dataclasses.replace(load_scenario("hall"), duration_s=30.0)
    traces, _ = evaluate(scenario, ["paper", "wamt"])
    torsos = traces[-1].truth[:, :, joint_index("torso"), ::2]
    apart_m = np.linalg.norm(torsos[:, :, None] - torsos[:, None], axis=-1)
    closest_m = np.where(np.eye(torsos.shape[1], dtype=bool), np.inf, apart_m).min()
    assert closest_m < 1.0, "the people must pass close to each other for this to test anything"
    results = {t.strategy: score(t) for t in traces}
    paper, wamt = results["paper"], results["wamt"]
    assert wamt["id_switches"] == 0
    assert paper["lr_swap_rate"] > 0.1 > 0.001 >= wamt["lr_swap_rate"]
    assert wamt["completeness"] >= 0.99
    assert wamt["mpjpe_mm_multiview"] < 0.7 * paper["mpjpe_mm_multiview"]
    assert wamt["jitter_mm_s2"] < 0.5 * paper["jitter_mm_s2"]


def test_feet_below_a_near_sensor_s_view_are_completed_from_the_legs(motion_dir: Path):
    # In this rig one sensor sees the CMU walker from close by, its left ankle and foot below the view.
    scenario = load_scenario("holdout-room-to-room", (motion_dir,))
    scenario = dataclasses.replace(scenario, duration_s=30.0)
    without = dataclasses.replace(scenario.rig.merge, fusion=FusionSettings(complete_skeleton=False))
    bare = dataclasses.replace(scenario, rig=dataclasses.replace(scenario.rig, merge=without))
    completed = score(evaluate(scenario, ["wamt"])[0][0])
    left_out = score(evaluate(bare, ["wamt"])[0][0])
    assert left_out["completeness"] < 0.97 and completed["completeness"] >= 0.99
    # The guesses cost some accuracy, not much: the joints placed are those of a real leg.
    assert completed["mpjpe_mm"] < left_out["mpjpe_mm"] + 6.0


RIG = """
[rig]
name = "t"
master = "a"
[[cell]]
name = "a"
[cell.placement]
"""


def test_the_merge_table_of_a_rig_chooses_the_strategy_and_its_parts(tmp_path):
    path = tmp_path / "rig.toml"
    path.write_text(RIG + '[merge]\nstrategy = "wamt"\n[merge.wamt]\nunmirror = false\nfilter = "one-euro"\n')
    merge = load_rig(path).merge
    assert merge.strategy == "wamt" and merge.fusion.unmirror is False and merge.fusion.filter == "one-euro"
    assert isinstance(merge.make(), WamtFusion) and merge.make().settings.unmirror is False
    assert load_rig(_write(tmp_path, RIG)).merge.strategy == "wamt"


@pytest.mark.parametrize(
    "table, message",
    [
        ('[merge]\nstrategy = "best"\n', "merge.strategy: unknown merge strategy 'best'"),
        ('[merge.wamt]\nunmirrror = true\n', "merge.wamt.unmirrror: unknown key"),
        ('[merge.wamt]\nfilter = "wiener"\n', "merge.wamt.filter: unknown filter 'wiener'"),
        ('[merge.wamt]\noutlier_sigmas = -1\n', "merge.wamt.outlier_sigmas: expected a number >= 0"),
        ('[merge.wamt]\nunmirror = 1\n', "merge.wamt.unmirror: expected true or false"),
    ],
)
def test_a_broken_merge_table_names_the_key(tmp_path, table, message):
    with pytest.raises(ConfigError, match=re.escape(message)):
        load_rig(_write(tmp_path, RIG + table))


def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "rig.toml"
    path.write_text(text)
    return path
