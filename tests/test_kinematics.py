"""Forward kinematics against chains computed by hand."""

from __future__ import annotations

import numpy as np
import pytest

from wamt import quaternion as quat
from wamt.errors import ConfigError
from wamt.joints import PARENTS, REST_OFFSETS_M, joint_index
from wamt.kinematics import forward_kinematics, topological_order

X = np.array([1.0, 0.0, 0.0])
Y = np.array([0.0, 1.0, 0.0])
Z = np.array([0.0, 0.0, 1.0])


def test_quarter_turn_about_y_moves_a_child_from_plus_x_to_minus_z():
    parents = np.array([-1, 0])
    offsets = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    local = np.stack([quat.from_axis_angle(Y, np.pi / 2), quat.IDENTITY])
    pos, rot = forward_kinematics(parents, offsets, local, np.zeros(3))
    np.testing.assert_allclose(pos[1], [0.0, 0.0, -1.0], atol=1e-12)
    np.testing.assert_allclose(rot[1], local[0], atol=1e-12)


def test_rotations_compose_down_a_three_joint_chain():
    # Root turns +90 deg about Z (+X -> +Y); the middle joint turns +90 deg about its own Z again.
    parents = np.array([-1, 0, 1])
    offsets = np.array([[0.5, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0]])
    quarter = quat.from_axis_angle(Z, np.pi / 2)
    local = np.stack([quarter, quarter, quat.IDENTITY])
    pos, rot = forward_kinematics(parents, offsets, local, np.array([1.0, 1.0, 1.0]))
    np.testing.assert_allclose(pos[0], [1.5, 1.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(pos[1], [1.5, 2.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(pos[2], [-0.5, 2.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(quat.angle_between(rot[2], quat.from_axis_angle(Z, np.pi)), 0.0, atol=1e-7)


def test_children_may_come_before_their_parents_in_the_arrays():
    parents = np.array([2, -1, 1])
    offsets = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    local = np.tile(quat.IDENTITY, (3, 1))
    pos, _ = forward_kinematics(parents, offsets, local, np.zeros(3))
    np.testing.assert_allclose(pos[0], [1.0, 1.0, 0.0])


def test_leading_axes_are_vectorised_frame_by_frame():
    rng = np.random.default_rng(3)
    local = quat.normalize(rng.normal(size=(4, 5, len(PARENTS), 4)))
    root = rng.normal(size=(4, 5, 3))
    pos, rot = forward_kinematics(PARENTS, REST_OFFSETS_M, local, root)
    assert pos.shape == (4, 5, len(PARENTS), 3) and rot.shape == (4, 5, len(PARENTS), 4)
    one_pos, one_rot = forward_kinematics(PARENTS, REST_OFFSETS_M, local[2, 3], root[2, 3])
    np.testing.assert_allclose(pos[2, 3], one_pos, atol=1e-12)
    np.testing.assert_allclose(rot[2, 3], one_rot, atol=1e-12)


def test_bone_lengths_equal_offsets_whatever_the_rotations():
    rng = np.random.default_rng(4)
    local = quat.normalize(rng.normal(size=(10, len(PARENTS), 4)))
    pos, _ = forward_kinematics(PARENTS, REST_OFFSETS_M, local, np.zeros((10, 3)))
    child = np.flatnonzero(PARENTS >= 0)
    lengths = np.linalg.norm(pos[:, child] - pos[:, PARENTS[child]], axis=-1)
    rest = np.linalg.norm(REST_OFFSETS_M[child], axis=-1)
    np.testing.assert_allclose(lengths, np.broadcast_to(rest, lengths.shape))


def test_identity_rotations_give_the_rest_pose_with_the_left_hand_towards_plus_x():
    identity = np.tile(quat.IDENTITY, (len(PARENTS), 1))
    pos, _ = forward_kinematics(PARENTS, REST_OFFSETS_M, identity, np.zeros(3))
    assert pos[joint_index("left_hand"), 0] > 0.5
    assert pos[joint_index("right_hand"), 0] < -0.5
    assert pos[joint_index("head"), 1] > pos[joint_index("waist"), 1] > pos[joint_index("left_foot"), 1]
    assert pos[joint_index("left_foot"), 2] > pos[joint_index("left_ankle"), 2]


def test_per_frame_offsets_translate_joints():
    parents = np.array([-1, 0])
    offsets = np.array([[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]], [[0.0, 0.0, 0.0], [2.0, 0.0, 0.0]]])
    pos, _ = forward_kinematics(parents, offsets, np.tile(quat.IDENTITY, (2, 2, 1)), np.zeros((2, 3)))
    np.testing.assert_allclose(pos[:, 1, 0], [1.0, 2.0])


def test_topological_order_puts_parents_first():
    order = topological_order(PARENTS)
    seen = set()
    for j in order:
        assert PARENTS[j] < 0 or PARENTS[j] in seen
        seen.add(j)
    assert sorted(order) == list(range(len(PARENTS)))


@pytest.mark.parametrize(
    ("parents", "message"),
    [([-1, 2, 1], "cycle"), ([-1, 5], "parent 5"), ([-1, 1], "parent 1"), ([[-1, 0]], "1-D")],
)
def test_invalid_parent_arrays_are_rejected(parents, message):
    with pytest.raises(ConfigError, match=message):
        topological_order(np.array(parents))


def test_mismatched_shapes_are_rejected():
    with pytest.raises(ConfigError, match="local rotations"):
        forward_kinematics(np.array([-1, 0]), np.zeros((2, 3)), np.zeros((3, 4)), np.zeros(3))
