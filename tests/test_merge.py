"""The paper's merge on cases computed by hand from its description."""

from __future__ import annotations

import numpy as np
import pytest

from wamt import quaternion
from wamt.benchmark import AGREEMENT_TOLERANCE, max_difference, reference_paper
from wamt.merge import Views, merge_paper, strategy

X = np.array([1.0, 0.0, 0.0])
Y = np.array([0.0, 1.0, 0.0])


def views(x, conf, weights=None, rot=None, rot_conf=None):
    """One person, one joint: x (views,) positions along X, conf (views,)."""
    x = np.asarray(x, dtype=float)
    n = x.size
    conf = np.asarray(conf, dtype=float)
    pos = np.zeros((1, n, 1, 3))
    pos[0, :, 0, 0] = x
    rotations = np.tile(quaternion.IDENTITY, (1, n, 1, 1)) if rot is None else np.asarray(rot)[None, :, None]
    w = np.ones(n) if weights is None else np.asarray(weights, dtype=float)
    rc = conf if rot_conf is None else np.asarray(rot_conf, dtype=float)
    return Views.of_poses(pos, rotations, conf[None, :, None], rc[None, :, None], w[None, :, None])


def test_single_value_of_highest_confidence_is_returned_unchanged():
    m = merge_paper(views([0.3, 9.0], [1.0, 0.5]))
    assert m.positions[0, 0, 0] == 0.3
    assert m.position_confidence[0, 0] == 1.0
    assert m.weights[0, 0] == 1.0


def test_lower_confidence_values_are_ignored_even_when_many():
    m = merge_paper(views([1.0, 5.0, 6.0, 7.0], [0.5, 1.0, 0.5, 0.5], weights=[4, 1, 4, 4]))
    assert m.positions[0, 0, 0] == 5.0
    assert m.weights[0, 0] == 1.0


def test_equal_weights_blend_to_the_midpoint_and_weights_add():
    m = merge_paper(views([0.0, 1.0], [1.0, 1.0]))
    assert m.positions[0, 0, 0] == pytest.approx(0.5)
    assert m.weights[0, 0] == 2.0


def test_blend_moves_towards_new_value_by_weight_ratio():
    # running result 0 with weight 1, new value 1 with weight 2: 0 + (1 - 0) * 2 / 3
    m = merge_paper(views([0.0, 1.0], [1.0, 1.0], weights=[1.0, 2.0]))
    assert m.positions[0, 0, 0] == pytest.approx(2.0 / 3.0)
    assert m.weights[0, 0] == 3.0


def test_three_values_one_by_one_give_the_mean():
    # 0 -> lerp(0, 3, 1/2) = 1.5 -> lerp(1.5, 6, 1/3) = 3
    m = merge_paper(views([0.0, 3.0, 6.0], [0.5, 0.5, 0.5]))
    assert m.positions[0, 0, 0] == pytest.approx(3.0)
    assert m.position_confidence[0, 0] == 0.5
    assert m.weights[0, 0] == 3.0


def test_rotations_are_slerped_by_weight_ratio():
    a = quaternion.IDENTITY
    b = quaternion.from_axis_angle(Y, np.pi / 2)
    m = merge_paper(views([0.0, 0.0], [1.0, 1.0], rot=[a, b]))
    expected = quaternion.from_axis_angle(Y, np.pi / 4)
    np.testing.assert_allclose(m.rotations[0, 0], expected, atol=1e-12)


def test_three_rotations_are_slerped_in_sequence():
    qs = [quaternion.from_axis_angle(Y, np.radians(d)) for d in (0.0, 60.0, 90.0)]
    m = merge_paper(views([0, 0, 0], [1, 1, 1], weights=[1, 1, 2], rot=qs))
    # slerp(0, 60, 1/2) = 30 deg; slerp(30, 90, 2/4) = 60 deg
    expected = quaternion.from_axis_angle(Y, np.radians(60.0))
    # Components, not angle_between: arccos of a dot one ulp below 1 is already 1.5e-8 rad.
    np.testing.assert_allclose(m.rotations[0, 0], expected, atol=1e-12)


