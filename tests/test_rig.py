from __future__ import annotations

from importlib import resources
from pathlib import Path

import numpy as np
import pytest

from wamt import quaternion as quat
from wamt.calibration import Transform
from wamt.errors import ConfigError
from wamt.rig import Rig, builtin_rig, builtin_rig_names, load_rig, resolve_rig
from wamt.sensor import SensorModel, sensor_model

BASE = """\
[rig]
name = "test"
rate_hz = 25.0
master = "a"
seed = 0

[[cell]]
name = "a"
model = "kinect-v1"
[cell.placement]
position = [0.0, 1.0, 0.0]
orientation = [0.0, 3.0, 0.0]

[[cell]]
name = "b"
model = "kinect-v2"
[cell.placement]
relative_to = "a"
position = [2.0, 0.0, 0.0]

[[cell]]
name = "c"
[cell.placement]
relative_to = "b"
position = [2.5, 0.0, 0.0]

[[person]]
name = "p"
motion = "gait"
path = [[-1.0, 2.5], [1.0, 2.5]]
speed = 1.0
height = 1.75
"""

MINIMAL = """\
[rig]
name = "minimal"
master = "m"

[[cell]]
name = "m"
[cell.placement]

[[cell]]
name = "n"
[cell.placement]
"""


def _write(tmp_path: Path, text: str, name: str = "rig.toml") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def _variant(old: str, new: str) -> str:
    assert BASE.count(old) == 1, f"test fixture: {old!r} must occur once in BASE"
    return BASE.replace(old, new)


def _torso_height_m(height_m: float) -> float:
    # Waist 0.98 m plus 0.20 m to the torso joint for a 1.75 m person (wamt.joints rest pose).
    return 1.18 * height_m / 1.75


def _sees(world_from_cell: Transform, model: SensorModel, points_m: np.ndarray) -> np.ndarray:
    """(n,) bool: inside the sensor's pinhole field of view and depth range."""
    x, y, z = np.moveaxis(world_from_cell.inverse().apply_points(points_m), -1, 0)
    in_range = (z >= model.range_min_m) & (z <= model.range_max_m)
    in_h = np.degrees(np.abs(np.arctan2(x, z))) <= model.fov_h_deg / 2
    in_v = np.degrees(np.abs(np.arctan2(y, z))) <= model.fov_v_deg / 2
    return in_range & in_h & in_v


def _sample_path(path_m: tuple[tuple[float, float], ...], step_m: float = 0.01) -> np.ndarray:
    """(n, 2) floor points (x, z) every step_m along a polyline."""
    pieces = []
    for a, b in zip(np.array(path_m[:-1]), np.array(path_m[1:])):
        n = max(2, int(np.ceil(np.linalg.norm(b - a) / step_m)) + 1)
        pieces.append(a + np.linspace(0.0, 1.0, n)[:, None] * (b - a))
    return np.concatenate(pieces)


def test_builtin_rig_names() -> None:
    names = builtin_rig_names()
    assert {"three-side-by-side", "two-rooms"} <= set(names) and names == sorted(names)


@pytest.mark.parametrize("name", ["three-side-by-side", "two-rooms"])
def test_builtin_loads_by_name_and_by_path(name: str) -> None:
    by_name = builtin_rig(name)
    assert by_name.name == name and by_name.source == f"built-in:{name}"
    assert resolve_rig(name) == by_name
    with resources.as_file(resources.files("wamt.rigs") / f"{name}.toml") as path:
        by_path = load_rig(path)
        assert resolve_rig(str(path)).cells == by_path.cells
    assert by_path.source == str(path)
    assert (by_path.cells, by_path.people, by_path.master) == (by_name.cells, by_name.people, by_name.master)


def test_default_rig_is_three_side_by_side() -> None:
    rig = resolve_rig(None)
    assert rig.name == "three-side-by-side" and rig.master == "center" and rig.rate_hz == 30.0
    assert [c.model for c in rig.cells] == ["kinect-v1"] * 3
    (walker,) = rig.people
    assert walker.motion == "gait" and walker.speed_m_s == 1.0
    assert walker.path_m == ((-3.5, 2.8), (3.5, 2.8))


def test_three_side_by_side_sensors_on_a_line() -> None:
    world = builtin_rig("three-side-by-side").world_from_cell()
    xs = sorted(t.translation[0] for t in world.values())
    assert all(2.0 <= b - a <= 2.3 for a, b in zip(xs, xs[1:]))
    for t in world.values():
        np.testing.assert_allclose(t.translation[1:], [1.0, 0.0], atol=1e-9)
        view = quat.rotate(t.rotation, [0.0, 0.0, 1.0])
        assert view[2] > 0.99


