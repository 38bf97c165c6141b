"""Motions that drive the simulator: where every canonical joint of one person is at a time.

Poses are in world coordinates (right-handed, Y up, metres); rotations follow the canonical
convention (rest pose: T-pose facing +Z). Joints a motion cannot give are NaN.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Protocol, runtime_checkable

import numpy as np

from . import quaternion as quat
from .bvh import BvhClip, world_pose
from .errors import ConfigError
from .gait import Gait, GaitParams
from .joint_maps import cmu_bvh_map, convert
from .joints import MIRROR, N_JOINTS, PARENTS, REST_OFFSETS_M, ROOT
from .kinematics import forward_kinematics, topological_order

__all__ = ["Motion", "GaitMotion", "BvhMotion", "rest_alignment", "primary_child", "shortest_arc"]

_EY = np.array([0.0, 1.0, 0.0])
# Samples of the gait per stride: forward kinematics of one pose costs ~2 ms, interpolating a table
# ~30 us, and at this density interpolation moves a joint by well under a millimetre.
_CYCLE_SAMPLES = 360
# How long a walker takes to turn round, and how many path samples set the heading in between.
_TURN_S = 0.8
_TURN_SAMPLES = 9


@runtime_checkable
class Motion(Protocol):
    """A person's motion: ``pose_at(t_s)`` -> positions (24, 3) metres, rotations (24, 4), world."""

    @property
    def duration_s(self) -> float:
        """Length of the motion, math.inf when it repeats forever."""
        ...

    def pose_at(self, t_s: float) -> tuple[np.ndarray, np.ndarray]: ...


def _yaw(angle_rad: float | np.ndarray) -> np.ndarray:
    return quat.from_axis_angle(_EY, np.asarray(angle_rad, dtype=np.float64))


