"""Per joint, the views' values fused into one: time alignment, quality weights, outlier rejection, and the
inverse-variance weighted means of positions and rotations.

One compiled pass over people x joints x views: each joint takes a few dozen scalar steps per view, which
as array operations would cost more in numpy's per-call overhead than in arithmetic. The sums run in the
order numpy's array code sums them, so that results agree with it to the bit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from .merge import Views

__all__ = ["FusedJoints", "fuse_joints"]

# Noise assumed for a view with no sensor model (a node below), metres per axis.
_UNKNOWN_NOISE_M = 0.03
# Fixed per-joint offsets of skeleton trackers (metres per axis): they do not average out over time,
# only across views, so they bound how close to a view a good fused pose can be expected to lie.
_TRACKER_OFFSET_M = 0.025
_INFERRED_NOISE_FACTOR = 3.0
# A view's position is brought forward by at most this much time.
_MAX_ALIGN_S = 0.2
# Outlier gates allow for this much disagreement beyond the views' noise (metres per axis).
_GATE_SLACK_M = 0.05


@dataclass(frozen=True, slots=True)
class FusedJoints:
    """The fused value of every joint: positions (people, joints, 3) metres, NaN where no view weighs;
    variance (people, joints) per axis, metres squared, infinite there; confidence, weight (the kept
    views' weights summed) and rotation_confidence (people, joints); rotations (people, joints, 4), NaN
    where no view's rotation is usable."""

    positions: np.ndarray
    variance: np.ndarray
    confidence: np.ndarray
    weight: np.ndarray
    rotations: np.ndarray
    rotation_confidence: np.ndarray


def fuse_joints(
    views: Views, pos: np.ndarray, rotations: np.ndarray, pconf: np.ndarray, rconf: np.ndarray,
    velocity_m_s: np.ndarray, predicted: np.ndarray, now: float, *, time_align: bool, quality_weights: bool,
    reject_outliers: bool, outlier_sigmas: float
) -> FusedJoints:
    """Fuse the views (pos (3, people, views, joints) world metres, unmirrored; rotations (people, views,
    joints, 4); confidences (people, views, joints)) of people moving at velocity_m_s (people, 3), whose
    fused pose is expected at predicted (3, people, joints), NaN where unknown, at time ``now``.

    time_align: bring each view forward to ``now`` along the person's velocity (at most 0.2 s);
    quality_weights: weigh each view by its sensor model's noise at that distance and angle, else by
    confidence alone; reject_outliers: leave out views further than outlier_sigmas of their spread from
    the prediction (or, where there is none, from the views' mean), unless every view is."""
    _, n_people, n_views, n_joints = pos.shape
    out = FusedJoints(
        np.empty((n_people, n_joints, 3)), np.empty((n_people, n_joints)), np.empty((n_people, n_joints)),
        np.empty((n_people, n_joints)), np.empty((n_people, n_joints, 4)), np.empty((n_people, n_joints)),
    )
    ages = np.minimum(np.maximum(now - views.view_times, 0.0), _MAX_ALIGN_S) if time_align \
        else np.zeros(n_views)
    _fuse(pos, rotations, pconf, rconf, views.weights, ages, velocity_m_s, predicted,
          views.sensor_positions, views.sensor_axes, views.noise_m, views.noise_per_m2,
          quality_weights, reject_outliers, outlier_sigmas,
          out.positions, out.variance, out.confidence, out.weight, out.rotations, out.rotation_confidence)
    return out


@numba.njit(cache=True)
def _fuse(pos, rot, pconf, rconf, weights, ages, velocity, predicted, sensor_positions, sensor_axes,
          noise_m, noise_per_m2, quality, reject, sigmas,
          out_pos, out_var, out_conf, out_weight, out_rot, out_rconf):
    n_people, n_views, n_joints = pconf.shape
    # One joint's views at a time: its aligned position (3, views) and inverse variance (views,).
    xyz = np.zeros((3, n_views))
    inverse = np.zeros(n_views)
    variance = np.zeros(n_views)
    keep = np.zeros(n_views, dtype=np.bool_)
    close = np.zeros(n_views, dtype=np.bool_)
    reference, mean = np.zeros(3), np.zeros(3)
    for p in range(n_people):
        for j in range(n_joints):
            for v in range(n_views):
                if pconf[p, v, j] > 0:
                    for axis in range(3):
                        xyz[axis, v] = pos[axis, p, v, j] + velocity[p, axis] * ages[v]
                    variance[v] = _variance(xyz[:, v], pconf[p, v, j], weights[p, v, j], sensor_positions[v],
                                            sensor_axes[v], noise_m[v], noise_per_m2[v], quality)
                    inverse[v] = 1.0 / variance[v]
                    keep[v] = True
                else:
                    # Unseen joints as zeros: they weigh nothing in the sums, but NaN times nothing is NaN.
                    xyz[:, v] = 0.0
                    variance[v] = math.inf
                    inverse[v] = 0.0
                    keep[v] = False
            if reject:
                for axis in range(3):
                    reference[axis] = predicted[axis, p, j]
                # Without a prediction, the views' mean is the best guess of where they should agree.
                if not (math.isfinite(reference[0]) and math.isfinite(reference[1])
                        and math.isfinite(reference[2])):
                    _weighted_mean(xyz, inverse, mean)
                    for axis in range(3):
                        if not math.isfinite(reference[axis]):
                            reference[axis] = mean[axis]
                _reject_outliers(xyz, variance, reference, sigmas, keep, close)
                for v in range(n_views):
                    inverse[v] *= keep[v]
            total = _weighted_mean(xyz, inverse, out_pos[p, j])
            out_var[p, j] = 1.0 / total if total > 0 else math.inf
            # Confidences, weights and inverse variances are finite and not negative.
            best = count = 0.0
            for v in range(n_views):
                if keep[v]:
                    best = max(best, pconf[p, v, j])
                    count += weights[p, v, j]
            out_conf[p, j], out_weight[p, j] = best, count
            out_rconf[p, j] = _mean_rotation(rot, rconf, keep, inverse, p, j, close, out_rot[p, j])


@numba.njit(cache=True)
def _variance(xyz, conf, weight, sensor, axis, noise_m, noise_per_m2, quality):
    """Expected variance per axis of a view's joint at xyz (3,), metres squared."""
    if not quality:
        return _UNKNOWN_NOISE_M**2 / max(conf, 1e-3)
    ox, oy, oz = xyz[0] - sensor[0], xyz[1] - sensor[1], xyz[2] - sensor[2]
    depth_squared = ox * ox + oz * oz + oy * oy
    cos_axis = (ox * axis[0] + oz * axis[2] + oy * axis[1]) / max(math.sqrt(depth_squared), 1e-6)
    sigma = noise_m + noise_per_m2 * depth_squared
    # Joints far off the sensor's axis sit near the edge of the depth image, where trackers are worse:
    # the noise grows by 1 + 2 (1 - cos), cos clipped to [0, 1].
    sigma *= min(max(cos_axis, 0.0), 1.0) * -2.0 + 3.0
    if not math.isfinite(sigma):
        sigma = _UNKNOWN_NOISE_M
    if conf < 1.0:
        sigma *= _INFERRED_NOISE_FACTOR
    return (sigma * sigma + _TRACKER_OFFSET_M**2) / max(weight, 1e-9)


@numba.njit(cache=True)
def _reject_outliers(xyz, variance, reference, sigmas, keep, close):
    """Keep the seen views within ``sigmas`` of their spread from the reference point, or all of them when
    none is; close: (views,) room to work."""
    any_close = False
    for v in range(keep.size):
        close[v] = False
        if keep[v]:
            dx, dy, dz = xyz[0, v] - reference[0], xyz[1, v] - reference[1], xyz[2, v] - reference[2]
            # The distance over three axes of the view's variance and the slack.
            close[v] = math.sqrt(dx * dx + dz * dz + dy * dy) <= math.sqrt(
                (variance[v] + _GATE_SLACK_M**2) * 3.0) * sigmas
            any_close |= close[v]
    if any_close:
        keep[:] = close


@numba.njit(cache=True)
def _weighted_mean(xyz, weights, mean):
    """The mean of xyz (3, views) by weights (views,) into mean (3,), NaN where nothing weighs; returns the
    weights' sum."""
    total = 0.0
    for v in range(weights.size):
        total += weights[v]
    for axis in range(3):
        weighed = 0.0
        for v in range(weights.size):
            weighed += weights[v] * xyz[axis, v]
        mean[axis] = weighed / total if total > 0 else math.nan
    return total


@numba.njit(cache=True)
def _mean_rotation(rot, rconf, keep, weights, p, j, usable, out):
    """Weighted quaternion mean of joint j of person p over the kept views into out (4,), NaN where no
    rotation is usable, with signs aligned to the most trusted view's; returns its confidence. usable:
    (views,) room to work."""
    n_views = keep.size
    anchor = -1
    confidence = 0.0
    for v in range(n_views):
        q = rot[p, v, j]
        # A rotation missing where its confidence says it is there is left out.
        usable[v] = keep[v] and rconf[p, v, j] > 0 and math.isfinite(q[0] + q[1] + q[2] + q[3])
        if usable[v]:
            confidence = max(confidence, rconf[p, v, j])
            if anchor < 0 or weights[v] > weights[anchor]:
                anchor = v
    out[:] = 0.0
    for v in range(n_views):
        if usable[v] and weights[v] > 0:
            q, a = rot[p, v, j], rot[p, anchor, j]
            # q and -q are the same rotation: weigh each view's value on the anchor's side.
            side = -weights[v] if (q[0] * a[0] + q[2] * a[2]) + (q[1] * a[1] + q[3] * a[3]) < 0 else weights[v]
            for c in range(4):
                out[c] += side * q[c]
    norm = math.sqrt((out[0] * out[0] + out[2] * out[2]) + (out[1] * out[1] + out[3] * out[3]))
    if norm > 1e-9:
        out /= norm
    else:
        out[:] = np.nan
    return confidence
