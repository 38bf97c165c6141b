"""A procedural walking gait for the canonical skeleton, generated in place.

The walker stays at x = z = 0 facing +Z while its feet move as if it walked forward at ``speed``:
each foot's toe follows a path that stays still on the floor during stance (sliding backwards at
the walking speed in the walker's frame), rolls onto the toe before toe-off and swings forward
clear of the floor. Hip and knee flexion follow from that path by two-link inverse kinematics;
the arms swing opposite to the legs, the thorax twists with the arms, the pelvis bobs twice per
stride. Phase is counted in strides (two steps); the left heel strikes at whole phases.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

import numpy as np

from . import quaternion as quat
from .errors import ConfigError
from .joints import N_JOINTS, PARENTS, REST_OFFSETS_M, joint_index
from .kinematics import forward_kinematics

__all__ = ["GaitParams", "Gait", "walk_in_place"]

_EX = np.array([1.0, 0.0, 0.0])
_EY = np.array([0.0, 1.0, 0.0])
_EZ = np.array([0.0, 0.0, 1.0])
_REST_HEIGHT_M = 1.75
# Phase samples for the root height: fine enough that the leg's reach is never exceeded by more
# than rounding between samples.
_ROOT_SAMPLES = 512


@dataclass(frozen=True)
class GaitParams:
    """Shape of the gait; lengths are for a 1.75 m walker and scale with height, angles in degrees."""

    cadence_steps_s: float = 1.8
    stance_fraction: float = 0.6
    heel_rise_fraction: float = 0.2
    toe_off_deg: float = 25.0
    foot_clearance_m: float = 0.08
    bob_m: float = 0.015
    reach: float = 0.98
    arm_down_deg: float = 80.0
    arm_swing_deg: float = 18.0
    elbow_flexion_deg: float = 20.0
    torso_twist_deg: float = 5.0

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if not math.isfinite(value) or value < 0:
                raise ConfigError(f"GaitParams.{f.name} must be a finite number >= 0, got {value!r}")
        if not self.cadence_steps_s > 0:
            raise ConfigError(f"GaitParams.cadence_steps_s must be > 0, got {self.cadence_steps_s}")
        if not 0.5 <= self.stance_fraction < 1.0:
            raise ConfigError(f"GaitParams.stance_fraction must lie in [0.5, 1), got {self.stance_fraction}")
        if not self.heel_rise_fraction < self.stance_fraction:
            raise ConfigError("GaitParams.heel_rise_fraction must be below stance_fraction")
        if not 0 < self.reach <= 1:
            raise ConfigError(f"GaitParams.reach must lie in (0, 1], got {self.reach}")


def _ease(u: np.ndarray) -> np.ndarray:
    """0 -> 1 with zero slope at both ends."""
    return 0.5 - 0.5 * np.cos(np.pi * np.clip(u, 0.0, 1.0))


@dataclass(frozen=True, eq=False)
class Gait:
    """A walker of ``height_m`` walking at ``speed_m_s`` (>= 0; 0 steps on the spot).

    offsets: (24, 3) metres, the scaled rest offsets; stride_m: distance of one stride;
    root_height_m: mean height of the waist.
    """

    speed_m_s: float
    height_m: float = _REST_HEIGHT_M
    params: GaitParams = GaitParams()
    offsets: np.ndarray = field(init=False, repr=False)
    stride_m: float = field(init=False)
    root_height_m: float = field(init=False)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.speed_m_s) and self.speed_m_s >= 0):
            raise ConfigError(f"gait speed must be a finite number >= 0 m/s, got {self.speed_m_s!r}")
        if not (math.isfinite(self.height_m) and self.height_m > 0):
            raise ConfigError(f"gait height must be a finite number > 0 m, got {self.height_m!r}")
        offsets = REST_OFFSETS_M * (self.height_m / _REST_HEIGHT_M)
        offsets.setflags(write=False)
        object.__setattr__(self, "offsets", offsets)
        object.__setattr__(self, "stride_m", 2.0 * self.speed_m_s / self.params.cadence_steps_s)
        object.__setattr__(self, "root_height_m", self._fit_root_height())

    @property
    def _scale(self) -> float:
        return self.height_m / _REST_HEIGHT_M

    def _leg(self) -> tuple[float, float, float, float, float]:
        """Thigh and shank length, hip height below the waist, foot offset (y, z); metres."""
        off = self.offsets
        return (
            float(-off[joint_index("left_knee"), 1]),
            float(-off[joint_index("left_ankle"), 1]),
            float(-off[joint_index("left_hip"), 1]),
            float(off[joint_index("left_foot"), 1]),
            float(off[joint_index("left_foot"), 2]),
        )

    def _ankle_path(self, psi: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Ankle height above the floor, ankle z ahead of the hip, foot pitch (toes down, radians)."""
        p = self.params
        beta, rise, stride = p.stance_fraction, p.heel_rise_fraction, self.stride_m
        _, _, _, fy, fz = self._leg()
        top = math.radians(p.toe_off_deg)
        # Toe start chosen so the ankle's stance excursion is centred under the hip.
        start = 0.5 * (fz + beta * stride + fy * math.sin(top) + fz * math.cos(top))
        psi = np.mod(psi, 1.0)
        stance = psi < beta
        u = (psi - beta) / (1.0 - beta)
        rise_u = (psi - (beta - rise)) / rise if rise > 0 else np.zeros_like(psi)
        toe_z = np.where(stance, start - stride * psi, start - beta * stride + beta * stride * _ease(u))
        toe_y = np.where(stance, 0.0, p.foot_clearance_m * self._scale * np.sin(np.pi * np.clip(u, 0, 1)))
        pitch = top * np.where(stance, _ease(rise_u), 1.0 - _ease(u))
        ankle_y = toe_y - (fy * np.cos(pitch) - fz * np.sin(pitch))
        ankle_z = toe_z - (fy * np.sin(pitch) + fz * np.cos(pitch))
        return ankle_y, ankle_z, pitch

    def _bob(self, phase: np.ndarray) -> np.ndarray:
        # Highest at each leg's mid-stance, twice per stride.
        mid = 0.5 * self.params.stance_fraction
        return self.params.bob_m * self._scale * np.cos(4.0 * np.pi * (phase - mid))

    def _fit_root_height(self) -> float:
        thigh, shank, hip_drop, _, _ = self._leg()
        reach = self.params.reach * (thigh + shank)
        phase = np.arange(_ROOT_SAMPLES) / _ROOT_SAMPLES
        ankle_y, ankle_z, _ = self._ankle_path(phase)
        if np.any(np.abs(ankle_z) >= reach):
            raise ConfigError(
                f"gait: a speed of {self.speed_m_s} m/s needs strides of {self.stride_m:.2f} m, longer "
                f"than a {self.height_m} m walker's legs reach at {self.params.cadence_steps_s} steps/s"
            )
        highest = ankle_y + np.sqrt(reach**2 - ankle_z**2) + hip_drop - self._bob(phase)
        return float(highest.min())

    def _leg_angles(self, phase: np.ndarray, root_y: np.ndarray) -> tuple[np.ndarray, ...]:
        """Hip flexion, knee flexion and ankle angle (radians) of the leg at ``phase``."""
        thigh, shank, hip_drop, _, _ = self._leg()
        ankle_y, ankle_z, pitch = self._ankle_path(phase)
        down = root_y - hip_drop - ankle_y
        dist = np.hypot(down, ankle_z)
        knee = np.pi - np.arccos(np.clip((thigh**2 + shank**2 - dist**2) / (2 * thigh * shank), -1, 1))
        lean = np.arccos(np.clip((thigh**2 + dist**2 - shank**2) / (2 * thigh * dist), -1, 1))
        hip = np.arctan2(ankle_z, down) + lean
        return hip, knee, hip - knee + pitch

    def _local_rotations(self, phase: np.ndarray, root_y: np.ndarray) -> np.ndarray:
        """(frames, 24, 4) local rotations; flexion turns about -X, knee flexion about +X."""
        p = self.params
        local = np.tile(quat.IDENTITY, (phase.shape[0], N_JOINTS, 1))
        swing = np.cos(2.0 * np.pi * phase)

        def put(joint: str, axis: np.ndarray, angle: np.ndarray | float) -> None:
            j = joint_index(joint)
            turn = quat.from_axis_angle(axis, np.broadcast_to(angle, phase.shape))
            local[:, j] = quat.multiply(turn, local[:, j])

        for side, sign, leg_phase in (("left", 1.0, phase), ("right", -1.0, phase + 0.5)):
            hip, knee, ankle = self._leg_angles(leg_phase, root_y)
            put(f"{side}_hip", _EX, -hip)
            put(f"{side}_knee", _EX, knee)
            put(f"{side}_ankle", _EX, ankle)
            put(f"{side}_shoulder", _EZ, -sign * math.radians(p.arm_down_deg))
            put(f"{side}_shoulder", _EX, sign * math.radians(p.arm_swing_deg) * swing)
            put(f"{side}_elbow", _EY, -sign * math.radians(p.elbow_flexion_deg))
        twist = math.radians(p.torso_twist_deg) * swing
        put("torso", _EY, twist)
        put("head", _EY, -twist)
        return local

    def pose(self, phase: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Positions (frames, 24, 3) metres and global rotations (frames, 24, 4) at ``phase``
        (frames,) in strides: in place, root at x = z = 0, facing +Z, feet on the floor (y = 0)."""
        ph = np.atleast_1d(np.asarray(phase, dtype=np.float64))
        root_y = self.root_height_m + self._bob(ph)
        root = np.stack((np.zeros_like(ph), root_y, np.zeros_like(ph)), axis=-1)
        return forward_kinematics(PARENTS, self.offsets, self._local_rotations(ph, root_y), root)

    def phase_at(self, times_s: np.ndarray) -> np.ndarray:
        """Phase in strides after walking for ``times_s``."""
        return np.asarray(times_s, dtype=np.float64) * (0.5 * self.params.cadence_steps_s)


def walk_in_place(
    times_s: np.ndarray, speed_m_s: float, height_m: float = _REST_HEIGHT_M, params: GaitParams = GaitParams()
) -> tuple[np.ndarray, np.ndarray]:
    """Positions (frames, 24, 3) and rotations (frames, 24, 4) of the in-place walk at ``times_s``."""
    gait = Gait(speed_m_s, height_m, params)
    return gait.pose(gait.phase_at(times_s))
