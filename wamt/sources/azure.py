"""Azure Kinect Body Tracking output, in the JSON layout of the SDK's offline processor sample, as cells.

The document: ``{"frames": [{"timestamp_usec": T, "bodies": [{"body_id": N, "joint_positions": [[x, y,
z] x 32], "joint_orientations": [[w, x, y, z] x 32], "confidence_level": [0..3 x 32]}, ...]}, ...]}``.
The sample's other keys (``camera_calibration``, ``joint_names``, ``bone_list``, ``frame_id``, ...) say
nothing a pose needs and are ignored; a frame's ``num_bodies``, where present, must match its bodies.
Positions are millimetres in the depth camera's frame (+X right, +Y down, +Z forward), which is half a
turn about +Z from a cell's frame (+X left, +Y up); positions and orientations are turned accordingly.
"""

from __future__ import annotations

import json
import re
import statistics
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..calibration import Transform
from ..errors import ConfigError, FrameError, SourceError
from ..joint_maps import AZURE_KINECT
from ..pose import Frame
from ..validate import Key, integer, number, required, vector
from ..wire import MAX_USER_ID
from . import Imported, source_frame

__all__ = ["AZURE_DEFAULT_RATE_HZ", "read_azure", "import_azure"]

#: The Azure Kinect's default frame rate, used for files with fewer than two frames to measure it by.
AZURE_DEFAULT_RATE_HZ = 30.0
_N_JOINTS = len(AZURE_KINECT.source_names)
_CELL_FROM_DEPTH = Transform(np.array([0.0, 0.0, 1.0, 0.0]), np.zeros(3))
#: k4abt_joint_confidence_level_t NONE, LOW (occluded, predicted), MEDIUM (seen), HIGH (never used).
_CONFIDENCE = np.array([0.0, 0.5, 1.0, 1.0])
_UNIT_TOLERANCE = 1e-3
_NOT_A_NAME = re.compile(r"[^A-Za-z0-9_-]")


def _reject_constant(name: str) -> None:
    raise ValueError(f"{name} is not a JSON number")


def _kind(value: Any) -> str:
    """The JSON name of a parsed value's type, for error messages."""
    names = {dict: "an object", list: "a list", str: "a string", bool: "a boolean", type(None): "null"}
    return names.get(type(value), "a number")


def _object(value: Any, key: Key) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise key.error(f"expected an object, got {_kind(value)}")
    return value


def _list(value: Any, key: Key, length: int | None = None) -> list[Any]:
    if not isinstance(value, list):
        raise key.error(f"expected a list, got {_kind(value)}")
    if length is not None and len(value) != length:
        raise key.error(f"expected {length} entries (one per joint), got {len(value)}")
    return value


def _plain_rows(value: Any, width: int) -> bool:
    """Whether ``value`` is 32 lists of ``width`` numbers (not booleans, not strings)."""
    return isinstance(value, list) and len(value) == _N_JOINTS and all(
        isinstance(row, list) and len(row) == width and all(type(v) in (int, float) for v in row)
        for row in value
    )


def _joint_rows(value: Any, key: Key, width: int, expect: str) -> np.ndarray:
    """(32, width) float64 from 32 lists of ``width`` finite numbers."""
    if _plain_rows(value, width):
        try:
            rows = np.array(value, dtype=np.float64)
        except OverflowError:  # an integer beyond a float's range; named below
            rows = np.full(1, np.nan)
        if np.isfinite(rows).all():
            return rows
    # Checked element by element only to name what is wrong.
    for j, row in enumerate(_list(value, key, _N_JOINTS)):
        vector(row, key.at(j), width, f"{expect} for {AZURE_KINECT.source_names[j]}")
    raise key.error(f"expected {_N_JOINTS} lists of {width} numbers")


def _levels(value: Any, key: Key) -> np.ndarray:
    """(32,) int confidence levels 0..3."""
    if isinstance(value, list) and len(value) == _N_JOINTS and all(type(v) is int and 0 <= v <= 3 for v in value):
        return np.array(value, dtype=np.intp)
    for j, level in enumerate(_list(value, key, _N_JOINTS)):
        integer(level, key.at(j), "a confidence level 0..3 (NONE, LOW, MEDIUM, HIGH)", lambda x: 0 <= x <= 3)
    raise key.error("expected confidence levels 0..3")


def _body(raw: Any, key: Key) -> tuple[int, np.ndarray, np.ndarray, np.ndarray]:
    """One body: id, positions (32, 3) mm, orientations (32, 4) x, y, z, w and confidence (32,)."""
    body = _object(raw, key)
    body_id = integer(required(body, "body_id", key / "body_id", "an integer"), key / "body_id",
                      f"an integer 0..{MAX_USER_ID}", lambda x: 0 <= x <= MAX_USER_ID)
    positions = _joint_rows(required(body, "joint_positions", key / "joint_positions", "32 positions"),
                            key / "joint_positions", 3, "[x, y, z] in millimetres")
    wxyz = _joint_rows(required(body, "joint_orientations", key / "joint_orientations", "32 orientations"),
                       key / "joint_orientations", 4, "[w, x, y, z]")
    levels = _levels(required(body, "confidence_level", key / "confidence_level", "32 confidence levels"),
                     key / "confidence_level")
    norm = np.linalg.norm(wxyz, axis=-1)
    bad = (levels > 0) & (np.abs(norm - 1.0) > _UNIT_TOLERANCE)
    if bad.any():
        j = int(np.argmax(bad))
        raise (key / "joint_orientations").at(j).error(
            f"orientation of {AZURE_KINECT.source_names[j]} has norm {norm[j]:.6f}; expected a unit quaternion"
        )
    return body_id, positions, wxyz[:, [1, 2, 3, 0]], _CONFIDENCE[levels]