def test_two_rooms_is_orthogonal_with_a_chain_of_two() -> None:
    rig = builtin_rig("two-rooms")
    cells = {c.name: c for c in rig.cells}
    room_b = cells["b-west"]
    assert room_b.relative_to is not None and room_b.relative_to != rig.master
    assert cells[room_b.relative_to].relative_to == rig.master
    world = rig.world_from_cell()
    views = {name: quat.rotate(t.rotation, [0.0, 0.0, 1.0]) for name, t in world.items()}
    assert views["a-south"][2] > 0.99 and views["a-west"][0] > 0.99 and views["b-west"][0] > 0.99
    np.testing.assert_allclose(world["a-west"].translation, [-2.5, 1.0, 4.0], atol=1e-3)
    np.testing.assert_allclose(world["b-west"].translation, [-2.5, 1.0, 6.0], atol=1e-3)
    # Level: the sensors' +X axes stay horizontal (no roll).
    for t in world.values():
        assert abs(quat.rotate(t.rotation, [1.0, 0.0, 0.0])[1]) < 1e-4


@pytest.mark.parametrize("name", ["three-side-by-side", "two-rooms"])
def test_shipped_sensors_look_down_slightly(name: str) -> None:
    for t in builtin_rig(name).world_from_cell().values():
        view = quat.rotate(t.rotation, [0.0, 0.0, 1.0])
        down_deg = np.degrees(np.arcsin(-view[1]))
        assert 1.0 <= down_deg <= 10.0


@pytest.mark.parametrize("name", ["three-side-by-side", "two-rooms"])
def test_walking_path_torso_always_in_some_view(name: str) -> None:
    rig = builtin_rig(name)
    world = rig.world_from_cell()
    for person in rig.people:
        assert person.path_m is not None and person.height_m is not None
        floor = _sample_path(person.path_m)
        height = np.full(len(floor), _torso_height_m(person.height_m))
        torso = np.stack([floor[:, 0], height, floor[:, 1]], -1)
        seen = np.zeros(len(torso), dtype=bool)
        for cell in rig.cells:
            seen |= _sees(world[cell.name], sensor_model(cell.model), torso)
        assert seen.all(), f"{name}: torso unseen at {floor[~seen][:3].tolist()}"


def test_three_side_by_side_views_overlap_a_little_at_the_walking_line() -> None:
    rig = builtin_rig("three-side-by-side")
    world = rig.world_from_cell()
    xs = np.linspace(-3.5, 3.5, 701)
    torso = np.stack([xs, np.full_like(xs, _torso_height_m(1.75)), np.full_like(xs, 2.8)], -1)
    counts = sum(_sees(world[c.name], sensor_model(c.model), torso).astype(int) for c in rig.cells)
    assert counts.min() >= 1 and counts.max() == 2
    assert 0.0 < np.mean(counts == 2) < 0.4


@pytest.mark.parametrize("depth_m", [2.5, 2.8, 3.0])
def test_three_side_by_side_sees_the_whole_person(depth_m: float) -> None:
    rig = builtin_rig("three-side-by-side")
    model = sensor_model("kinect-v1")
    for cell, t in rig.world_from_cell().items():
        ys = np.linspace(0.0, 1.75, 36)
        body = np.stack([np.full_like(ys, t.translation[0]), ys, np.full_like(ys, depth_m)], -1)
        assert _sees(t, model, body).all(), cell


def test_load_base_with_chain(tmp_path: Path) -> None:
    rig = load_rig(_write(tmp_path, BASE))
    assert isinstance(rig, Rig) and rig.rate_hz == 25.0 and rig.seed == 0
    assert [(c.name, c.relative_to) for c in rig.cells] == [("a", None), ("b", "a"), ("c", "b")]
    world = rig.world_from_cell()
    np.testing.assert_allclose(world["c"].translation, [4.5, 1.0, 0.0], atol=1e-12)
    assert isinstance(rig.seed, int) and isinstance(rig.rate_hz, float)


