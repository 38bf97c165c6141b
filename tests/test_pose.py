"""Frames built from outside data are checked once, with errors that name the problem."""

from __future__ import annotations

import numpy as np
import pytest

from wamt import quaternion
from wamt.errors import FrameError
from wamt.joints import JOINT_NAMES, MIRROR, N_JOINTS, PARENTS, joint_index
from wamt.pose import Frame, Sightings


def arrays(n=2):
    rng = np.random.default_rng(0)
    return dict(
        user_ids=np.arange(n),
        positions=rng.normal(size=(n, N_JOINTS, 3)),
        rotations=np.tile(quaternion.IDENTITY, (n, N_JOINTS, 1)),
        position_confidence=np.ones((n, N_JOINTS)),
    )


def test_canonical_joints_are_openni_faast_station_order():
    assert N_JOINTS == 24
    assert JOINT_NAMES[0] == "head" and JOINT_NAMES[3] == "waist"
    assert JOINT_NAMES[9] == "left_fingertip" and JOINT_NAMES[23] == "right_foot"


def test_mirror_swaps_sides_and_is_an_involution():
    assert JOINT_NAMES[MIRROR[joint_index("left_knee")]] == "right_knee"
    assert MIRROR[joint_index("torso")] == joint_index("torso")
    np.testing.assert_array_equal(MIRROR[MIRROR], np.arange(N_JOINTS))


def test_every_joint_reaches_the_waist_through_its_parents():
    for j in range(N_JOINTS):
        steps, k = 0, j
        while PARENTS[k] >= 0 and steps < N_JOINTS:
            k, steps = PARENTS[k], steps + 1
        assert JOINT_NAMES[k] == "waist"


def test_untracked_joints_become_nan_and_tracked_rotations_unit():
    a = arrays()
    a["position_confidence"][0, 5] = 0.0
    a["rotations"][1, 2] = [0, 0, 0, 1.0005]
    f = Frame.from_arrays("c", 1.0, 1, **a)
    assert np.all(np.isnan(f.positions[0, 5])) and np.all(np.isnan(f.rotations[0, 5]))
    assert np.linalg.norm(f.rotations[1, 2]) == pytest.approx(1.0)
    assert f.weights[0, 5] == 0.0 and f.weights[0, 4] == 1.0


def test_empty_frame_is_a_valid_value():
    f = Frame.empty("c", 2.0, 7)
    assert f.is_empty and f.positions.shape == (0, N_JOINTS, 3)


@pytest.mark.parametrize(
    "change, message",
    [
        (lambda a: a.update(positions=np.zeros((2, 15, 3))), "positions must have shape"),
        (lambda a: a["positions"].__setitem__((0, 0, 0), np.inf), "non-finite position"),
        (lambda a: a["position_confidence"].__setitem__((0, 0), 1.5), r"in \[0, 1\]"),
        (lambda a: a["rotations"].__setitem__((0, 0), [0, 0, 0, 2.0]), "unit quaternion"),
        (lambda a: a.update(user_ids=np.array([4, 4])), "unique"),
        (lambda a: a.update(user_ids=np.array([0.5, 1.5])), "integers"),
    ],
)
def test_bad_outside_data_is_rejected_naming_the_problem(change, message):
    a = arrays()
    change(a)
    with pytest.raises(FrameError, match=message):
        Frame.from_arrays("kinect-3", 0.0, 0, **a)


def test_sightings_stack_the_users_of_every_frame_in_order():
    a = Frame.from_arrays("a", 1.0, 1, **arrays(2))
    b = Frame.from_arrays("b", 2.0, 1, **{**arrays(3), "user_ids": np.array([7, 8, 9])})
    s = Sightings.of_frames([a, Frame.empty("c", 1.5, 1), b])
    assert s.cells == ("a", "c", "b") and s.n_views == 3 and s.n_users == 5
    assert s.view.tolist() == [0, 0, 2, 2, 2]
    assert s.user_ids.tolist() == [0, 1, 7, 8, 9]
    np.testing.assert_array_equal(s.positions[2:], b.positions)
    np.testing.assert_array_equal(s.weights[:2], a.weights)
    assert s.timestamps.tolist() == [1.0, 1.5, 2.0]


def test_sightings_of_no_frames_have_no_users_but_the_joint_axes():
    s = Sightings.of_frames([])
    assert s.n_views == 0 and s.n_users == 0
    assert s.positions.shape == (0, N_JOINTS, 3) and s.rotations.shape == (0, N_JOINTS, 4)
    assert s.view.dtype == np.int64 and s.user_ids.dtype == np.int64
