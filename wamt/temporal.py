"""Temporal filters over people's joints: smooth the fused positions and bridge short gaps.

The filters work on the joints of many people at once: :class:`Tracks` holds their state as
(people, joints, ...) arrays, and a filter turns the tracks, one measurement per joint and each person's
time step into new tracks. Per joint the tracks keep how long ago it was last measured: a joint without
a measurement is predicted for up to its person's ``bridge_s`` and then given up. A measurement further than
``RESET_M`` from the prediction restarts its joint: the person has been confused with someone else, or
was found again somewhere new, and smoothing towards it would only lag; but while the rest of the body is
where predicted, a joint so far off and not where its mirror joint was predicted is a tracker's bad guess,
and its track goes on as predicted for a few frames. A *guessed* measurement (placed from its parent joint,
not seen) is noisier than that: while the body is where predicted, it restarts its joint only beyond
``GUESS_RESET_M`` (or where its mirror joint was predicted), and is smoothed as a measurement short of it. The
One Euro filter, which knows nothing of the body, takes GUESS_RESET_M for guesses throughout.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any, Protocol

import numpy as np

from .compiled import Kernel
from .errors import ConfigError
from .joints import MIRROR, N_JOINTS

__all__ = ["Tracks", "JointFilter", "KalmanFilter", "OneEuroFilter", "PassThrough", "make_filter", "FILTERS",
           "RESET_M", "GUESS_RESET_M", "TRACK_DEFAULTS"]

RESET_M = 0.5
# About three standard deviations of a guess placed a forearm's length off by an inferred rotation: restarting
# a guessed hand at every draw of that noise further than RESET_M made it jump frame after frame.
GUESS_RESET_M = 1.0
# A body is where predicted when at least so many of its measured joints are, to within this median distance.
_STEADY_MIN_JOINTS = 8
_STEADY_M = 0.15
# A joint goes on as predicted past a measurement far off only while its prediction is this sure (m^2): a few
# frames.
_STRAY_VARIANCE_M2 = 0.2**2

#: A new person's tracks, per person: nothing known yet.
TRACK_DEFAULTS = {
    "position": np.full((N_JOINTS, 3), np.nan),
    "velocity": np.zeros((N_JOINTS, 3)),
    "unseen_s": np.full(N_JOINTS, np.inf),
    "covariance": np.zeros((N_JOINTS, 2, 2)),
}


@dataclass(frozen=True, slots=True, eq=False)
class Tracks:
    """Filter state of ``people`` x joints: position and velocity (P, J, 3) m and m/s, unseen_s (P, J)
    seconds since the last measurement, covariance (P, J, 2, 2) of position and velocity per axis
    (Kalman only)."""

    position: np.ndarray
    velocity: np.ndarray
    unseen_s: np.ndarray
    covariance: np.ndarray

    def predict(self, dt_s: np.ndarray) -> np.ndarray:
        """(P, J, 3) where the joints should be ``dt_s`` (P,) seconds after the last update, NaN if unknown."""
        return self.position + self.velocity * np.maximum(dt_s, 0.0)[:, None, None]


class JointFilter(Protocol):
    def update(
        self, tracks: Tracks, measured: np.ndarray, variance: np.ndarray, guessed: np.ndarray, dt_s: np.ndarray,
        bridge_s: np.ndarray
    ) -> tuple[Tracks, np.ndarray]:
        """New tracks after each person's ``dt_s`` (P,), and (P, J) where the value is a prediction;
        bridge_s (P,): how long each person's joints are predicted without a measurement.

        measured: (P, J, 3) metres, NaN where not measured; variance: (P, J) metres^2 per axis; guessed:
        (P, J) which measurements are guesses (see the module's docstring).
        """
        ...


def _settle(tracks: Tracks, seen: np.ndarray, bridge_s: np.ndarray) -> tuple[Tracks, np.ndarray]:
    """Give up joints unseen for longer than bridge_s (P,); the tracks and which values are predictions."""
    unseen = np.where(seen, 0.0, tracks.unseen_s)
    lost = unseen > bridge_s[:, None]
    if not lost.any():
        return Tracks(tracks.position, tracks.velocity, unseen, tracks.covariance), ~seen
    settled = Tracks(np.where(lost[..., None], np.nan, tracks.position),
                     np.where(lost[..., None], 0.0, tracks.velocity), unseen, tracks.covariance)
    return settled, ~seen & ~lost


@dataclass(frozen=True)
class KalmanFilter:
    """Constant velocity per joint and axis, with white acceleration noise (m/s^2 per sqrt(s))."""

    acceleration_m_s2: float

    def update(
        self, tracks: Tracks, measured: np.ndarray, variance: np.ndarray, guessed: np.ndarray, dt_s: np.ndarray,
        bridge_s: np.ndarray
    ) -> tuple[Tracks, np.ndarray]:
        dt = np.maximum(dt_s, 0.0)
        q = self.acceleration_m_s2**2
        # Fresh C-ordered arrays for the kernel to write into (see wamt.compiled).
        out = Tracks(np.empty(tracks.position.shape), np.empty(tracks.velocity.shape),
                     np.empty(tracks.unseen_s.shape), np.empty(tracks.covariance.shape))
        predicted = np.empty(tracks.unseen_s.shape, dtype=bool)
        # The noise a time step adds to the position's variance, per person, with numpy's power: it is not
        # quite dt * dt * dt, and the filter's results stay as they were to the bit.
        _kalman(tracks.position, tracks.velocity, tracks.unseen_s, tracks.covariance, measured, variance, guessed,
                dt, q * dt**3 / 3.0, q, bridge_s, out.position, out.velocity, out.unseen_s, out.covariance,
                predicted)
        return out, predicted


@Kernel
def _kalman(position, velocity, unseen_s, covariance, measured, variance, guessed, dt, q_position, q, bridge_s,
            out_position, out_velocity, out_unseen_s, out_covariance, predicted):
    """One step of every person's (P,) joint tracks (P, J, ...): predicted dt seconds on, corrected by the
    measurement where there is one, restarted where it is further than RESET_M off (but for a stray or a
    guessed measurement, see the module's docstring), given up where unseen for longer than bridge_s[p];
    predicted (P, J) says where the value is a prediction. Element by element: a joint takes a few dozen
    scalar steps."""
    n_people, n_joints = unseen_s.shape
    residual = np.empty(n_joints)
    for p in range(n_people):
        step = dt[p]
        squared = step * step
        # How far each measured joint lies from its prediction: is the body where predicted?
        for j in range(n_joints):
            residual[j] = math.inf
            rx = measured[p, j, 0] - (position[p, j, 0] + velocity[p, j, 0] * step)
            ry = measured[p, j, 1] - (position[p, j, 1] + velocity[p, j, 1] * step)
            rz = measured[p, j, 2] - (position[p, j, 2] + velocity[p, j, 2] * step)
            if math.isfinite(rx) and math.isfinite(ry) and math.isfinite(rz) and math.isfinite(variance[p, j]):
                residual[j] = math.sqrt(rx * rx + ry * ry + rz * rz)
        known = residual[np.isfinite(residual)]
        steady = known.size >= _STEADY_MIN_JOINTS and np.median(known) <= _STEADY_M
        for j in range(n_joints):
            # F P F^T + Q for F = [[1, dt], [0, 1]].
            c00, c01, c11 = covariance[p, j, 0, 0], covariance[p, j, 0, 1], covariance[p, j, 1, 1]
            p00 = c00 + 2.0 * step * c01 + squared * c11 + q_position[p]
            p01 = c01 + step * c11 + q * squared / 2.0
            p11 = c11 + q * step
            x = position[p, j, 0] + velocity[p, j, 0] * step
            y = position[p, j, 1] + velocity[p, j, 1] * step
            z = position[p, j, 2] + velocity[p, j, 2] * step
            mx, my, mz, var = measured[p, j, 0], measured[p, j, 1], measured[p, j, 2], variance[p, j]
            seen = math.isfinite(mx) and math.isfinite(my) and math.isfinite(mz) and math.isfinite(var)
            rx, ry, rz = mx - x, my - y, mz - z
            # Further off, a joint starts afresh: the person was confused with someone else, found again
            # somewhere new, or relabelled (the joint lies where its mirror joint was predicted). A limb's
            # joint far off a body otherwise where predicted, and not where its mirror was, is a tracker's
            # bad guess (an inferred knee a metre out): the track goes on as predicted. A joint placed from
            # its parent is noisier still, and short of GUESS_RESET_M is smoothed as the guess it is.
            m = MIRROR[j]
            ox = mx - (position[p, m, 0] + velocity[p, m, 0] * step)
            oy = my - (position[p, m, 1] + velocity[p, m, 1] * step)
            oz = mz - (position[p, m, 2] + velocity[p, m, 2] * step)
            relabelled = not math.sqrt(ox * ox + oy * oy + oz * oz) > RESET_M and m != j
            noisy_guess = guessed[p, j] and steady and not relabelled and residual[j] <= GUESS_RESET_M
            correct = seen and (residual[j] <= RESET_M or noisy_guess)
            stray = seen and not correct and steady and m != j and not relabelled and p00 < _STRAY_VARIANCE_M2
            unseen = 0.0 if seen else unseen_s[p, j] + step
            lost = unseen > bridge_s[p]
            out_unseen_s[p, j] = unseen
            predicted[p, j] = not seen and not lost
            vx, vy, vz = velocity[p, j, 0], velocity[p, j, 1], velocity[p, j, 2]
            if correct:
                innovation = p00 + var
                gain_p, gain_v = p00 / innovation, p01 / innovation
                x, y, z = x + gain_p * rx, y + gain_p * ry, z + gain_p * rz
                vx, vy, vz = vx + gain_v * rx, vy + gain_v * ry, vz + gain_v * rz
                # Joseph-free update of the 2 x 2 covariance: P - K [P00 P01].
                p00, p01, p11 = p00 - gain_p * p00, p01 - gain_p * p01, p11 - gain_v * p01
            elif seen and not stray:
                # A fresh joint starts from its measurement, knowing nothing of its velocity.
                x, y, z, vx, vy, vz = mx, my, mz, 0.0, 0.0, 0.0
                p00, p01, p11 = var, 0.0, 1.0
            elif lost:
                x, y, z, vx, vy, vz = math.nan, math.nan, math.nan, 0.0, 0.0, 0.0
            out_position[p, j, 0], out_position[p, j, 1], out_position[p, j, 2] = x, y, z
            out_velocity[p, j, 0], out_velocity[p, j, 1], out_velocity[p, j, 2] = vx, vy, vz
            out_covariance[p, j, 0, 0], out_covariance[p, j, 0, 1] = p00, p01
            out_covariance[p, j, 1, 0], out_covariance[p, j, 1, 1] = p01, p11


@dataclass(frozen=True)
class OneEuroFilter:
    """Casiez et al.'s One Euro filter: smoothing that loosens as the joint speeds up."""

    min_cutoff_hz: float
    beta_s_m: float
    derivative_cutoff_hz: float = 1.0

    def update(
        self, tracks: Tracks, measured: np.ndarray, variance: np.ndarray, guessed: np.ndarray, dt_s: np.ndarray,
        bridge_s: np.ndarray
    ) -> tuple[Tracks, np.ndarray]:
        dt = np.maximum(dt_s, 1e-6)[:, None, None]
        seen = np.isfinite(measured).all(axis=-1)
        known = np.linalg.norm(measured - tracks.position, axis=-1) <= np.where(guessed, GUESS_RESET_M, RESET_M)
        known |= ~seen & np.isfinite(tracks.position).all(axis=-1)
        follow, restart, coast = (seen & known)[..., None], (seen & ~known)[..., None], (~seen & known)[..., None]
        raw_velocity = (measured - tracks.position) / dt
        velocity = np.where(follow, _smooth(tracks.velocity, raw_velocity, self.derivative_cutoff_hz, dt),
                            tracks.velocity)
        cutoff = self.min_cutoff_hz + self.beta_s_m * np.linalg.norm(velocity, axis=-1, keepdims=True)
        position = np.where(follow, _smooth(tracks.position, measured, cutoff, dt), tracks.position)
        position = np.where(restart, measured, position)
        velocity = np.where(restart, 0.0, velocity)
        position = np.where(coast, position + velocity * dt, position)
        updated = replace(tracks, position=position, velocity=velocity, unseen_s=tracks.unseen_s + dt[..., 0])
        return _settle(updated, seen, bridge_s)


def _smooth(previous: np.ndarray, new: np.ndarray, cutoff_hz: Any, dt: np.ndarray) -> np.ndarray:
    tau = 1.0 / (2.0 * np.pi * cutoff_hz)
    alpha = 1.0 / (1.0 + tau / dt)
    return previous + alpha * (new - previous)


@dataclass(frozen=True)
class PassThrough:
    """No filtering: the fused positions as they are, and no bridging."""

    def update(
        self, tracks: Tracks, measured: np.ndarray, variance: np.ndarray, guessed: np.ndarray, dt_s: np.ndarray,
        bridge_s: np.ndarray
    ) -> tuple[Tracks, np.ndarray]:
        return replace(tracks, position=measured.copy()), np.zeros(measured.shape[:2], dtype=bool)


FILTERS = ("kalman", "one-euro", "none")


def make_filter(settings: Any) -> JointFilter:
    """A filter as ``settings`` (a FusionSettings) choose."""
    if settings.filter == "kalman":
        return KalmanFilter(settings.kalman_acceleration_m_s2)
    if settings.filter == "one-euro":
        return OneEuroFilter(settings.one_euro_min_cutoff_hz, settings.one_euro_beta_s_m)
    if settings.filter == "none":
        return PassThrough()
    raise ConfigError(f"unknown filter {settings.filter!r}; expected one of {', '.join(FILTERS)}")