def test_rotation_uses_its_own_confidence():
    qs = [quaternion.IDENTITY, quaternion.from_axis_angle(Y, 1.0)]
    m = merge_paper(views([0.0, 2.0], [1.0, 1.0], rot=qs, rot_conf=[0.5, 1.0]))
    assert quaternion.angle_between(m.rotations[0, 0], qs[1]) < 1e-12
    assert m.positions[0, 0, 0] == pytest.approx(1.0)
    assert m.rotation_confidence[0, 0] == 1.0


def test_joint_nobody_tracks_is_nan_with_zero_confidence_and_weight():
    v = views([np.nan, np.nan], [0.0, 0.0])
    m = merge_paper(v)
    assert np.all(np.isnan(m.positions)) and np.all(np.isnan(m.rotations))
    assert m.position_confidence[0, 0] == 0.0 and m.weights[0, 0] == 0.0


def test_people_and_joints_are_merged_independently():
    rng = np.random.default_rng(3)
    n_people, n_views, n_joints = 3, 4, 24
    pos = rng.normal(size=(n_people, n_views, n_joints, 3))
    rot = quaternion.normalize(rng.normal(size=(n_people, n_views, n_joints, 4)))
    conf = rng.choice([0.0, 0.5, 1.0], size=(n_people, n_views, n_joints))
    w = rng.integers(1, 4, size=(n_people, n_views, n_joints)).astype(float)
    pos[conf == 0] = np.nan
    rot[conf == 0] = np.nan
    whole = merge_paper(Views.of_poses(pos, rot, conf, conf, w))
    for p in range(n_people):
        for j in (0, 7, 23):
            one = merge_paper(Views.of_poses(pos[p:p + 1, :, j:j + 1], rot[p:p + 1, :, j:j + 1],
                                    conf[p:p + 1, :, j:j + 1], conf[p:p + 1, :, j:j + 1],
                                    w[p:p + 1, :, j:j + 1]))
            np.testing.assert_array_equal(whole.positions[p, j], one.positions[0, 0])
            np.testing.assert_array_equal(whole.weights[p, j], one.weights[0, 0])
    best = conf.max(axis=1)
    keep = conf == best[:, None]
    expected = np.where(best > 0, np.sum(np.where(keep, w, 0.0), axis=1), 0.0)
    np.testing.assert_array_equal(whole.weights, expected)


def merged_as_the_reference(v):
    """merge_paper of v, checked against the per-joint reference."""
    m = merge_paper(v)
    assert max_difference(m, reference_paper(v)) < AGREEMENT_TOLERANCE
    return m


def poses(rng, pconf, rconf, weights):
    """Views with those confidences and weights, random values, NaN where unseen."""
    pos = rng.normal(size=(*pconf.shape, 3))
    rot = quaternion.normalize(rng.normal(size=(*pconf.shape, 4)))
    pos[pconf == 0] = np.nan
    rot[rconf == 0] = np.nan
    return Views.of_poses(pos, rot, pconf, rconf, weights)


def random_poses(rng, people, n_views, joints):
    """Ties, unseen views, weights of 0 to 2 and rotations on both sides of the sphere."""
    shape = (people, n_views, joints)
    return poses(rng, rng.choice([0.0, 0.5, 1.0], size=shape), rng.choice([0.0, 0.5, 1.0], size=shape),
                 rng.integers(0, 3, size=shape).astype(float))


def test_person_seen_by_one_view_only_gets_that_views_pose():
    rng = np.random.default_rng(5)
    conf = rng.choice([0.0, 0.5, 1.0], size=(2, 5, 3))
    conf[1] = 0.0
    conf[1, 3] = 1.0
    v = poses(rng, conf, conf.copy(), conf.copy())
    m = merged_as_the_reference(v)
    np.testing.assert_array_equal(m.positions[1], v.positions[1, 3])
    np.testing.assert_array_equal(m.rotations[1], v.rotations[1, 3])
    np.testing.assert_array_equal(m.weights[1], 1.0)


def test_first_kept_rotation_keeps_its_sign_after_views_not_kept():
    # The view before it is not kept, and its value has no positive component.
    q = np.array([0.5, 0.5, 0.5, 0.5])
    m = merged_as_the_reference(views([0.0, 0.0], [0.5, 1.0], rot=[-q, q]))
    np.testing.assert_array_equal(m.rotations[0, 0], q)


