"""The rig: which cells (sensors) exist, where they are, and who walks in front of them (TOML).

=====================================  ==================================================================
key                                    meaning
=====================================  ==================================================================
``[rig]``                              required table
``rig.name``                           str, required
``rig.rate_hz``                        number > 0, default 30: merge rate and simulated frame rate, Hz
``rig.master``                         str, required: the cell whose placement is in world coordinates
``rig.seed``                           int >= 0, default 0: seeds all simulated noise
``[[cell]]``                           one table per cell, at least one
``cell.name``                          str, required, unique, ``[A-Za-z0-9_-]+``
``cell.source``                        str, default ``"simulated"``; one of :data:`CELL_SOURCES`
``cell.address``                       where a real source is: ``network`` "HOST:PORT" to listen on,
                                       ``serial`` the device path, ``openni`` the device URI (optional)
``cell.model``                         str, default ``"kinect-v1"``; a key of ``wamt.sensor.SENSOR_MODELS``
``cell.node``                          str: the ``[[node]]`` of the tree that owns the cell, default the root
``[cell.placement]``                   required table (may be empty)
``cell.placement.relative_to``         str: reference cell; default the master; the master has none (world)
``cell.placement.position``            [x, y, z] metres in the reference's frame, default [0, 0, 0]
``cell.placement.orientation``         [yaw, pitch, roll] degrees (see ``Transform``), default [0, 0, 0]
``[[person]]``                         one table per simulated person, optional
``person.name``                        str, required, unique
``person.motion``                      str, required: ``"gait"`` or a ``.bvh`` path (relative to the file)
``person.path``                        gait only, required: >= 2 floor waypoints [[x, z], ...] metres
``person.speed``                       gait only: m/s > 0, default 1.0
``person.height``                      gait only: metres in (1.0, 2.3), default 1.75
``person.origin``                      bvh only: floor [x, z] metres of the clip start, default [0, 0]
``person.heading``                     bvh only: degrees about +Y, default 0
``person.bvh_scale``                   bvh only: metres per file unit > 0, default 0.056444 (CMU)
=====================================  ==================================================================

World frame: right-handed, Y up, metres, floor at y = 0. Unknown keys, wrong types, non-finite or
out-of-range numbers and keys of the other motion kind are :class:`ConfigError` s naming the file and
the dotted key (array indices count from 0, e.g. ``cell[2].placement.relative_to``).
"""

from __future__ import annotations

import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass, replace
from importlib import resources
from pathlib import Path
from typing import Any

from .calibration import Transform, resolve_chain
from .errors import ConfigError
from .fusion_config import MergeConfig, parse_merge
from .merge import Strategy
from .sensor import SENSOR_MODELS, SensorModel, sensor_model
from .validate import (
    Key,
    any_number,
    check_unique,
    choice,
    describe,
    integer,
    number,
    read_toml,
    required,
    string,
    table,
    tables,
    vector,
    vector3,
)

__all__ = [
    "DEFAULT_RIG",
    "CELL_SOURCES",
    "CellConfig",
    "PersonConfig",
    "Rig",
    "load_rig",
    "builtin_rig",
    "builtin_rig_names",
    "resolve_rig",
]

DEFAULT_RIG = "three-side-by-side"
CELL_SOURCES: tuple[str, ...] = ("simulated", "network", "serial", "openni")

_NAME = re.compile(r"[A-Za-z0-9_-]+")
_CMU_SCALE_M = 0.056444
_GAIT_KEYS = ("path", "speed", "height")
_BVH_KEYS = ("origin", "heading", "bvh_scale")


@dataclass(frozen=True)
class CellConfig:
    """One cell: its sensor and its placement relative to a reference cell (None: the world)."""

    name: str
    source: str
    model: str
    relative_to: str | None
    position_m: tuple[float, float, float]
    orientation_deg: tuple[float, float, float]
    latency_ms: float | None = None
    drop_rate: float | None = None
    clock_offset_ms: float = 0.0
    address: str | None = None
    node: str | None = None  # the tree node owning the cell (wamt.tree checks it); None: the root

    def reference_from_cell(self) -> Transform:
        """The placement as a transform from this cell's frame to its reference's frame."""
        return Transform.from_position_orientation(self.position_m, self.orientation_deg)


