"""Depth-sensor models: field of view, skeleton range and noise of each supported preset."""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["SensorModel", "SENSOR_MODELS", "sensor_model"]


@dataclass(frozen=True)
class SensorModel:
    """What a sensor and its skeleton tracker can see and how precisely.

    Joint position noise (standard deviation, metres) is ``noise_m + noise_per_m2 * depth_m**2`` for
    seen joints; inferred joints get ``inferred_noise_factor`` times that.
    """

    name: str
    fov_h_deg: float
    fov_v_deg: float
    range_min_m: float
    range_max_m: float
    noise_m: float
    noise_per_m2: float
    rotation_noise_deg: float
    inferred_margin_deg: float = 6.0
    inferred_noise_factor: float = 3.0
    rate_hz: float = 30.0


# Field of view and skeleton range from the sensors' specifications; noise levels are of the order
# reported for skeleton joints (not raw depth): Kinect v1 error grows with the square of depth, the
# time-of-flight sensors are flatter.
SENSOR_MODELS: dict[str, SensorModel] = {
    m.name: m
    for m in (
        SensorModel("kinect-v1", 57.0, 43.0, 0.8, 4.0, 0.008, 0.0025, 4.0),
        SensorModel("kinect-v2", 70.0, 60.0, 0.5, 4.5, 0.006, 0.0010, 3.0),
        SensorModel("azure-kinect-nfov", 75.0, 65.0, 0.5, 3.9, 0.005, 0.0008, 2.5),
        SensorModel("azure-kinect-wfov", 120.0, 120.0, 0.25, 2.2, 0.006, 0.0015, 2.5),
    )
}


def sensor_model(name: str) -> SensorModel:
    """The preset of that name; KeyError lists the known ones."""
    try:
        return SENSOR_MODELS[name]
    except KeyError:
        raise KeyError(f"unknown sensor model {name!r}; models are: {', '.join(SENSOR_MODELS)}") from None
