"""Joint maps: tables cover their sources, conversion averages, propagates confidence and NaNs."""

from __future__ import annotations

import numpy as np
import pytest

from wamt import quaternion as quat
from wamt.errors import ConfigError, FrameError
from wamt.joint_maps import (
    AZURE_KINECT,
    KINECT_V2,
    MEDIAPIPE_POSE,
    NITE2,
    JointMap,
    cmu_bvh_map,
    convert,
    make_joint_map,
)
from wamt.joints import JOINT_NAMES, joint_index

ALL_MAPS = [NITE2, KINECT_V2, AZURE_KINECT, MEDIAPIPE_POSE]

CMU_3DSMAX = (
    "Hips", "LHipJoint", "LeftHip", "LeftKnee", "LeftAnkle", "LeftToe", "LeftToe_end", "RHipJoint",
    "RightHip", "RightKnee", "RightAnkle", "RightToe", "RightToe_end", "lowerback", "Chest", "Chest2",
    "lowerneck", "Neck", "Head", "Head_end", "LeftCollar", "LeftShoulder", "LeftElbow", "LeftWrist",
    "lhand", "LFingers", "LFingers_end", "LThumb", "RightCollar", "RightShoulder", "RightElbow",
    "RightWrist", "rhand", "RFingers", "RFingers_end", "RThumb",
)
CMU_MOTIONBUILDER = (
    "Hips", "LHipJoint", "LeftUpLeg", "LeftLeg", "LeftFoot", "LeftToeBase", "RHipJoint", "RightUpLeg",
    "RightLeg", "RightFoot", "RightToeBase", "LowerBack", "Spine", "Spine1", "Neck", "Neck1", "Head",
    "LeftShoulder", "LeftArm", "LeftForeArm", "LeftHand", "LeftFingerBase", "LeftHandIndex1",
    "RightShoulder", "RightArm", "RightForeArm", "RightHand", "RightFingerBase", "RightHandIndex1",
)


def random_pose(joint_map: JointMap, lead: tuple[int, ...] = (), seed: int = 0):
    rng = np.random.default_rng(seed)
    n = len(joint_map.source_names)
    pos = rng.normal(size=lead + (n, 3))
    rot = quat.normalize(rng.normal(size=lead + (n, 4)))
    conf = rng.uniform(0.2, 1.0, size=lead + (n,))
    return pos, rot, conf


@pytest.mark.parametrize(
    ("joint_map", "count"), [(NITE2, 15), (KINECT_V2, 25), (AZURE_KINECT, 32), (MEDIAPIPE_POSE, 33)]
)
def test_each_map_lists_its_source_joints_and_maps_only_those(joint_map, count):
    assert len(joint_map.source_names) == count == len(set(joint_map.source_names))
    for canonical, sources in joint_map.table.items():
        assert canonical in JOINT_NAMES
        assert set(sources) <= set(joint_map.source_names)
    for core in ("head", "neck", "torso", "waist", "left_shoulder", "right_elbow", "left_hip", "right_knee"):
        assert core in joint_map.table, (joint_map.name, core)


def test_nite2_sources_are_in_jointtype_order():
    assert NITE2.source_names[:3] == ("HEAD", "NECK", "LEFT_SHOULDER")
    assert NITE2.source_names[8] == "TORSO" and NITE2.source_names[-1] == "RIGHT_FOOT"
    assert NITE2.table["left_hand"] == ("LEFT_HAND",)


def test_left_maps_to_left_in_every_map():
    for joint_map in ALL_MAPS:
        for canonical, sources in joint_map.table.items():
            if canonical.startswith("left_"):
                assert all("left" in s.lower() for s in sources), (joint_map.name, canonical)


def test_mediapipe_midline_joints_are_means_with_the_least_confidence():
    pos, rot, conf = random_pose(MEDIAPIPE_POSE)
    out = convert(MEDIAPIPE_POSE, pos, rot, conf)
    i = MEDIAPIPE_POSE.source_names.index
    neck, waist = joint_index("neck"), joint_index("waist")
    np.testing.assert_allclose(out.positions[neck], (pos[i("left_shoulder")] + pos[i("right_shoulder")]) / 2)
    np.testing.assert_allclose(out.positions[waist], (pos[i("left_hip")] + pos[i("right_hip")]) / 2)
    assert out.confidence[waist] == min(conf[i("left_hip")], conf[i("right_hip")])
    assert out.rotation_confidence[waist] == 0 and np.all(np.isnan(out.rotations[waist]))
    knee = joint_index("left_knee")
    np.testing.assert_array_equal(out.positions[knee], pos[i("left_knee")])
    np.testing.assert_array_equal(out.rotations[knee], rot[i("left_knee")])
    assert out.rotation_confidence[knee] == conf[i("left_knee")]


