"""Quaternion algebra against scipy's independent implementation."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from wamt import quaternion as q

R1 = Rotation.random(50, random_state=1)
R2 = Rotation.random(50, random_state=2)


def same_rotation(a, b):
    return np.allclose(np.abs(np.sum(a * b, axis=-1)), 1.0, atol=1e-12)


def test_product_matches_composition():
    assert same_rotation(q.multiply(R1.as_quat(), R2.as_quat()), (R1 * R2).as_quat())


def test_rotate_matrix_and_back():
    v = np.random.default_rng(0).normal(size=(50, 3))
    np.testing.assert_allclose(q.rotate(R1.as_quat(), v), R1.apply(v), atol=1e-12)
    np.testing.assert_allclose(q.to_matrix(R1.as_quat()), R1.as_matrix(), atol=1e-12)
    assert same_rotation(q.from_matrix(R1.as_matrix()), R1.as_quat())


def test_slerp_matches_scipy_and_takes_the_short_arc():
    for i in range(5):
        ref = Slerp([0, 1], Rotation.from_quat([R1.as_quat()[i], R2.as_quat()[i]]))(0.3).as_quat()
        assert same_rotation(q.slerp(R1.as_quat()[i], -R2.as_quat()[i], 0.3), ref)


def test_slerp_of_equal_rotations_is_stable():
    a = R1.as_quat()[0]
    np.testing.assert_allclose(q.slerp(a, a, 0.5), a, atol=1e-12)


def test_yaw_pitch_roll_is_intrinsic_y_x_z():
    ypr = np.array([30.0, -15.0, 5.0])
    assert same_rotation(q.from_yaw_pitch_roll(ypr), Rotation.from_euler("YXZ", ypr, degrees=True).as_quat())