def test_joint_kept_in_no_view_is_nan_with_zero_confidence_among_tracked_joints():
    rng = np.random.default_rng(6)
    conf = np.ones((2, 3, 4))
    conf[1, :, 2] = 0.0
    m = merged_as_the_reference(poses(rng, conf, conf.copy(), rng.integers(0, 3, size=conf.shape).astype(float)))
    assert np.all(np.isnan(m.positions[1, 2])) and np.all(np.isnan(m.rotations[1, 2]))
    assert m.position_confidence[1, 2] == 0.0 and m.rotation_confidence[1, 2] == 0.0
    assert m.weights[1, 2] == 0.0
    tracked = conf.max(axis=1) > 0
    assert not np.any(np.isnan(m.positions[tracked])) and not np.any(np.isnan(m.rotations[tracked]))


def test_kept_values_that_weigh_nothing_leave_the_first_one_standing():
    # The first view is not kept; the first kept one is the second.
    qs = [quaternion.from_axis_angle(Y, a) for a in (0.1, 0.3, 1.0, -2.0)]
    m = merged_as_the_reference(views([0.0, 1.0, 2.0, 3.0], [0.5, 1.0, 1.0, 1.0], weights=[1.0, 0.0, 0.0, 0.0],
                                      rot=qs))
    assert m.positions[0, 0, 0] == 1.0
    np.testing.assert_array_equal(m.rotations[0, 0], qs[1])
    assert m.position_confidence[0, 0] == 1.0 and m.weights[0, 0] == 0.0


def test_a_weighted_value_after_weightless_ones_replaces_them_on_the_first_ones_side():
    # Rotation kept where the position is not, so it weighs nothing; the last one carries weight 2.
    a = quaternion.from_axis_angle(Y, 0.3)
    b = -quaternion.from_axis_angle(Y, 1.0)
    m = merged_as_the_reference(views([1.0, 2.0, 3.0], [1.0, 0.5, 1.0], weights=[0.0, 0.0, 2.0],
                                      rot=[a, a, b], rot_conf=[1.0, 1.0, 1.0]))
    assert m.positions[0, 0, 0] == pytest.approx(3.0)
    np.testing.assert_allclose(m.rotations[0, 0], -b, atol=1e-15)


def test_opposite_signs_of_one_rotation_blend_to_it_with_the_first_ones_sign():
    q = quaternion.from_axis_angle(Y, 0.7)
    m = merged_as_the_reference(views([0.0, 0.0, 0.0], [1.0, 1.0, 1.0], weights=[1.0, 2.0, 3.0], rot=[-q, q, -q]))
    np.testing.assert_allclose(m.rotations[0, 0], -q, atol=1e-15)


def test_rotations_blend_along_the_shorter_arc():
    a = quaternion.IDENTITY
    b = -quaternion.from_axis_angle(Y, np.pi / 2)
    m = merged_as_the_reference(views([0.0, 0.0], [1.0, 1.0], rot=[a, b]))
    np.testing.assert_allclose(m.rotations[0, 0], quaternion.from_axis_angle(Y, np.pi / 4), atol=1e-12)


def test_rotations_half_a_turn_apart_blend_to_a_quarter_turn():
    # Orthogonal quaternions: the dot is exactly 0 and b is not negated.
    m = merged_as_the_reference(views([0.0, 0.0], [1.0, 1.0], rot=[quaternion.IDENTITY, [1.0, 0.0, 0.0, 0.0]]))
    np.testing.assert_allclose(m.rotations[0, 0], quaternion.from_axis_angle(X, np.pi / 2), atol=1e-12)


@pytest.mark.parametrize("n_views", [1, 2, 17, 40])
def test_any_number_of_views_agrees_with_the_reference(n_views):
    merged_as_the_reference(random_poses(np.random.default_rng(n_views), people=3, n_views=n_views, joints=24))


def test_unknown_strategy_names_the_known_ones():
    with pytest.raises(KeyError, match="paper"):
        strategy("magic")
