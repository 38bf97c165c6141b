"""Evaluation scenarios: a rig with its people plus how long to run, calibration error and rooms (TOML).

A scenario file is a rig file (see :mod:`wamt.rig`) with two more kinds of table:

=================================  ===============================================================
key                                meaning
=================================  ===============================================================
``[scenario]``                     required table
``scenario.duration``              seconds > 0, required: how long the scenario runs
``scenario.description``           str, default "": one line saying what the scenario tests
``scenario.calibration_error``     [metres, degrees] >= 0, default [0, 0]: standard deviation of the
                                   random rigid error between each non-master cell's configured and
                                   true placement
``[[room]]``                       optional, for the report's map: ``name``, ``min`` and ``max``, the
                                   [x, z] floor corners of an axis-aligned rectangle in metres
=================================  ===============================================================
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

from .errors import ConfigError
from .rig import Rig, load_rig
from .validate import Key, number, read_toml, required, string, table, tables, vector

__all__ = ["Room", "Scenario", "load_scenario", "builtin_scenario_names"]

_FOLDER = "scenarios"


@dataclass(frozen=True)
class Room:
    """An axis-aligned floor rectangle, (x, z) metres."""

    name: str
    min_xz_m: tuple[float, float]
    max_xz_m: tuple[float, float]


@dataclass(frozen=True)
class Scenario:
    """A rig run for ``duration_s`` with sensors really off their calibration by ``calibration_error``."""

    rig: Rig
    duration_s: float
    description: str
    calibration_error: tuple[float, float]
    rooms: tuple[Room, ...]

    @property
    def name(self) -> str:
        return self.rig.name


def builtin_scenario_names() -> list[str]:
    """Names of the scenarios shipped in ``wamt.rigs/scenarios``."""
    folder = resources.files("wamt.rigs") / _FOLDER
    return sorted(f.name.removesuffix(".toml") for f in folder.iterdir() if f.name.endswith(".toml"))


def load_scenario(arg: str, motion_dirs: tuple[Path, ...] = ()) -> Scenario:
    """A scenario from a file path or by built-in name; BVH motions are found beside it or in motion_dirs."""
    if Path(arg).is_file():
        return _load(Path(arg), str(arg), motion_dirs)
    names = builtin_scenario_names()
    if arg not in names:
        raise ConfigError(
            f"scenario {arg!r}: no such file and no built-in scenario of that name; expected a path to a "
            f"scenario TOML file or one of: {', '.join(names)}"
        )
    with resources.as_file(resources.files("wamt.rigs") / _FOLDER / f"{arg}.toml") as path:
        return _load(path, f"built-in:{arg}", motion_dirs)


def _load(path: Path, source: str, motion_dirs: tuple[Path, ...]) -> Scenario:
    rig = load_rig(path, motion_dirs)
    raw = read_toml(path, source)
    root = Key(source, "")
    key = root / "scenario"
    section = table(required(raw, "scenario", key, "a [scenario] table"), key,
                    ("duration", "description", "calibration_error"))
    duration = number(required(section, "duration", key / "duration", "seconds > 0"), key / "duration",
                      "seconds > 0", lambda x: x > 0)
    description = string(section.get("description", ""), key / "description")
    error = vector(section.get("calibration_error", [0.0, 0.0]), key / "calibration_error", 2,
                   "[metres, degrees] >= 0")
    if min(error) < 0:
        raise (key / "calibration_error").error(f"expected [metres, degrees] >= 0, got {list(error)}")
    rooms = tuple(_room(r, (root / "room").at(i)) for i, r in enumerate(tables(raw.get("room", []),
                                                                              root / "room", minimum=0)))
    return Scenario(rig, duration, description, (error[0], error[1]), rooms)


def _room(raw: Any, key: Key) -> Room:
    room = table(raw, key, ("name", "min", "max"))
    name = string(required(room, "name", key / "name", "a string"), key / "name")
    low = vector(required(room, "min", key / "min", "[x, z]"), key / "min", 2, "[x, z] in metres")
    high = vector(required(room, "max", key / "max", "[x, z]"), key / "max", 2, "[x, z] in metres")
    if not (low[0] < high[0] and low[1] < high[1]):
        raise key.error(f"expected min {list(low)} to be below max {list(high)} in x and z")
    return Room(name, (low[0], low[1]), (high[0], high[1]))
