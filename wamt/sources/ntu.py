"""NTU RGB+D ``.skeleton`` files (Kinect v2; three cameras film each performance at once) as cells.

A file is whitespace-separated text: line 1 the frame count; per frame a body count; per body a line of
10 fields (bodyID, clippedEdges, hand confidences and states, isRestricted, leanX, leanY,
trackingState), the joint count (25), then one line per joint: ``x y z depthX depthY colorX colorY
orientationW orientationX orientationY orientationZ trackingState``. Positions are metres in the Kinect
v2 camera frame, which is already a cell's frame (right-handed, Y up, +Z into the scene). Files are
named ``SsssCcccPpppRrrrAaaa.skeleton``; those differing only in ``Cccc`` are the cameras of one
performance and become the cells of one recording, named after their camera (``C001``).
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import FrameError, SourceError
from ..joint_maps import KINECT_V2
from ..pose import Frame
from . import Imported, source_frame

__all__ = ["NTU_RATE_HZ", "read_ntu", "import_ntu"]

#: Kinect v2 delivers skeletons at 30 Hz; frame k of a file is at k / 30 s.
NTU_RATE_HZ = 30.0
# Setup, camera, then performer, replication and action.
_FILE_NAME = re.compile(r"(S\d{3})(C\d{3})(P\d{3}R\d{3}A\d{3})\.skeleton")
_INTEGER = re.compile(r"\d+", re.ASCII)
_N_JOINTS = len(KINECT_V2.source_names)
_BODY_FIELDS = 10
_JOINT_FIELDS = 12
#: Kinect v2 tracks at most 6 bodies at once.
_MAX_BODIES = 6
# Joint line columns: orientation as x, y, z, w (the file has w first), and the tracking state,
# 0 not tracked, 1 inferred, 2 tracked, whose confidence is 0, 0.5, 1.
_XYZW = [8, 9, 10, 7]
_STATE = 11
_CONFIDENCE = np.array([0.0, 0.5, 1.0])
# Kinect v2 gives leaf joints (head, hand tips, thumbs, feet) the zero quaternion: no orientation.
_NO_ORIENTATION_BELOW = 0.5
_UNIT_TOLERANCE = 1e-3


@dataclass
class _Lines:
    """The lines of one file and a cursor; errors name the file and the 1-based line."""

    path: Path
    lines: list[str]
    at: int = 0

    def error(self, line: int, problem: str) -> FrameError:
        return FrameError(f"{self.path}: line {line}: {problem}")

    def fields(self, what: str) -> list[str]:
        if self.at >= len(self.lines):
            raise FrameError(f"{self.path}: truncated: the file ends after line {len(self.lines)}; "
                             f"expected {what}")
        self.at += 1
        return self.lines[self.at - 1].split()

    def count(self, what: str, high: int | None = None) -> int:
        fields = self.fields(what)
        if len(fields) != 1 or not _INTEGER.fullmatch(fields[0]) or (high is not None and int(fields[0]) > high):
            expect = "an integer >= 0" if high is None else f"an integer 0..{high}"
            raise self.error(self.at, f"expected {what} ({expect}), got {' '.join(fields)!r}")
        return int(fields[0])

    def numbers(self, rows: int, width: int, what: str) -> np.ndarray:
        """The next ``rows`` lines of ``width`` finite numbers each, as a (rows, width) array."""
        first = self.at + 1
        block = []
        for _ in range(rows):
            block.append(self.fields(what))
            if len(block[-1]) != width:
                raise self.error(self.at, f"{what}: expected {width} fields, got {len(block[-1])}")
        try:
            values = np.array(block, dtype=np.float64)
        except ValueError:
            raise self._number_error(block, first, what) from None
        bad = ~np.isfinite(values)
        if bad.any():
            row, column = divmod(int(np.argmax(bad)), width)
            raise self.error(first + row, f"{what}: field {column + 1} is {block[row][column]!r}; "
                             "expected a finite number")
        return values

    def _number_error(self, block: list[list[str]], first: int, what: str) -> FrameError:
        """The error naming the first field of ``block`` that is not a number."""
        for i, fields in enumerate(block):
            for k, text in enumerate(fields):
                try:
                    float(text)
                except ValueError:
                    return self.error(first + i, f"{what}: field {k + 1} {text!r} is not a number")
        return self.error(first, f"{what}: not numbers")

    def end(self) -> None:
        rest = [i for i in range(self.at, len(self.lines)) if self.lines[i].strip()]
        if rest:
            raise self.error(rest[0] + 1, "content after the last frame; the frame count is too small")


@dataclass
class _Bodies:
    """Kinect body ids (17 digits, too wide for wamt's user ids) -> user ids 1, 2, ... by first sight."""

    ids: dict[int, int] = field(default_factory=dict)

    def user(self, body_id: int) -> int:
        return self.ids.setdefault(body_id, len(self.ids) + 1)


def _body(lines: _Lines, what: str) -> tuple[int, np.ndarray]:
    """One body: its Kinect body id and its (25, 12) joint lines."""
    line = lines.at + 1
    # Every field must be a number, but only the id enters a pose (not hands, lean or clipping).
    lines.numbers(1, _BODY_FIELDS, f"the line of {what}")
    body_id = lines.lines[line - 1].split()[0]
    if not _INTEGER.fullmatch(body_id):
        raise lines.error(line, f"the line of {what}: bodyID {body_id!r} is not a non-negative integer")
    joint_count = lines.count(f"the joint count of {what}")
    if joint_count != _N_JOINTS:
        raise lines.error(lines.at, f"{what} has {joint_count} joints; Kinect v2 bodies have {_N_JOINTS}")
    first = lines.at + 1
    joints = lines.numbers(_N_JOINTS, _JOINT_FIELDS, f"a joint of {what}")
    _check_joints(lines, first, joints)
    return int(body_id), joints


def _check_joints(lines: _Lines, first: int, joints: np.ndarray) -> None:
    state = joints[:, _STATE]
    bad = ~np.isin(state, (0, 1, 2))
    if bad.any():
        i = int(np.argmax(bad))
        raise lines.error(first + i, f"trackingState {state[i]:g}; expected 0, 1 or 2")
    norm = np.linalg.norm(joints[:, _XYZW], axis=-1)
    bad = (state > 0) & (norm >= _NO_ORIENTATION_BELOW) & (np.abs(norm - 1.0) > _UNIT_TOLERANCE)
    if bad.any():
        i = int(np.argmax(bad))
        raise lines.error(first + i, f"orientation of norm {norm[i]:.6f} is not a unit quaternion")


def _frame(cell: str, k: int, users: list[int], joints: list[np.ndarray]) -> Frame:
    values = np.stack(joints) if joints else np.zeros((0, _N_JOINTS, _JOINT_FIELDS))
    rotations = values[..., _XYZW]
    rotations[np.linalg.norm(rotations, axis=-1) < _NO_ORIENTATION_BELOW] = np.nan
    confidence = _CONFIDENCE[values[..., _STATE].astype(np.intp)]
    return source_frame(KINECT_V2, cell, k / NTU_RATE_HZ, k, np.array(users, dtype=np.int64),
                        values[..., :3], rotations, confidence)


def _read_lines(path: Path) -> _Lines:
    try:
        text = path.read_bytes().decode("ascii")
    except OSError as err:
        raise SourceError(f"{path}: cannot read: {err.strerror or err}") from err
    except UnicodeDecodeError as err:
        raise FrameError(f"{path}: not an NTU .skeleton text file (byte {err.start} is not ASCII)") from err
    return _Lines(path, text.splitlines())


def read_ntu(path: Path, cell: str) -> tuple[Frame, ...]:
    """Every frame of one camera's ``.skeleton`` file as frames of ``cell``; FrameError names the line."""
    lines = _read_lines(Path(path))
    n_frames = lines.count("the frame count")
    bodies = _Bodies()
    frames = []
    for k in range(n_frames):
        n_bodies = lines.count(f"the body count of frame {k}", _MAX_BODIES)
        seen, joints = [], []
        for b in range(n_bodies):
            line = lines.at + 1
            body_id, values = _body(lines, f"body {b} of frame {k}")
            if body_id in seen:
                raise lines.error(line, f"frame {k} has body {body_id} twice")
            seen.append(body_id)
            joints.append(values)
        frames.append(_frame(cell, k, [bodies.user(b) for b in seen], joints))
    lines.end()
    return tuple(frames)


def import_ntu(paths: Sequence[Path]) -> Imported:
    """The cameras of one performance: files ``SsssCcccPpppRrrrAaaa.skeleton`` differing only in
    ``Cccc``, one cell per camera, named after it."""
    if not paths:
        raise SourceError("no NTU .skeleton files given")
    performances, cameras = set(), {}
    for path in map(Path, paths):
        match = _FILE_NAME.fullmatch(path.name)
        if match is None:
            raise SourceError(f"{path}: not an NTU RGB+D file name; expected SsssCcccPpppRrrrAaaa.skeleton")
        setup, camera, rest = match.groups()
        if camera in cameras:
            raise SourceError(f"{path}: camera {camera} is given twice (also {cameras[camera]})")
        performances.add(setup + rest)
        cameras[camera] = path
    if len(performances) > 1:
        raise SourceError(f"files of different performances ({', '.join(sorted(performances))}); "
                          "expected the cameras of one performance, differing only in Cccc")
    frames = {camera: read_ntu(cameras[camera], camera) for camera in sorted(cameras)}
    return Imported(performances.pop(), NTU_RATE_HZ, frames)
