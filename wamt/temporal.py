"""Temporal filters over a person's joints: smooth the fused positions and bridge short gaps.

Both filters work on (joints, 3) positions at once and keep, per joint, how long ago it was last
measured: a joint without a measurement is predicted for up to ``bridge_s`` and then given up. A
measurement further than ``RESET_M`` from the prediction restarts its joint: the person has been
confused with someone else, or was found again somewhere new, and smoothing towards it would only lag.
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np

from .errors import ConfigError
from .joints import N_JOINTS

__all__ = ["JointFilter", "KalmanFilter", "OneEuroFilter", "PassThrough", "make_filter", "FILTERS", "RESET_M"]

RESET_M = 0.5


class JointFilter(Protocol):
    def update(
        self, measured: np.ndarray, variance: np.ndarray, dt: float, bridge_s: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """Filtered (joints, 3) positions after ``dt`` s, and (joints,) where the value is a prediction.

        measured: (joints, 3) metres, NaN where not measured; variance: (joints,) metres^2 per axis.
        """
        ...

    def predict(self, dt: float) -> np.ndarray:
        """(joints, 3) where the joints should be ``dt`` s after the last update, NaN if unknown."""
        ...


class _Tracked:
    """What both filters keep per joint: position, velocity, and time since the last measurement."""

    def __init__(self) -> None:
        self.position = np.full((N_JOINTS, 3), np.nan)
        self.velocity = np.zeros((N_JOINTS, 3))
        self.unseen_s = np.full(N_JOINTS, np.inf)

    def predict(self, dt: float) -> np.ndarray:
        return self.position + self.velocity * max(dt, 0.0)

    def _settle(self, seen: np.ndarray, bridge_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Give up joints unseen for longer than bridge_s; the positions and which are predictions."""
        self.unseen_s[seen] = 0.0
        lost = self.unseen_s > bridge_s
        self.position[lost] = np.nan
        self.velocity[lost] = 0.0
        return self.position.copy(), ~seen & ~lost


class KalmanFilter(_Tracked):
    """Constant velocity per joint and axis, with white acceleration noise (m/s^2 per sqrt(s))."""

    def __init__(self, acceleration_m_s2: float) -> None:
        super().__init__()
        self.q = acceleration_m_s2**2
        self.covariance = np.zeros((N_JOINTS, 2, 2))

    def update(
        self, measured: np.ndarray, variance: np.ndarray, dt: float, bridge_s: float
    ) -> tuple[np.ndarray, np.ndarray]:
        dt = max(dt, 0.0)
        self.position = self.predict(dt)
        self.covariance = _propagate(self.covariance, dt, self.q)
        self.unseen_s += dt
        seen = np.isfinite(measured).all(axis=-1) & np.isfinite(variance)
        fresh = seen & ~(np.linalg.norm(measured - self.position, axis=-1) <= RESET_M)
        self._start(fresh, measured, variance)
        self._correct(seen & ~fresh, measured, variance)
        return self._settle(seen, bridge_s)

    def _start(self, joints: np.ndarray, measured: np.ndarray, variance: np.ndarray) -> None:
        self.position[joints] = measured[joints]
        self.velocity[joints] = 0.0
        self.covariance[joints] = 0.0
        self.covariance[joints, 0, 0] = variance[joints]
        self.covariance[joints, 1, 1] = 1.0

    def _correct(self, joints: np.ndarray, measured: np.ndarray, variance: np.ndarray) -> None:
        p = self.covariance[joints]
        innovation = p[:, 0, 0] + variance[joints]
        gain_p = p[:, 0, 0] / innovation
        gain_v = p[:, 1, 0] / innovation
        residual = measured[joints] - self.position[joints]
        self.position[joints] += gain_p[:, None] * residual
        self.velocity[joints] += gain_v[:, None] * residual
        gain = np.stack((gain_p, gain_v), axis=-1)
        self.covariance[joints] = p - gain[:, :, None] * p[:, None, 0, :]


def _propagate(covariance: np.ndarray, dt: float, q: float) -> np.ndarray:
    transition = np.array([[1.0, dt], [0.0, 1.0]])
    noise = q * np.array([[dt**3 / 3.0, dt**2 / 2.0], [dt**2 / 2.0, dt]])
    return transition @ covariance @ transition.T + noise


class OneEuroFilter(_Tracked):
    """Casiez et al.'s One Euro filter: smoothing that loosens as the joint speeds up."""

    def __init__(self, min_cutoff_hz: float, beta_s_m: float, derivative_cutoff_hz: float = 1.0) -> None:
        super().__init__()
        self.min_cutoff_hz = min_cutoff_hz
        self.beta_s_m = beta_s_m
        self.derivative_cutoff_hz = derivative_cutoff_hz

    def update(
        self, measured: np.ndarray, variance: np.ndarray, dt: float, bridge_s: float
    ) -> tuple[np.ndarray, np.ndarray]:
        dt = max(dt, 1e-6)
        self.unseen_s += dt
        seen = np.isfinite(measured).all(axis=-1)
        known = np.linalg.norm(measured - self.position, axis=-1) <= RESET_M
        known |= ~seen & np.isfinite(self.position).all(axis=-1)
        raw_velocity = (measured - self.position) / dt
        self.velocity = np.where((seen & known)[:, None], _smooth(
            self.velocity, raw_velocity, self.derivative_cutoff_hz, dt), self.velocity)
        cutoff = self.min_cutoff_hz + self.beta_s_m * np.linalg.norm(self.velocity, axis=-1, keepdims=True)
        smoothed = _smooth(self.position, measured, cutoff, dt)
        self.position = np.where((seen & known)[:, None], smoothed, self.position)
        self.position = np.where((seen & ~known)[:, None], measured, self.position)
        self.velocity = np.where((seen & ~known)[:, None], 0.0, self.velocity)
        self.position = np.where((~seen & known)[:, None], self.position + self.velocity * dt, self.position)
        return self._settle(seen, bridge_s)


def _smooth(previous: np.ndarray, new: np.ndarray, cutoff_hz: Any, dt: float) -> np.ndarray:
    tau = 1.0 / (2.0 * np.pi * cutoff_hz)
    alpha = 1.0 / (1.0 + tau / dt)
    return previous + alpha * (new - previous)


class PassThrough:
    """No filtering: the fused positions as they are, and no bridging."""

    def __init__(self) -> None:
        self.position = np.full((N_JOINTS, 3), np.nan)

    def predict(self, dt: float) -> np.ndarray:
        return self.position.copy()

    def update(
        self, measured: np.ndarray, variance: np.ndarray, dt: float, bridge_s: float
    ) -> tuple[np.ndarray, np.ndarray]:
        self.position = measured.copy()
        return measured.copy(), np.zeros(N_JOINTS, dtype=bool)


FILTERS = ("kalman", "one-euro", "none")


def make_filter(settings: Any) -> JointFilter:
    """A new filter as ``settings`` (a FusionSettings) choose."""
    if settings.filter == "kalman":
        return KalmanFilter(settings.kalman_acceleration_m_s2)
    if settings.filter == "one-euro":
        return OneEuroFilter(settings.one_euro_min_cutoff_hz, settings.one_euro_beta_s_m)
    if settings.filter == "none":
        return PassThrough()
    raise ConfigError(f"unknown filter {settings.filter!r}; expected one of {', '.join(FILTERS)}")
