"""What the simulator's own model predicts, for tests that check fused output against the truth."""

from __future__ import annotations

import numpy as np

from wamt.joints import joint_index
from wamt.sensor import sensor_model
from wamt.simulation import Simulation, facing_cosine, observe

__all__ = ["single_view_median_error_m", "unmirrored"]

_TORSO = joint_index("torso")


def single_view_median_error_m(model: str, depth_m: float) -> float:
    """Median 3-D error of one seen joint of one sensor at that depth: the chi(3) median, 1.538 sigma,
    of the frame noise and the tracker's fixed per-joint offset together."""
    m = sensor_model(model)
    sigma = np.hypot(m.noise_m + m.noise_per_m2 * depth_m**2, m.bias_m)
    return float(1.538 * sigma)


def unmirrored(sim: Simulation, times_s: np.ndarray) -> np.ndarray:
    """(frames,) bool: no sensor that sees the (first) person's torso has them turned away from it (even
    partly) at that time, so no view can be left/right mirrored (an error scored by ``wamt eval``)."""
    ok = np.ones(len(times_s), dtype=bool)
    for k, t in enumerate(times_s):
        truth, _ = sim.world.ground_truth(t)
        for cell in sim.cells:
            sensor_p = cell.world_from_sensor.inverse().apply_points(truth)
            seen = observe(cell.model, sensor_p)[0][0, _TORSO] > 0
            if seen and facing_cosine(truth[:1], cell.world_from_sensor.translation)[0] < 0.0:
                ok[k] = False
    return ok
