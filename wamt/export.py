"""Exporting a recording: re-fuse it as fast as possible, then write each person as BVH or all as CSV.

The BVH skeleton is the canonical one rooted at the waist, in metres. Positions are what fusion
measures best, so the file is made to reproduce them: each fused rotation (held over frames where
it is untracked) is turned by the shortest arc that points its segment at the fused position of the
segment's child, keeping the twist, and the offsets are the medians of each joint's offset in its
parent segment's frame.
"""

from __future__ import annotations

import asyncio
import csv
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from . import quaternion as quat
from .calibration import Transform
from .clock import VirtualClock
from .joints import JOINT_NAMES, N_JOINTS, PARENTS, REST_OFFSETS_M, ROOT
from .merge import Strategy
from .motion import primary_child, shortest_arc
from .node import Node
from .pose import Frame
from .recording import RecordingError
from .runner import Runner
from .sources.replay import Replay

__all__ = ["PersonTrack", "fuse_recording", "person_tracks", "bvh_text", "write_bvh", "write_csv", "CSV_COLUMNS"]

CSV_COLUMNS = (
    "time", "frame", "person", "joint", "x", "y", "z", "qx", "qy", "qz", "qw",
    "confidence", "rotation_confidence",
)
# BVH children of leaf joints need an End Site; its length (metres) only affects display.
_END_SITE_M = 0.05
_EULER = "ZXY"


def fuse_recording(
    path: Path,
    world_from_cell: Mapping[str, Transform] | None = None,
    rate_hz: float | None = None,
    progress: Callable[[int], None] | None = None,
    strategy: Strategy | None = None,
) -> list[Frame]:
    """Every merged frame of the recording, re-fused on a virtual clock (as fast as possible).

    ``world_from_cell`` and ``rate_hz`` default to the recording's own calibration and rate, the
    strategy to the node's default.
    """
    clock = VirtualClock()
    replay = Replay(Path(path), clock.now(), progress)
    calibration = world_from_cell or replay.header.world_from_cell
    rate = rate_hz or replay.header.rate_hz
    missing = set(replay.header.world_from_cell) - set(calibration)
    if missing:
        raise RecordingError(f"{path}: the rig has no calibration for recorded cells {sorted(missing)}")
    merged: list[Frame] = []
    node = Node("root", calibration, rate) if strategy is None else Node("root", calibration, rate, strategy)
    runner = Runner(node, replay.cells(), [merged.append], clock)
    asyncio.run(runner.run(replay.span.duration_s + 2.0 / rate))
    return merged


@dataclass(frozen=True)
class PersonTrack:
    """One person over consecutive merged frames: times (n,) s, positions (n, 24, 3) m, rotations
    (n, 24, 4) and confidences (n, 24); NaN and 0 where the person or a joint was not seen."""

    person: int
    times: np.ndarray
    positions: np.ndarray
    rotations: np.ndarray
    confidence: np.ndarray


def person_tracks(frames: list[Frame]) -> list[PersonTrack]:
    """Per person, the merged frames from its first to its last appearance."""
    people = sorted({int(i) for f in frames for i in f.user_ids})
    tracks = []
    for person in people:
        rows = [np.flatnonzero(f.user_ids == person) for f in frames]
        seen = [k for k, r in enumerate(rows) if r.size]
        span = range(seen[0], seen[-1] + 1)
        pos = np.full((len(span), N_JOINTS, 3), np.nan)
        rot = np.full((len(span), N_JOINTS, 4), np.nan)
        conf = np.zeros((len(span), N_JOINTS))
        for i, k in enumerate(span):
            if rows[k].size:
                u = rows[k][0]
                pos[i], conf[i] = frames[k].positions[u], frames[k].position_confidence[u]
                rot[i] = np.where(frames[k].rotation_confidence[u][:, None] > 0, frames[k].rotations[u], np.nan)
        times = np.array([frames[k].timestamp for k in span])
        tracks.append(PersonTrack(person, times, pos, rot, conf))
    return tracks


def _hold(values: np.ndarray, initial: np.ndarray) -> np.ndarray:
    """(n, joints, k) with NaN rows filled by the last known row (``initial`` before the first)."""
    known = np.isfinite(values).all(axis=-1)
    index = np.where(known, np.arange(len(values))[:, None], -1)
    last = np.maximum.accumulate(index, axis=0)
    joints = np.arange(values.shape[1])
    filled = values[np.maximum(last, 0), joints[None, :]]
    return np.where((last >= 0)[..., None], filled, initial)