def _frame(raw: Any, key: Key, cell: str, sequence: int) -> Frame:
    frame = _object(raw, key)
    usec = number(required(frame, "timestamp_usec", key / "timestamp_usec", "microseconds"),
                  key / "timestamp_usec", "device time in microseconds >= 0", lambda x: x >= 0)
    raw_bodies = _list(required(frame, "bodies", key / "bodies", "a list of bodies"), key / "bodies")
    if "num_bodies" in frame:
        integer(frame["num_bodies"], key / "num_bodies", f"the number of bodies listed, {len(raw_bodies)}",
                lambda n: n == len(raw_bodies))
    bodies = [_body(b, (key / "bodies").at(i)) for i, b in enumerate(raw_bodies)]
    ids = [b[0] for b in bodies]
    if len(set(ids)) != len(ids):
        raise (key / "bodies").error(f"body ids {ids} repeat; expected one body per id")
    shape = (len(bodies), _N_JOINTS)
    positions = np.array([b[1] for b in bodies]).reshape(shape + (3,))
    rotations = np.array([b[2] for b in bodies]).reshape(shape + (4,))
    confidence = np.array([b[3] for b in bodies]).reshape(shape)
    return source_frame(AZURE_KINECT, cell, usec / 1e6, sequence, np.array(ids, dtype=np.int64),
                        _CELL_FROM_DEPTH.apply_points(positions / 1000.0),
                        _CELL_FROM_DEPTH.apply_rotations(rotations), confidence)


def _frames(doc: Any, key: Key, cell: str) -> tuple[Frame, ...]:
    if not isinstance(doc, dict):
        raise FrameError(f'{key.file}: expected a JSON object with a "frames" list, got {_kind(doc)}')
    raw_frames = _list(required(doc, "frames", key / "frames", "a list of frames"), key / "frames")
    frames = tuple(_frame(f, (key / "frames").at(k), cell, k) for k, f in enumerate(raw_frames))
    for k in range(1, len(frames)):
        if frames[k].timestamp <= frames[k - 1].timestamp:
            raise (key / "frames").at(k).error("timestamp_usec is not after the previous frame's")
    return frames


def read_azure(path: Path, cell: str) -> tuple[Frame, ...]:
    """Every frame of one offline processor JSON file as frames of ``cell``; FrameError names the field
    (``frames[3].bodies[0].joint_positions[7]``) or, for broken JSON, the line and column."""
    path = Path(path)
    try:
        text = path.read_bytes().decode("utf-8")
    except OSError as err:
        raise SourceError(f"{path}: cannot read: {err.strerror or err}") from err
    except UnicodeDecodeError as err:
        raise FrameError(f"{path}: not UTF-8 JSON ({err.reason} at byte {err.start})") from err
    try:
        doc = json.loads(text, parse_constant=_reject_constant)
    except json.JSONDecodeError as err:
        raise FrameError(f"{path}: line {err.lineno} column {err.colno}: not JSON ({err.msg})") from err
    except ValueError as err:
        raise FrameError(f"{path}: not standard JSON ({err})") from err
    try:
        return _frames(doc, Key(str(path), ""), cell)
    except ConfigError as err:
        # The checks of wamt.validate word their errors for configuration; these are pose data.
        raise FrameError(str(err)) from err


def _rate_hz(frames: Sequence[tuple[Frame, ...]]) -> float:
    intervals = [b.timestamp - a.timestamp for f in frames for a, b in zip(f, f[1:])]
    return 1.0 / statistics.median(intervals) if intervals else AZURE_DEFAULT_RATE_HZ


def import_azure(paths: Sequence[Path]) -> Imported:
    """One cell per file (per device), named after the file (its stem, other characters than letters,
    digits, ``_`` and ``-`` replaced by ``-``); the rate is the median frame interval's."""
    if not paths:
        raise SourceError("no Azure Kinect JSON files given")
    cells: dict[str, Path] = {}
    for path in map(Path, paths):
        cell = _NOT_A_NAME.sub("-", path.stem) or "azure"
        if cell in cells:
            raise SourceError(f"{path} and {cells[cell]} would both become cell {cell!r}; rename one")
        cells[cell] = path
    frames = {cell: read_azure(path, cell) for cell, path in cells.items()}
    return Imported("azure-kinect", _rate_hz(list(frames.values())), frames)