@dataclass(frozen=True)
class PersonConfig:
    """One simulated person; ``motion`` is ``"gait"`` or ``"bvh"``, fields of the other kind are None."""

    name: str
    motion: str
    path_m: tuple[tuple[float, float], ...] | None
    speed_m_s: float | None
    height_m: float | None
    origin_xz_m: tuple[float, float] | None
    heading_deg: float | None
    bvh_path: Path | None
    bvh_scale_m: float | None


@dataclass(frozen=True)
class Rig:
    """A validated rig; ``source`` is the file path or ``built-in:<name>``."""

    name: str
    source: str
    rate_hz: float
    master: str
    seed: int
    cells: tuple[CellConfig, ...]
    people: tuple[PersonConfig, ...]
    merge: MergeConfig = MergeConfig()

    def world_from_cell(self) -> dict[str, Transform]:
        """world_from_cell of every cell, following the placement chains to the master."""
        links = {c.name: (c.relative_to, c.reference_from_cell()) for c in self.cells}
        return resolve_chain(links, self.master)

    def make_strategy(self, name: str | None = None) -> Strategy:
        """A new merge strategy as the rig's ``[merge]`` table says (or ``name``), its master as the
        calibration reference."""
        return self.merge.make(name, frozenset({self.master}))

    def sensor_models(self) -> dict[str, SensorModel]:
        """The sensor model behind every cell, for the merge's noise model."""
        return {c.name: sensor_model(c.model) for c in self.cells}


def load_rig(path: Path, motion_dirs: tuple[Path, ...] = ()) -> Rig:
    """Read and validate a rig file; BVH motions are looked up beside it, then in ``motion_dirs``."""
    path = Path(path)
    return _load(path, str(path), motion_dirs)


def builtin_rig_names() -> list[str]:
    """Names of the rigs shipped in the package ``wamt.rigs``."""
    files = resources.files("wamt.rigs").iterdir()
    return sorted(f.name.removesuffix(".toml") for f in files if f.name.endswith(".toml"))


def builtin_rig(name: str, motion_dirs: tuple[Path, ...] = ()) -> Rig:
    """A shipped rig by name, e.g. ``three-side-by-side``."""
    names = builtin_rig_names()
    if name not in names:
        raise ConfigError(f"unknown built-in rig {name!r}; expected one of {', '.join(names)}")
    with resources.as_file(resources.files("wamt.rigs") / f"{name}.toml") as path:
        return _load(path, f"built-in:{name}", motion_dirs)


def resolve_rig(arg: str | None, motion_dirs: tuple[Path, ...] = ()) -> Rig:
    """None: the default rig; an existing path: that file; otherwise a built-in rig's name."""
    if arg is None:
        return builtin_rig(DEFAULT_RIG, motion_dirs)
    if Path(arg).exists():
        return load_rig(Path(arg), motion_dirs)
    names = builtin_rig_names()
    if arg in names:
        return builtin_rig(arg, motion_dirs)
    raise ConfigError(
        f"rig {arg!r}: no such file and no built-in rig of that name; expected a path to a rig "
        f"TOML file or one of the built-in rigs: {', '.join(names)}"
    )


def _load(path: Path, source: str, motion_dirs: tuple[Path, ...]) -> Rig:
    return _parse_rig(read_toml(path, source), Key(source, ""), (path.parent, *motion_dirs))