class GaitMotion:
    """The procedural gait walking a polyline of floor waypoints (x, z) back and forth forever.

    The walker faces the direction of travel, turns on the spot at the ends and its gait phase
    follows the distance walked, so the feet keep their grip on the floor.
    """

    def __init__(
        self,
        path_m: Sequence[tuple[float, float]],
        speed_m_s: float,
        height_m: float = 1.75,
        params: GaitParams = GaitParams(),
    ) -> None:
        points = np.asarray(path_m, dtype=np.float64)
        if points.ndim != 2 or points.shape[1] != 2 or not np.all(np.isfinite(points)):
            raise ConfigError(f"gait path must be a list of finite (x, z) points, got {path_m!r}")
        keep = np.r_[True, np.any(np.diff(points, axis=0) != 0, axis=1)]
        points = points[keep]
        if points.shape[0] < 2:
            raise ConfigError(f"gait path needs two distinct (x, z) points, got {path_m!r}")
        if not (math.isfinite(speed_m_s) and speed_m_s > 0):
            raise ConfigError(f"gait speed must be > 0 m/s, got {speed_m_s!r}")
        self._points = points
        self._cumulative = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))]
        self._speed = float(speed_m_s)
        self._gait = Gait(float(speed_m_s), height_m, params)
        self._cycle = self._gait.pose(np.arange(_CYCLE_SAMPLES + 1) / _CYCLE_SAMPLES)

    @property
    def duration_s(self) -> float:
        return math.inf

    @property
    def path_length_m(self) -> float:
        return float(self._cumulative[-1])

    def place_at(self, t_s: float) -> tuple[np.ndarray, float]:
        """Floor position (x, z) metres and heading (radians about +Y, 0 = facing +Z) at ``t_s``."""
        xz, heading = self._places(np.array([t_s], dtype=np.float64))
        return xz[0], float(heading[0])

    def _places(self, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Floor positions (T, 2) and headings (T,) along the path at times (T,)."""
        length = self.path_length_m
        # Before t = 0 the walker comes along the first segment into the start (cells start a frame or two
        # early): back along the path would be walking backwards, facing the way the walk starts.
        distance = self._speed * t_s
        travelled = np.where(distance < 0.0, distance, np.mod(distance, 2.0 * length))
        backwards = travelled > length
        along = np.where(backwards, 2.0 * length - travelled, travelled)
        seg = np.clip(np.searchsorted(self._cumulative, along, side="right") - 1, 0, len(self._points) - 2)
        a, b = self._points[seg], self._points[seg + 1]
        frac = (along - self._cumulative[seg]) / (self._cumulative[seg + 1] - self._cumulative[seg])
        direction = np.where(backwards[:, None], a - b, b - a)
        return a + frac[:, None] * (b - a), np.arctan2(direction[:, 0], direction[:, 1])

    def heading_at(self, t_s: float) -> float:
        """Heading (radians about +Y) at ``t_s``, turning smoothly through corners and reversals.

        A walker turns round over about ``_TURN_S`` rather than in an instant: the heading is the mean of
        the path's direction over that window (unwrapped, so a reversal becomes a half turn).
        """
        # The walk starts at t = 0 facing along the path, not half way through a turn.
        times = np.maximum(t_s + np.linspace(-0.5, 0.5, _TURN_SAMPLES) * _TURN_S, 0.0)
        return float(np.mean(np.unwrap(self._places(times)[1])))

    def pose_at(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        xz, _ = self.place_at(t_s)
        heading = self.heading_at(t_s)
        phase = float(np.mod(self._gait.phase_at(t_s), 1.0))
        positions, rotations = _interpolate(*self._cycle, phase * _CYCLE_SAMPLES)
        turn = _yaw(heading)
        world = quat.rotate(turn, positions) + np.array([xz[0], 0.0, xz[1]])
        return world, quat.multiply(turn, rotations)


def _interpolate(positions: np.ndarray, rotations: np.ndarray, where: float) -> tuple[np.ndarray, np.ndarray]:
    """Pose at fractional sample ``where`` of (samples, 24, 3) positions and (samples, 24, 4)
    rotations: lerp and slerp between the two nearest samples, clamped to the table."""
    last = positions.shape[0] - 1
    if last == 0:
        return positions[0].copy(), rotations[0].copy()
    where = float(np.clip(where, 0.0, last))
    i = min(int(where), last - 1)
    w = where - i
    blended = (1.0 - w) * positions[i] + w * positions[i + 1]
    return blended, quat.slerp(rotations[i], rotations[i + 1], w)


def shortest_arc(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(..., 4) rotations taking directions a (..., 3) onto b (..., 3); identity where either is 0."""
    with np.errstate(invalid="ignore", divide="ignore"):
        a = a / np.linalg.norm(a, axis=-1, keepdims=True)
        b = b / np.linalg.norm(b, axis=-1, keepdims=True)
    q = np.concatenate((np.cross(a, b), 1.0 + np.sum(a * b, axis=-1, keepdims=True)), axis=-1)
    # Opposite directions: half a turn about any axis perpendicular to a.
    side = np.cross(a, np.where(np.abs(a[..., :1]) < 0.9, [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]))
    opposite = q[..., 3:] < 1e-9
    q = np.where(opposite, np.concatenate((side, np.zeros_like(q[..., 3:])), axis=-1), q)
    return quat.normalize(np.where(np.isfinite(q), q, quat.IDENTITY))


def primary_child() -> np.ndarray:
    """(24,) int: the child whose direction defines each joint's segment (midline first), -1 at leaves."""
    child = np.full(N_JOINTS, -1)
    for j in range(N_JOINTS - 1, -1, -1):
        p = PARENTS[j]
        if p >= 0 and (child[p] < 0 or MIRROR[j] == j):
            child[p] = j
    return child


def rest_alignment(rest_positions: np.ndarray) -> np.ndarray:
    """(24, 4) rotations taking the canonical rest pose's segments onto another rest pose's.

    rest_positions: (24, 3) the other skeleton's rest pose over the canonical joints. A segment
    points from a joint to its primary child; leaves inherit their parent's alignment, twist about a
    segment is left as it is.
    """
    child = primary_child()
    align = np.tile(quat.IDENTITY, (N_JOINTS, 1))
    has = child >= 0
    align[has] = shortest_arc(REST_OFFSETS_M[child[has]], rest_positions[child[has]] - rest_positions[has])
    for j in topological_order(PARENTS):
        if not has[j] and PARENTS[j] >= 0:
            align[j] = align[PARENTS[j]]
    return align


class BvhMotion:
    """A BVH clip mapped onto the canonical joints, placed and turned on the floor.

    The first frame's root is put at ``origin_xz_m`` (keeping its height) and the clip is turned by
    ``heading_deg`` about +Y around it. Rotations are made canonical by turning each segment's rest
    direction in the file onto its canonical one; the waist and torso keep the rotation of the file's
    pelvis and chest joints, so spine joints the canonical skeleton lacks bend their segments a
    little away from those rotations. ``pose_at`` interpolates between frames; with ``loop`` the
    clip restarts after its last frame, otherwise it holds it.
    """

    def __init__(
        self,
        clip: BvhClip,
        origin_xz_m: tuple[float, float] = (0.0, 0.0),
        heading_deg: float = 0.0,
        loop: bool = True,
    ) -> None:
        if clip.n_frames < 1:
            raise ConfigError(f"{clip.source}: the BVH clip has no frames")
        joint_map = cmu_bvh_map(clip.joint_names)
        n_src = len(clip.joint_names)
        pos, rot = world_pose(clip)
        mapped = convert(joint_map, pos, rot, np.ones(pos.shape[:-1]))
        rest, _ = forward_kinematics(
            clip.parents, clip.offsets * clip.scale_m, np.tile(quat.IDENTITY, (n_src, 1)), np.zeros(3)
        )
        rest_mapped = convert(joint_map, rest, None, np.ones(n_src)).positions
        rotations = quat.multiply(mapped.rotations, rest_alignment(rest_mapped))
        turn = _yaw(math.radians(heading_deg))
        start = mapped.positions[0, ROOT] * np.array([1.0, 0.0, 1.0])
        origin = np.array([origin_xz_m[0], 0.0, origin_xz_m[1]], dtype=np.float64)
        self._positions = quat.rotate(turn, mapped.positions - start) + origin
        self._rotations = quat.multiply(turn, rotations)
        self._positions.setflags(write=False)
        self._rotations.setflags(write=False)
        self._frame_time = clip.frame_time_s
        self._loop = bool(loop)
        self._clip_duration_s = clip.duration_s

    @property
    def clip_duration_s(self) -> float:
        """Time of the clip's last frame after its first."""
        return self._clip_duration_s

    @property
    def duration_s(self) -> float:
        return math.inf if self._loop else self._clip_duration_s

    @property
    def positions(self) -> np.ndarray:
        """(frames, 24, 3) metres, world: the placed pose of every frame."""
        return self._positions

    @property
    def rotations(self) -> np.ndarray:
        """(frames, 24, 4) canonical global rotations of every frame, world."""
        return self._rotations

    def pose_at(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        if self._loop and self.clip_duration_s > 0:
            t_s = float(np.mod(t_s, self.clip_duration_s))
        return _interpolate(self._positions, self._rotations, t_s / self._frame_time)