@pytest.mark.parametrize("joint_map", ALL_MAPS)
def test_unmapped_joints_are_nan_with_zero_confidence(joint_map):
    out = convert(joint_map, *random_pose(joint_map))
    unmapped = [joint_index(n) for n in JOINT_NAMES if n not in joint_map.table]
    mapped = [joint_index(n) for n in joint_map.table]
    assert np.all(np.isnan(out.positions[unmapped])) and np.all(out.confidence[unmapped] == 0)
    assert np.all(np.isnan(out.rotations[unmapped])) and np.all(out.rotation_confidence[unmapped] == 0)
    assert np.all(np.isfinite(out.positions[mapped])) and np.all(out.confidence[mapped] > 0)


def test_nite_has_no_collars_or_wrists():
    out = convert(NITE2, *random_pose(NITE2))
    for joint in ("left_collar", "right_wrist", "left_ankle", "right_fingertip"):
        assert out.confidence[joint_index(joint)] == 0


def test_an_untracked_source_voids_only_the_joints_built_from_it():
    pos, rot, conf = random_pose(MEDIAPIPE_POSE)
    i = MEDIAPIPE_POSE.source_names.index
    conf[i("left_hip")] = 0.0
    pos[i("left_hip")] = np.nan
    pos[i("right_shoulder")] = np.nan  # tracked but not finite: counts as untracked
    out = convert(MEDIAPIPE_POSE, pos, rot, conf)
    for joint in ("waist", "left_hip", "torso", "neck", "right_shoulder"):
        j = joint_index(joint)
        assert out.confidence[j] == 0 and np.all(np.isnan(out.positions[j]))
    for joint in ("right_hip", "left_shoulder", "head"):
        j = joint_index(joint)
        assert out.confidence[j] > 0 and np.all(np.isfinite(out.positions[j]))


def test_conversion_is_vectorised_over_leading_axes():
    pos, rot, conf = random_pose(KINECT_V2, lead=(3, 2))
    out = convert(KINECT_V2, pos, rot, conf)
    assert out.positions.shape == (3, 2, 24, 3) and out.rotations.shape == (3, 2, 24, 4)
    single = convert(KINECT_V2, pos[1, 0], rot[1, 0], conf[1, 0])
    np.testing.assert_array_equal(out.positions[1, 0], single.positions)
    np.testing.assert_array_equal(out.rotation_confidence[1, 0], single.rotation_confidence)


def test_missing_rotations_give_nan_rotations_and_zero_rotation_confidence():
    pos, _, conf = random_pose(AZURE_KINECT)
    out = convert(AZURE_KINECT, pos, None, conf)
    assert np.all(np.isnan(out.rotations)) and np.all(out.rotation_confidence == 0)
    assert out.confidence[joint_index("left_collar")] > 0


def test_wrong_shapes_raise_frame_errors():
    pos, rot, conf = random_pose(NITE2)
    with pytest.raises(FrameError, match="15"):
        convert(NITE2, pos[:14], rot[:14], conf[:14])
    with pytest.raises(FrameError, match="rotations"):
        convert(NITE2, pos, rot[..., :3], conf)


def test_make_joint_map_rejects_unknown_names():
    with pytest.raises(ConfigError, match="elbo"):
        make_joint_map("x", ("a",), {"left_elbo": "a"})
    with pytest.raises(ConfigError, match="'b'"):
        make_joint_map("x", ("a",), {"left_elbow": ("a", "b")})


def test_cmu_3dsmax_spellings_map_shoulder_collar_and_hand():
    table = cmu_bvh_map(CMU_3DSMAX).table
    assert table["left_shoulder"] == ("LeftShoulder",) and table["left_collar"] == ("LeftCollar",)
    assert table["right_hand"] == ("RFingers",) and table["left_fingertip"] == ("LFingers_end",)
    assert table["left_foot"] == ("LeftToe",) and table["waist"] == ("Hips",)
    assert len(table) == 24


def test_cmu_motionbuilder_spellings_reuse_no_name_and_keep_meanings():
    table = cmu_bvh_map(CMU_MOTIONBUILDER).table
    assert table["left_shoulder"] == ("LeftArm",) and table["left_collar"] == ("LeftShoulder",)
    assert table["left_wrist"] == ("LeftHand",) and table["left_hand"] == ("LeftFingerBase",)
    assert table["right_ankle"] == ("RightFoot",) and table["right_foot"] == ("RightToeBase",)
    assert table["left_hip"] == ("LeftUpLeg",) and table["left_knee"] == ("LeftLeg",)
    used = [s for sources in table.values() for s in sources]
    assert len(used) == len(set(used))


def test_cmu_matching_ignores_case():
    names = tuple(n.lower() for n in CMU_3DSMAX)
    assert cmu_bvh_map(names).table["head"] == ("head",)


def test_cmu_map_without_a_head_names_the_missing_joint():
    names = tuple(n for n in CMU_3DSMAX if not n.startswith("Head"))
    with pytest.raises(ConfigError, match="head: one of Head"):
        cmu_bvh_map(names)