def _parse_rig(raw: dict[str, Any], root: Key, motion_dirs: tuple[Path, ...]) -> Rig:
    # [[node]] tables describe the node tree (wamt.tree reads them); [scenario] and [[room]] describe
    # an evaluation scenario (wamt.scenario reads them).
    top = table(raw, root, ("rig", "cell", "person", "merge", "node", "scenario", "room"))
    rig_key = root / "rig"
    rig_keys = ("name", "rate_hz", "master", "seed")
    rig = table(required(top, "rig", rig_key, "a [rig] table"), rig_key, rig_keys)
    name = string(required(rig, "name", rig_key / "name", "a string"), rig_key / "name")
    rate_hz = number(rig.get("rate_hz", 30.0), rig_key / "rate_hz", "a number > 0", lambda x: x > 0)
    seed = integer(rig.get("seed", 0), rig_key / "seed", "an integer >= 0", lambda x: x >= 0)
    master = string(required(rig, "master", rig_key / "master", "the name of a cell"), rig_key / "master")
    raw_cells = tables(top.get("cell"), root / "cell", minimum=1)
    cells = tuple(_parse_cell(c, (root / "cell").at(i)) for i, c in enumerate(raw_cells))
    names = [c.name for c in cells]
    check_unique(names, root / "cell", "cell")
    if master not in names:
        raise (rig_key / "master").error(f"unknown cell {master!r}; expected one of {', '.join(names)}")
    cells = tuple(_with_reference(c, (root / "cell").at(i), master, names) for i, c in enumerate(cells))
    raw_people = tables(top.get("person", []), root / "person", minimum=0)
    people = tuple(
        _parse_person(p, (root / "person").at(i), motion_dirs) for i, p in enumerate(raw_people)
    )
    check_unique([p.name for p in people], root / "person", "person")
    merge = parse_merge(top.get("merge", {}), root / "merge")
    result = Rig(name, root.file, rate_hz, master, seed, cells, people, merge)
    try:
        result.world_from_cell()
    except ConfigError as err:
        raise (root / "cell.placement.relative_to").error(str(err)) from err
    return result


def _parse_cell(raw: Any, key: Key) -> CellConfig:
    cell = table(
        raw, key, ("name", "source", "model", "placement", "latency_ms", "drop_rate", "clock_offset_ms",
                   "node", "address")
    )
    name = string(required(cell, "name", key / "name", "a string"), key / "name")
    if not _NAME.fullmatch(name):
        raise (key / "name").error(f"invalid name {name!r}; expected letters, digits, '_' or '-' only")
    place_key = key / "placement"
    placement = table(
        required(cell, "placement", place_key, "a [cell.placement] table"),
        place_key,
        ("relative_to", "position", "orientation"),
    )
    reference = placement.get("relative_to")
    return CellConfig(
        name=name,
        source=choice(cell.get("source", "simulated"), key / "source", "cell source", CELL_SOURCES),
        model=choice(cell.get("model", "kinect-v1"), key / "model", "sensor model", tuple(SENSOR_MODELS)),
        relative_to=None if reference is None else string(reference, place_key / "relative_to"),
        position_m=vector3(placement.get("position", [0.0, 0.0, 0.0]), place_key / "position",
                            "[x, y, z] in metres"),
        orientation_deg=vector3(placement.get("orientation", [0.0, 0.0, 0.0]), place_key / "orientation",
                                 "[yaw, pitch, roll] in degrees"),
        latency_ms=_optional_number(cell, "latency_ms", key, "a latency in ms >= 0", lambda x: x >= 0),
        drop_rate=_optional_number(cell, "drop_rate", key, "a share in [0, 1)", lambda x: 0 <= x < 1),
        clock_offset_ms=number(cell.get("clock_offset_ms", 0.0), key / "clock_offset_ms",
                               "a clock offset in ms", any_number),
        address=_address(cell, key),
        node=None if "node" not in cell else string(cell["node"], key / "node"),
    )


def _optional_number(
    table_: Mapping[str, Any], name: str, key: Key, expect: str, ok: Callable[[float], bool]
) -> float | None:
    return None if name not in table_ else number(table_[name], key / name, expect, ok)



def _address(cell: Mapping[str, Any], key: Key) -> str | None:
    source = cell.get("source", "simulated")
    address = cell.get("address")
    if address is not None:
        address = string(address, key / "address")
    if source in ("network", "serial") and not address:
        expect = '"HOST:PORT" to listen on' if source == "network" else "the serial device's path"
        raise (key / "address").error(f"missing for a {source} cell; expected {expect}")
    if source == "network":
        host, _, port = str(address).rpartition(":")
        if not host or not port.isdigit() or not 0 < int(port) < 65536:
            raise (key / "address").error(f"expected HOST:PORT with a port in 1..65535, got {address!r}")
    return address