def _aimed(pos: np.ndarray, rot: np.ndarray) -> np.ndarray:
    """(n, joints, 4) rotations turned so each segment points at its primary child's fused position."""
    child = primary_child()
    has = np.flatnonzero(child >= 0)
    rest_dir = quat.rotate(rot[:, has], REST_OFFSETS_M[child[has]])
    seen = pos[:, child[has]] - pos[:, has]
    arc = shortest_arc(rest_dir, np.where(np.isfinite(seen), seen, rest_dir))
    aimed = rot.copy()
    aimed[:, has] = quat.normalize(quat.multiply(arc, rot[:, has]))
    return aimed


def _offsets(pos: np.ndarray, rot: np.ndarray) -> np.ndarray:
    """(joints, 3) metres: median offset of each joint from its parent, in the parent's segment frame."""
    offsets = REST_OFFSETS_M.copy()
    child = np.flatnonzero(PARENTS >= 0)
    parent = PARENTS[child]
    local = quat.rotate(quat.conjugate(rot[:, parent]), pos[:, child] - pos[:, parent])
    measured = np.nanmedian(np.where(np.isfinite(local), local, np.nan), axis=0) if len(pos) else local
    ok = np.isfinite(measured).all(axis=-1)
    offsets[child[ok]] = measured[ok]
    return offsets


def _hierarchy(offsets: np.ndarray) -> list[str]:
    lines = ["HIERARCHY"]

    def joint(j: int, depth: int) -> None:
        pad = "  " * depth
        kind = "ROOT" if PARENTS[j] < 0 else "JOINT"
        channels = "6 Xposition Yposition Zposition" if PARENTS[j] < 0 else "3"
        x, y, z = (0.0, 0.0, 0.0) if PARENTS[j] < 0 else offsets[j]
        lines.extend([f"{pad}{kind} {JOINT_NAMES[j]}", f"{pad}{{", f"{pad}  OFFSET {x:.6f} {y:.6f} {z:.6f}",
                      f"{pad}  CHANNELS {channels} Zrotation Xrotation Yrotation"])
        children = np.flatnonzero(PARENTS == j)
        for c in children:
            joint(int(c), depth + 1)
        if not children.size:
            end_site = f"{pad}    OFFSET 0.0 {_END_SITE_M} 0.0"
            lines.extend([f"{pad}  End Site", f"{pad}  {{", end_site, f"{pad}  }}"])
        lines.append(f"{pad}}}")

    joint(ROOT, 0)
    return lines


def _order() -> list[int]:
    """Joints in the depth-first order their channels appear in the file."""
    order: list[int] = []

    def visit(j: int) -> None:
        order.append(j)
        for c in np.flatnonzero(PARENTS == j):
            visit(int(c))

    visit(ROOT)
    return order


def bvh_text(track: PersonTrack, frame_time_s: float) -> str:
    """The BVH file of one person: canonical skeleton, metres, ZXY Euler angles in degrees."""
    pos = _hold(track.positions, np.zeros(3))
    rot = _aimed(track.positions, _hold(track.rotations, np.asarray(quat.IDENTITY)))
    offsets = _offsets(track.positions, rot)
    parent_rot = np.where((PARENTS >= 0)[None, :, None], rot[:, np.maximum(PARENTS, 0)], quat.IDENTITY)
    local = quat.multiply(quat.conjugate(parent_rot), rot)
    order = _order()
    euler = Rotation.from_quat(local[:, order].reshape(-1, 4)).as_euler(_EULER, degrees=True)
    values = np.concatenate([pos[:, ROOT], euler.reshape(len(rot), -1)], axis=1)
    lines = _hierarchy(offsets)
    lines += ["MOTION", f"Frames: {len(values)}", f"Frame Time: {frame_time_s:.8f}"]
    lines += [" ".join(f"{v:.6f}" for v in row) for row in values]
    return "\n".join(lines) + "\n"


def write_bvh(track: PersonTrack, path: Path, frame_time_s: float) -> None:
    """Write ``bvh_text`` to ``path``."""
    Path(path).write_text(bvh_text(track, frame_time_s), encoding="utf-8")


def write_csv(frames: list[Frame], path: Path) -> int:
    """One row per merged frame, person and joint (columns CSV_COLUMNS, untracked values empty);
    returns the number of rows."""
    rows = 0
    with open(path, "w", newline="", encoding="utf-8") as f:
        out = csv.writer(f)
        out.writerow(CSV_COLUMNS)
        for frame in frames:
            rot = np.where(frame.rotation_confidence[..., None] > 0, frame.rotations, np.nan)
            values = np.concatenate(
                (frame.positions, rot, frame.position_confidence[..., None],
                 frame.rotation_confidence[..., None]), axis=-1,
            ).round(6).tolist()
            for person, joints in zip(frame.user_ids.tolist(), values):
                for name, v in zip(JOINT_NAMES, joints):
                    out.writerow([f"{frame.timestamp:.6f}", frame.sequence, person, name,
                                  *("" if x != x else x for x in v)])
                    rows += 1
    return rows
