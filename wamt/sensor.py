"""Depth-sensor models: field of view, skeleton range, noise, timing and failure of each preset."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["SensorModel", "SENSOR_MODELS", "sensor_model"]


@dataclass(frozen=True)
class SensorModel:
    """What a sensor and its skeleton tracker can see, how precisely, and when.

    Noise of a seen joint's position (standard deviation per axis, metres) is
    ``noise_m + noise_per_m2 * depth_m**2``, drawn anew every frame; on top, every joint of a tracked
    user has a fixed offset (standard deviation ``bias_m`` per axis) for as long as the tracker keeps
    that user. Inferred joints (at the edge of the view, or hidden) get ``inferred_noise_factor``
    times the noise. A frame shows the world ``latency_s`` before it is delivered; its timestamp is
    off the true instant by ``frame_jitter_s`` (standard deviation); ``drop_rate`` of the frames never
    arrive.
    """

    name: str
    fov_h_deg: float
    fov_v_deg: float
    range_min_m: float
    range_max_m: float
    noise_m: float
    noise_per_m2: float
    rotation_noise_deg: float
    bias_m: float
    latency_s: float
    frame_jitter_s: float = 0.003
    drop_rate: float = 0.01
    inferred_margin_deg: float = 6.0
    inferred_noise_factor: float = 3.0
    rate_hz: float = 30.0

    def covers(self, points_s: np.ndarray, margin_deg: float = 0.0) -> np.ndarray:
        """(...) whether sensor-frame points (..., 3) (+Z the view direction) lie in the field of view
        (widened by margin_deg on every side) and the skeleton range."""
        depth = points_s[..., 2]
        in_front = depth > 1e-6
        safe = np.where(in_front, depth, 1e-6)
        az = np.degrees(np.abs(np.arctan2(points_s[..., 0], safe)))
        el = np.degrees(np.abs(np.arctan2(points_s[..., 1], safe)))
        in_range = (depth >= self.range_min_m) & (depth <= self.range_max_m)
        return (in_front & in_range & (az <= self.fov_h_deg / 2 + margin_deg)
                & (el <= self.fov_v_deg / 2 + margin_deg))


# Field of view, skeleton range and latency from the sensors' specifications and published measurements
# (Kinect v1 ~90 ms, v2 ~60 ms from motion to skeleton). Noise levels are of the order reported for
# skeleton joints, not raw depth: Kinect v1's grows with the square of depth, the time-of-flight sensors'
# are flatter; skeleton joints of these trackers sit a few centimetres off the anatomical joints.
SENSOR_MODELS: dict[str, SensorModel] = {
    m.name: m
    for m in (
        SensorModel("kinect-v1", 57.0, 43.0, 0.8, 4.0, 0.008, 0.0025, 4.0, 0.020, 0.090),
        SensorModel("kinect-v2", 70.0, 60.0, 0.5, 4.5, 0.006, 0.0010, 3.0, 0.025, 0.060),
        SensorModel("azure-kinect-nfov", 75.0, 65.0, 0.5, 3.9, 0.005, 0.0008, 2.5, 0.015, 0.070),
        SensorModel("azure-kinect-wfov", 120.0, 120.0, 0.25, 2.2, 0.006, 0.0015, 2.5, 0.015, 0.070),
    )
}


def sensor_model(name: str) -> SensorModel:
    """The preset of that name; KeyError lists the known ones."""
    try:
        return SENSOR_MODELS[name]
    except KeyError:
        raise KeyError(f"unknown sensor model {name!r}; models are: {', '.join(SENSOR_MODELS)}") from None