def _with_reference(cell: CellConfig, key: Key, master: str, names: list[str]) -> CellConfig:
    """Check the cell's reference and fill in the default (the master) for non-master cells."""
    ref_key = key / "placement" / "relative_to"
    if cell.name == master:
        if cell.relative_to is not None:
            raise ref_key.error(f"the master cell {master!r} is placed in the world; expected no relative_to")
        return cell
    if cell.relative_to is None:
        return replace(cell, relative_to=master)
    if cell.relative_to not in names:
        raise ref_key.error(f"unknown cell {cell.relative_to!r}; expected one of {', '.join(names)}")
    return cell


def _parse_person(raw: Any, key: Key, motion_dirs: tuple[Path, ...]) -> PersonConfig:
    person = table(raw, key, ("name", "motion", *_GAIT_KEYS, *_BVH_KEYS))
    name = string(required(person, "name", key / "name", "a string"), key / "name")
    if not name:
        raise (key / "name").error("expected a non-empty string")
    expect_motion = '"gait" or a path to a .bvh file'
    motion = string(required(person, "motion", key / "motion", expect_motion), key / "motion")
    if motion == "gait":
        _forbid(person, key, _BVH_KEYS, "gait", _GAIT_KEYS)
        return _gait_person(name, person, key)
    if not motion.lower().endswith(".bvh"):
        raise (key / "motion").error(f"unknown motion {motion!r}; expected {expect_motion}")
    _forbid(person, key, _GAIT_KEYS, "bvh", _BVH_KEYS)
    found = [d / motion for d in motion_dirs if (d / motion).is_file()]
    if not found:
        where = ", ".join(str(d) for d in motion_dirs)
        raise (key / "motion").error(
            f"BVH file {motion!r} not found in {where}; expected an existing .bvh file "
            "(give more folders to search with --motion-dir)"
        )
    return _bvh_person(name, found[0], person, key)


def _gait_person(name: str, person: Mapping[str, Any], key: Key) -> PersonConfig:
    path = _waypoints(required(person, "path", key / "path", "waypoints [[x, z], ...]"), key / "path")
    speed = number(person.get("speed", 1.0), key / "speed", "a speed in m/s > 0", lambda x: x > 0)
    height = number(
        person.get("height", 1.75), key / "height", "a height in metres in (1.0, 2.3)",
        lambda x: 1.0 < x < 2.3,
    )
    return PersonConfig(
        name=name, motion="gait", path_m=path, speed_m_s=speed, height_m=height,
        origin_xz_m=None, heading_deg=None, bvh_path=None, bvh_scale_m=None,
    )


def _bvh_person(name: str, bvh_path: Path, person: Mapping[str, Any], key: Key) -> PersonConfig:
    origin = vector(person.get("origin", [0.0, 0.0]), key / "origin", 2, "[x, z] in metres")
    heading = number(person.get("heading", 0.0), key / "heading", "a finite angle in degrees", any_number)
    scale = number(
        person.get("bvh_scale", _CMU_SCALE_M), key / "bvh_scale", "metres per file unit > 0", lambda x: x > 0
    )
    return PersonConfig(
        name=name, motion="bvh", path_m=None, speed_m_s=None, height_m=None,
        origin_xz_m=(origin[0], origin[1]), heading_deg=heading, bvh_path=bvh_path, bvh_scale_m=scale,
    )


def _forbid(
    person: Mapping[str, Any], key: Key, names: tuple[str, ...], kind: str, own: tuple[str, ...]
) -> None:
    for name in names:
        if name in person:
            allowed = ", ".join(("name", "motion", *own))
            raise (key / name).error(f"does not apply to {kind} motion; expected only {allowed}")


def _waypoints(value: Any, key: Key) -> tuple[tuple[float, float], ...]:
    if not isinstance(value, list) or len(value) < 2:
        expect = "an array of >= 2 waypoints [[x, z], ...] in metres"
        raise key.error(f"expected {expect}, got {describe(value)}")
    points = tuple(vector(p, key.at(i), 2, "[x, z] in metres") for i, p in enumerate(value))
    for i in range(1, len(points)):
        if points[i] == points[i - 1]:
            raise key.at(i).error(f"repeats waypoint {i - 1}; expected consecutive waypoints to differ")
    return tuple((x, z) for x, z in points)
