"""The NiTE 2 conversion, on inputs built from NiTE 2's own documented ctypes types."""

from __future__ import annotations

import numpy as np
import pytest

from wamt import quaternion as quat
from wamt.joints import joint_index
from wamt.sources.nite import SKELETON_TRACKED, USER_LOST, USER_NEW, nite_users_to_frame

c_api = pytest.importorskip("openni._nite2", reason="the openni package (pip install 'wamt[openni]')")


def _user(user_id: int, state: int, skeleton_state: int = SKELETON_TRACKED, conf: float = 1.0):
    user = c_api.NiteUserData()
    user.id = user_id
    user.state = state
    user.skeleton.state = skeleton_state
    for k in range(15):
        joint = user.skeleton.joints[k]
        joint.jointType = k
        joint.position.x, joint.position.y, joint.position.z = 10.0 * k, 1000.0 + k, 2500.0
        joint.positionConfidence = conf
        joint.orientation.x, joint.orientation.y, joint.orientation.z, joint.orientation.w = 0, 0, 0, 1
        joint.orientationConfidence = 0.5
    return user


def test_tracked_skeletons_become_canonical_joints_in_metres():
    users = [_user(1, 1), _user(2, USER_NEW, skeleton_state=1)]
    result = nite_users_to_frame("kinect", 5.0, 3, users)
    frame = result.frame
    assert frame.user_ids.tolist() == [1] and result.appeared == (2,)
    head, torso = joint_index("head"), joint_index("torso")
    np.testing.assert_allclose(frame.positions[0, head], [0.0, 1.0, 2.5])
    np.testing.assert_allclose(frame.positions[0, torso], [0.08, 1.008, 2.5])
    # The waist is the middle of NiTE's hips (9 and 10).
    np.testing.assert_allclose(frame.positions[0, joint_index("waist")], [0.095, 1.0095, 2.5])
    assert frame.position_confidence[0, joint_index("left_wrist")] == 0
    assert frame.rotation_confidence[0, head] == 0.5


def test_nites_identity_facing_the_sensor_is_a_half_turn_from_the_rest_pose():
    frame = nite_users_to_frame("kinect", 0.0, 0, [_user(1, 1)]).frame
    facing = quat.rotate(frame.rotations[0, joint_index("torso")], np.array([0.0, 0.0, 1.0]))
    np.testing.assert_allclose(facing, [0.0, 0.0, -1.0], atol=1e-12)


def test_inferred_and_lost_joints_keep_nites_confidence_and_lost_users_are_reported():
    half = _user(4, 1, conf=0.5)
    half.skeleton.joints[0].positionConfidence = 0.0
    half.skeleton.joints[0].orientation.w = 0.0
    result = nite_users_to_frame("kinect", 0.0, 0, [half, _user(9, USER_LOST)])
    assert result.lost == (9,) and result.frame.user_ids.tolist() == [4]
    assert result.frame.position_confidence[0, joint_index("neck")] == 0.5
    assert result.frame.position_confidence[0, joint_index("head")] == 0
    assert result.frame.rotation_confidence[0, joint_index("head")] == 0


def test_nobody_tracked_is_an_empty_frame():
    result = nite_users_to_frame("kinect", 1.0, 2, [])
    assert result.frame.is_empty and result.frame.timestamp == 1.0
