from __future__ import annotations

import numpy as np
import pytest

from wamt import quaternion as quat
from wamt.calibration import Transform, compose, resolve_chain, transform_frame
from wamt.errors import ConfigError
from wamt.joints import N_JOINTS
from wamt.pose import Frame


def _random_transform(rng: np.random.Generator) -> Transform:
    return Transform(quat.normalize(rng.normal(size=4)), rng.uniform(-5.0, 5.0, size=3))


def _assert_same(a: Transform, b: Transform) -> None:
    # q and -q are the same rotation.
    gap = min(np.linalg.norm(a.rotation - b.rotation), np.linalg.norm(a.rotation + b.rotation))
    assert gap < 1e-9
    np.testing.assert_allclose(a.translation, b.translation, atol=1e-12)


def test_identity_changes_nothing() -> None:
    points = np.array([[1.0, 2.0, 3.0], [-4.0, 0.5, 9.0]])
    np.testing.assert_array_equal(Transform.identity().apply_points(points), points)


def test_yaw_90_turns_view_from_plus_z_to_plus_x() -> None:
    sensor = Transform.from_position_orientation([1.0, 2.0, 3.0], [90.0, 0.0, 0.0])
    np.testing.assert_allclose(sensor.apply_points([0.0, 0.0, 1.0]), [2.0, 2.0, 3.0], atol=1e-12)
    # The sensor's +X (its left) now points to world -Z.
    np.testing.assert_allclose(sensor.apply_points([1.0, 0.0, 0.0]), [1.0, 2.0, 2.0], atol=1e-12)


def test_positive_pitch_looks_down() -> None:
    sensor = Transform.from_position_orientation([0.0, 0.0, 0.0], [0.0, 10.0, 0.0])
    view = sensor.apply_points([0.0, 0.0, 1.0])
    np.testing.assert_allclose(view, [0.0, -np.sin(np.radians(10.0)), np.cos(np.radians(10.0))], atol=1e-12)


def test_pitch_turns_about_the_yawed_x_axis() -> None:
    # Yaw 90 then pitch 90 about the turned +X: the view direction ends straight down.
    sensor = Transform.from_position_orientation([0.0, 0.0, 0.0], [90.0, 90.0, 0.0])
    np.testing.assert_allclose(sensor.apply_points([0.0, 0.0, 1.0]), [0.0, -1.0, 0.0], atol=1e-12)
    # Roll turns about the view direction: roll 90 sends the sensor's +X to +Y.
    rolled = Transform.from_position_orientation([0.0, 0.0, 0.0], [0.0, 0.0, 90.0])
    np.testing.assert_allclose(rolled.apply_points([1.0, 0.0, 0.0]), [0.0, 1.0, 0.0], atol=1e-12)


def test_compose_applies_b_then_a() -> None:
    rng = np.random.default_rng(3)
    a, b = _random_transform(rng), _random_transform(rng)
    points = rng.normal(size=(5, 7, 3))
    np.testing.assert_allclose(compose(a, b).apply_points(points), a.apply_points(b.apply_points(points)))


def test_compose_is_associative_and_inverse_round_trips() -> None:
    rng = np.random.default_rng(4)
    for _ in range(20):
        a, b, c = (_random_transform(rng) for _ in range(3))
        _assert_same(compose(compose(a, b), c), compose(a, compose(b, c)))
        _assert_same(compose(a, a.inverse()), Transform.identity())
        _assert_same(compose(a.inverse(), a), Transform.identity())
        _assert_same(a.inverse().inverse(), a)
        _assert_same(compose(a, b).inverse(), compose(b.inverse(), a.inverse()))


def test_inverse_maps_points_back() -> None:
    t = Transform.from_position_orientation([0.5, 1.0, -2.0], [30.0, 10.0, 5.0])
    points = np.array([[0.0, 0.0, 0.0], [1.0, -1.0, 3.0]])
    np.testing.assert_allclose(t.inverse().apply_points(t.apply_points(points)), points, atol=1e-12)
    np.testing.assert_allclose(t.inverse().apply_points(t.translation), [0.0, 0.0, 0.0], atol=1e-12)


def test_apply_rotations_turns_orientations_like_points() -> None:
    rng = np.random.default_rng(5)
    t = _random_transform(rng)
    q = quat.normalize(rng.normal(size=(4, 3, 4)))
    v = rng.normal(size=3)
    # A child orientation maps a body vector to child coordinates; in the parent it is R * that.
    expected = quat.rotate(t.rotation, quat.rotate(q, v))
    np.testing.assert_allclose(quat.rotate(t.apply_rotations(q), v), expected, atol=1e-12)


def test_transform_rejects_bad_arrays_and_is_read_only() -> None:
    with pytest.raises(ValueError, match="unit quaternion"):
        Transform(np.array([0.0, 0.0, 0.0, 2.0]), np.zeros(3))
    with pytest.raises(ValueError, match=r"\(3,\)"):
        Transform(quat.IDENTITY, np.zeros(2))
    with pytest.raises(ValueError, match="finite"):
        Transform(quat.IDENTITY, np.array([0.0, np.nan, 0.0]))
    t = Transform.identity()
    with pytest.raises(ValueError):
        t.translation[0] = 1.0