def test_defaults(tmp_path: Path) -> None:
    rig = load_rig(_write(tmp_path, MINIMAL))
    assert (rig.rate_hz, rig.seed, rig.people) == (30.0, 0, ())
    m, n = rig.cells
    assert (m.source, m.model, m.relative_to) == ("simulated", "kinect-v1", None)
    assert n.relative_to == "m"
    assert m.position_m == (0.0, 0.0, 0.0) and n.orientation_deg == (0.0, 0.0, 0.0)


def test_gait_defaults_and_integer_numbers(tmp_path: Path) -> None:
    text = MINIMAL.replace('name = "minimal"', 'name = "minimal"\nrate_hz = 60') + (
        '[[person]]\nname = "w"\nmotion = "gait"\npath = [[0, 1], [2, 1]]\n'
    )
    rig = load_rig(_write(tmp_path, text))
    (w,) = rig.people
    assert rig.rate_hz == 60.0 and w.path_m == ((0.0, 1.0), (2.0, 1.0))
    assert (w.speed_m_s, w.height_m, w.bvh_path, w.origin_xz_m) == (1.0, 1.75, None, None)


def test_bvh_person_relative_to_config_folder(tmp_path: Path) -> None:
    (tmp_path / "clips").mkdir()
    (tmp_path / "clips" / "walk.bvh").write_text("HIERARCHY\n", encoding="utf-8")
    text = MINIMAL + '[[person]]\nname = "d"\nmotion = "clips/walk.bvh"\nheading = 90\n'
    (d,) = load_rig(_write(tmp_path, text)).people
    assert d.motion == "bvh" and d.bvh_path == tmp_path / "clips" / "walk.bvh"
    assert (d.origin_xz_m, d.heading_deg, d.bvh_scale_m) == ((0.0, 0.0), 90.0, 0.056444)
    assert (d.path_m, d.speed_m_s, d.height_m) == (None, None, None)


def _bvh_base(tmp_path: Path) -> str:
    (tmp_path / "walk.bvh").write_text("HIERARCHY\n", encoding="utf-8")
    return _variant('motion = "gait"\npath = [[-1.0, 2.5], [1.0, 2.5]]\nspeed = 1.0\nheight = 1.75\n',
                    'motion = "walk.bvh"\n')


