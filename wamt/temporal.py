"""Temporal filters over people's joints: smooth the fused positions and bridge short gaps.

The filters work on the joints of many people at once: :class:`Tracks` holds their state as
(people, joints, ...) arrays, and a filter turns the tracks, one measurement per joint and each person's
time step into new tracks. Per joint the tracks keep how long ago it was last measured: a joint without
a measurement is predicted for up to ``bridge_s`` and then given up. A measurement further than
``RESET_M`` from the prediction restarts its joint: the person has been confused with someone else, or
was found again somewhere new, and smoothing towards it would only lag.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any, Protocol

import numpy as np

from .errors import ConfigError
from .joints import N_JOINTS

__all__ = ["Tracks", "JointFilter", "KalmanFilter", "OneEuroFilter", "PassThrough", "make_filter", "FILTERS",
           "RESET_M", "TRACK_DEFAULTS"]

RESET_M = 0.5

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
        self, tracks: Tracks, measured: np.ndarray, variance: np.ndarray, dt_s: np.ndarray, bridge_s: float
    ) -> tuple[Tracks, np.ndarray]:
        """New tracks after each person's ``dt_s`` (P,), and (P, J) where the value is a prediction.

        measured: (P, J, 3) metres, NaN where not measured; variance: (P, J) metres^2 per axis.
        """
        ...


def _settle(tracks: Tracks, seen: np.ndarray, bridge_s: float) -> tuple[Tracks, np.ndarray]:
    """Give up joints unseen for longer than bridge_s; the tracks and which values are predictions."""
    unseen = np.where(seen, 0.0, tracks.unseen_s)
    lost = unseen > bridge_s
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
        self, tracks: Tracks, measured: np.ndarray, variance: np.ndarray, dt_s: np.ndarray, bridge_s: float
    ) -> tuple[Tracks, np.ndarray]:
        dt = np.maximum(dt_s, 0.0)
        position = tracks.position + tracks.velocity * dt[:, None, None]
        p00, p01, p11 = _propagate(tracks.covariance, dt, self.acceleration_m_s2**2)
        seen = np.isfinite(measured).all(axis=-1) & np.isfinite(variance)
        residual = measured - position
        # The norm as np.linalg.norm takes it, without its checks. Further off, a joint starts afresh.
        correct = seen & (np.sqrt((residual * residual).sum(axis=-1)) <= RESET_M)
        fresh = seen ^ correct
        var = np.where(seen, variance, 1.0)
        innovation = p00 + var
        # The gains where a measurement corrects the joint; zero leaves the rest as predicted.
        gain_p, gain_v = p00 / innovation * correct, p01 / innovation * correct
        residual = np.where(correct[..., None], residual, 0.0)
        position += gain_p[..., None] * residual
        velocity = tracks.velocity + gain_v[..., None] * residual
        # Joseph-free update of the 2 x 2 covariance: P - K [P00 P01].
        c01 = p01 - gain_p * p01
        covariance = np.stack((p00 - gain_p * p00, c01, c01, p11 - gain_v * p01), -1)
        if fresh.any():
            # A fresh joint starts from its measurement, knowing nothing of its velocity.
            position[fresh], velocity[fresh] = measured[fresh], 0.0
            covariance[fresh] = (0.0, 0.0, 0.0, 1.0)
            covariance[fresh, 0] = var[fresh]
        covariance = covariance.reshape(*covariance.shape[:-1], 2, 2)
        updated = Tracks(position, velocity, tracks.unseen_s + dt[:, None], covariance)
        return _settle(updated, seen, bridge_s)


def _propagate(covariance: np.ndarray, dt: np.ndarray, q: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """F P F^T + Q for F = [[1, dt], [0, 1]]: the covariance's (P, J) entries 00, 01 and 11."""
    dt = dt[:, None]
    c00, c01, c11 = covariance[..., 0, 0], covariance[..., 0, 1], covariance[..., 1, 1]
    squared = dt * dt
    p00 = c00 + 2.0 * dt * c01 + squared * c11 + q * dt**3 / 3.0
    p01 = c01 + dt * c11 + q * squared / 2.0
    p11 = c11 + q * dt
    return p00, p01, p11


@dataclass(frozen=True)
class OneEuroFilter:
    """Casiez et al.'s One Euro filter: smoothing that loosens as the joint speeds up."""

    min_cutoff_hz: float
    beta_s_m: float
    derivative_cutoff_hz: float = 1.0

    def update(
        self, tracks: Tracks, measured: np.ndarray, variance: np.ndarray, dt_s: np.ndarray, bridge_s: float
    ) -> tuple[Tracks, np.ndarray]:
        dt = np.maximum(dt_s, 1e-6)[:, None, None]
        seen = np.isfinite(measured).all(axis=-1)
        known = np.linalg.norm(measured - tracks.position, axis=-1) <= RESET_M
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
        self, tracks: Tracks, measured: np.ndarray, variance: np.ndarray, dt_s: np.ndarray, bridge_s: float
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