def _frame_with_gaps() -> Frame:
    rng = np.random.default_rng(6)
    confidence = np.ones((2, N_JOINTS))
    confidence[0, 3] = 0.0
    confidence[1, 10:12] = 0.0
    return Frame.from_arrays(
        cell="left",
        timestamp=12.5,
        sequence=7,
        user_ids=np.array([4, 9]),
        positions=rng.normal(size=(2, N_JOINTS, 3)),
        rotations=quat.normalize(rng.normal(size=(2, N_JOINTS, 4))),
        position_confidence=confidence,
    )


def test_transform_frame_moves_every_joint_and_keeps_nan() -> None:
    frame = _frame_with_gaps()
    before = frame.positions.copy()
    world_from_cell = Transform.from_position_orientation([2.2, 1.0, 0.0], [90.0, 3.0, 0.0])
    out = transform_frame(frame, world_from_cell)

    tracked = frame.position_confidence > 0
    np.testing.assert_allclose(out.positions[tracked], world_from_cell.apply_points(frame.positions[tracked]))
    np.testing.assert_allclose(
        out.rotations[tracked], quat.multiply(world_from_cell.rotation, frame.rotations[tracked])
    )
    assert np.all(np.isnan(out.positions[~tracked]))
    assert np.all(np.isnan(out.rotations[~tracked]))
    assert np.all(np.isfinite(out.positions[tracked]))
    np.testing.assert_allclose(np.linalg.norm(out.rotations[tracked], axis=-1), 1.0)

    assert (out.cell, out.timestamp, out.sequence) == ("left", 12.5, 7)
    np.testing.assert_array_equal(out.user_ids, frame.user_ids)
    np.testing.assert_array_equal(out.position_confidence, frame.position_confidence)
    np.testing.assert_array_equal(out.rotation_confidence, frame.rotation_confidence)
    np.testing.assert_array_equal(out.weights, frame.weights)
    np.testing.assert_array_equal(frame.positions, before)


def test_transform_frame_of_empty_frame_is_empty() -> None:
    out = transform_frame(Frame.empty("c", 1.0, 2), Transform.identity())
    assert out.is_empty and out.positions.shape == (0, N_JOINTS, 3)


def _shift(x: float) -> Transform:
    return Transform.from_position_orientation([x, 0.0, 0.0], [90.0, 0.0, 0.0])


def test_chain_of_length_three_concatenates_in_any_order() -> None:
    world_from_m = Transform.from_position_orientation([0.0, 1.0, 0.0], [0.0, 3.0, 0.0])
    links = {
        "c": ("b", _shift(3.0)),
        "m": (None, world_from_m),
        "b": ("a", _shift(2.0)),
        "a": ("m", _shift(1.0)),
    }
    world = resolve_chain(links, "m")
    assert list(world) == ["c", "m", "b", "a"]
    _assert_same(world["m"], world_from_m)
    _assert_same(world["a"], compose(world_from_m, _shift(1.0)))
    expected_c = compose(compose(compose(world_from_m, _shift(1.0)), _shift(2.0)), _shift(3.0))
    _assert_same(world["c"], expected_c)


def test_single_master_is_its_own_world_placement() -> None:
    t = Transform.from_position_orientation([1.0, 2.0, 3.0], [10.0, 0.0, 0.0])
    _assert_same(resolve_chain({"m": (None, t)}, "m")["m"], t)


def test_cycle_names_its_cells() -> None:
    links = {"m": (None, Transform.identity()), "a": ("b", _shift(1.0)), "b": ("c", _shift(1.0)),
             "c": ("a", _shift(1.0))}
    with pytest.raises(ConfigError, match="cycle") as info:
        resolve_chain(links, "m")
    assert "a -> b -> c -> a" in str(info.value)


def test_self_reference_is_a_cycle() -> None:
    with pytest.raises(ConfigError, match="cycle: a -> a"):
        resolve_chain({"m": (None, Transform.identity()), "a": ("a", _shift(1.0))}, "m")


def test_unknown_reference_names_it_and_the_known_cells() -> None:
    links = {"m": (None, Transform.identity()), "a": ("ghost", _shift(1.0))}
    with pytest.raises(ConfigError) as info:
        resolve_chain(links, "m")
    message = str(info.value)
    assert "'ghost'" in message and "'a'" in message and "known cells are: m, a" in message


def test_master_with_a_reference_is_an_error() -> None:
    links = {"m": ("a", Transform.identity()), "a": ("m", _shift(1.0))}
    with pytest.raises(ConfigError, match="master 'm' is placed relative to 'a'"):
        resolve_chain(links, "m")


def test_cell_without_path_to_master_is_an_error() -> None:
    links = {"m": (None, Transform.identity()), "a": (None, _shift(1.0))}
    with pytest.raises(ConfigError, match="'a' has no reference and is not the master 'm'"):
        resolve_chain(links, "m")


def test_unknown_master_is_an_error() -> None:
    with pytest.raises(ConfigError, match="master 'x' is not a cell; cells are: m"):
        resolve_chain({"m": (None, Transform.identity())}, "x")