ERRORS = [
    ('model = "kinect-v2"', 'model = "kinect3"',
     ["cell[1].model", "unknown sensor model 'kinect3'", "expected one of kinect-v1, kinect-v2"]),
    ('position = [2.0, 0.0, 0.0]', 'rotation = [2.0, 0.0, 0.0]',
     ["cell[1].placement.rotation", "unknown key", "relative_to, position, orientation"]),
    ('[rig]', 'cameras = 3\n[rig]', ["cameras: unknown key", "rig, cell, person"]),
    ('seed = 0', 'seed = 0\nspeed = 2', ["rig.speed: unknown key", "name, rate_hz, master, seed"]),
    ('name = "a"\nmodel', 'name = "a"\nfov = 3\nmodel', ["cell[0].fov", "name, source, model, placement"]),
    ('height = 1.75', 'height = 1.75\nheading = 3.0', ["person[0].heading", "does not apply to gait"]),
    ('rate_hz = 25.0', 'rate_hz = "fast"', ["rig.rate_hz", "expected a number > 0", "'fast' (string)"]),
    ('rate_hz = 25.0', 'rate_hz = true', ["rig.rate_hz", "a number > 0", "got true (boolean)"]),
    ('rate_hz = 25.0', 'rate_hz = 0.0', ["rig.rate_hz", "expected a number > 0, got 0.0"]),
    ('rate_hz = 25.0', 'rate_hz = nan', ["rig.rate_hz", "expected a number > 0, got nan"]),
    ('seed = 0', 'seed = 1.5', ["rig.seed", "an integer >= 0", "(float)"]),
    ('seed = 0', 'seed = -1', ["rig.seed", "an integer >= 0"]),
    ('name = "test"', 'name = 7', ["rig.name", "expected a string", "7 (integer)"]),
    ('name = "test"\n', '', ["rig.name", "missing required key"]),
    ('position = [2.5, 0.0, 0.0]', 'position = [2.5, 0.0]',
     ["cell[2].placement.position", "3 numbers [x, y, z]"]),
    ('position = [2.5, 0.0, 0.0]', 'position = [2.5, inf, 0.0]', ["cell[2].placement.position[1]", "finite"]),
    ('orientation = [0.0, 3.0, 0.0]', 'orientation = [0.0, "3", 0.0]',
     ["cell[0].placement.orientation[1]", "degrees", "'3' (string)"]),
    ('orientation = [0.0, 3.0, 0.0]', 'orientation = 3.0', ["cell[0].placement.orientation", "3 numbers"]),
    ('height = 1.75', 'height = 2.5', ["person[0].height", "in (1.0, 2.3)", "got 2.5"]),
    ('height = 1.75', 'height = 1.0', ["person[0].height", "in (1.0, 2.3)"]),
    ('speed = 1.0', 'speed = -1.0', ["person[0].speed", "m/s > 0"]),
    ('path = [[-1.0, 2.5], [1.0, 2.5]]', 'path = [[-1.0, 2.5]]', ["person[0].path", ">= 2 waypoints"]),
    ('path = [[-1.0, 2.5], [1.0, 2.5]]', 'path = [[-1.0, 2.5], [1.0, 2.5, 0.0]]',
     ["person[0].path[1]", "expected 2 numbers [x, z] in metres"]),
    ('path = [[-1.0, 2.5], [1.0, 2.5]]', 'path = [[-1.0, 2.5], [-1.0, 2.5]]',
     ["person[0].path[1]", "repeats waypoint 0"]),
    ('path = [[-1.0, 2.5], [1.0, 2.5]]\n', '', ["person[0].path", "missing required key"]),
    ('motion = "gait"', 'motion = "run"', ["person[0].motion", "unknown motion 'run'", '"gait" or a path']),
    ('master = "a"', 'master = "z"', ["rig.master", "unknown cell 'z'", "expected one of a, b, c"]),
    ('position = [0.0, 1.0, 0.0]', 'relative_to = "b"\nposition = [0.0, 1.0, 0.0]',
     ["cell[0].placement.relative_to", "master cell 'a' is placed in the world"]),
    ('relative_to = "b"', 'relative_to = "nowhere"',
     ["cell[2].placement.relative_to", "unknown cell 'nowhere'", "expected one of a, b, c"]),
    ('relative_to = "a"', 'relative_to = "c"', ["relative_to", "cycle", "b -> c -> b"]),
    ('relative_to = "b"', 'relative_to = 3', ["cell[2].placement.relative_to", "expected a string"]),
    ('name = "c"', 'name = "b"', ["cell[2].name", "duplicate cell name 'b'", "cell[1]"]),
    ('name = "c"', 'name = "my cell"', ["cell[2].name", "invalid name 'my cell'"]),
    ('name = "p"', 'name = ""', ["person[0].name", "expected a non-empty string"]),
    ('name = "a"\nmodel = "kinect-v1"', 'name = "a"\nsource = "kinect"',
     ["cell[0].source", "unknown cell source 'kinect'", "expected one of simulated, network, serial, openni"]),
    ('name = "a"\nmodel = "kinect-v1"', 'name = "a"\nsource = "network"',
     ["cell[0].address", "missing for a network cell", "HOST:PORT"]),
    ('name = "a"\nmodel = "kinect-v1"', 'name = "a"\nsource = "network"\naddress = "localhost"',
     ["cell[0].address", "expected HOST:PORT"]),
    ('name = "a"\nmodel = "kinect-v1"', 'name = "a"\nsource = "serial"',
     ["cell[0].address", "missing for a serial cell"]),
    ('[cell.placement]\nposition = [0.0, 1.0, 0.0]\norientation = [0.0, 3.0, 0.0]\n', '',
     ["cell[0].placement", "missing required key"]),
    ('seed = 0', 'seed = 0\n[rig.extra]', ["rig.extra: unknown key"]),
    ('seed = 0', 'seed = = 0', ["invalid TOML", "line 5"]),
]


@pytest.mark.parametrize(("old", "new", "fragments"), ERRORS, ids=[e[2][0] + "|" + e[1] for e in ERRORS])
def test_config_errors_name_file_key_and_expectation(
    tmp_path: Path, old: str, new: str, fragments: list[str]
) -> None:
    _assert_error(_write(tmp_path, _variant(old, new), "broken-rig.toml"), fragments)


def _assert_error(path: Path, fragments: list[str]) -> None:
    with pytest.raises(ConfigError) as info:
        load_rig(path)
    message = str(info.value)
    assert message.startswith(f"{path}: ")
    for fragment in fragments:
        assert fragment in message, message


@pytest.mark.parametrize(
    ("extra", "fragments"),
    [
        ("path = [[0.0, 1.0], [1.0, 1.0]]\n", ["person[0].path", "does not apply to bvh", "origin, heading"]),
        ("speed = 1.0\n", ["person[0].speed", "does not apply to bvh"]),
        ("bvh_scale = 0.0\n", ["person[0].bvh_scale", "metres per file unit > 0"]),
        ("origin = [1.0]\n", ["person[0].origin", "2 numbers [x, z]"]),
        ('heading = "north"\n', ["person[0].heading", "'north' (string)"]),
    ],
)
def test_bvh_person_errors(tmp_path: Path, extra: str, fragments: list[str]) -> None:
    _assert_error(_write(tmp_path, _bvh_base(tmp_path) + extra), fragments)


def test_missing_bvh_names_the_file_and_where_it_was_looked_for(tmp_path: Path) -> None:
    text = _bvh_base(tmp_path).replace('"walk.bvh"', '"clips/missing.bvh"')
    expected = ["person[0].motion", "'clips/missing.bvh' not found", str(tmp_path), "--motion-dir"]
    _assert_error(_write(tmp_path, text), expected)


def test_bvh_is_found_in_the_motion_folders(tmp_path: Path) -> None:
    motions = tmp_path / "motions"
    motions.mkdir()
    text = _bvh_base(tmp_path)
    (tmp_path / "walk.bvh").rename(motions / "walk.bvh")
    (person,) = load_rig(_write(tmp_path, text), motion_dirs=(motions,)).people
    assert person.bvh_path == motions / "walk.bvh"


def test_valid_bvh_base_loads(tmp_path: Path) -> None:
    (person,) = load_rig(_write(tmp_path, _bvh_base(tmp_path))).people
    assert person.motion == "bvh" and person.bvh_path == tmp_path / "walk.bvh"


def test_duplicate_person(tmp_path: Path) -> None:
    text = BASE + '\n[[person]]\nname = "p"\nmotion = "gait"\npath = [[0.0, 1.0], [1.0, 1.0]]\n'
    _assert_error(_write(tmp_path, text), ["person[1].name", "duplicate person name 'p'"])


def test_cell_must_be_an_array_of_tables(tmp_path: Path) -> None:
    text = '[rig]\nname = "x"\nmaster = "m"\n[cell]\nname = "m"\n'
    _assert_error(_write(tmp_path, text), ["cell: expected an array of tables [[cell]]", "(table)"])


def test_rig_needs_a_cell(tmp_path: Path) -> None:
    path = _write(tmp_path, '[rig]\nname = "x"\nmaster = "m"\n')
    _assert_error(path, ["cell: expected at least 1 [[cell]]"])


def test_rig_table_is_required(tmp_path: Path) -> None:
    _assert_error(_write(tmp_path, 'x = 1\n'), ["x: unknown key"])
    _assert_error(_write(tmp_path, '[[cell]]\nname = "m"\n'), ["rig: missing required key", "[rig] table"])


def test_missing_file_names_the_path(tmp_path: Path) -> None:
    path = tmp_path / "nope.toml"
    with pytest.raises(ConfigError, match="nope.toml: cannot read file"):
        load_rig(path)


def test_non_utf8_file(tmp_path: Path) -> None:
    path = tmp_path / "latin.toml"
    path.write_bytes(b'[rig]\nname = "caf\xe9"\n')
    with pytest.raises(ConfigError, match="latin.toml: not UTF-8"):
        load_rig(path)


def test_resolve_rig_prefers_an_existing_path(tmp_path: Path) -> None:
    path = _write(tmp_path, BASE, "mine.toml")
    assert resolve_rig(str(path)).name == "test"


def test_resolve_rig_unknown_lists_both_options() -> None:
    with pytest.raises(ConfigError) as info:
        resolve_rig("no-such-rig")
    message = str(info.value)
    assert "'no-such-rig'" in message and "path to a rig TOML file" in message
    assert "three-side-by-side, two-rooms" in message


def test_builtin_rig_unknown_lists_names() -> None:
    with pytest.raises(ConfigError, match="unknown built-in rig 'x'; expected one of .*three-side-by-side"):
        builtin_rig("x")


def test_integer_beyond_float_range_is_not_finite(tmp_path: Path) -> None:
    huge = _variant("speed = 1.0", f"speed = {10**400}")
    _assert_error(_write(tmp_path, huge), ["person[0].speed", "a speed in m/s > 0", "got 1000"])
    _assert_error(_write(tmp_path, _variant("speed = 1.0", "speed = 1e400")), ["person[0].speed", "got inf"])
