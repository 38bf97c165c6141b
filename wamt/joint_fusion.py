"""Per joint, the views' values fused into one: time alignment, quality weights, outlier rejection, and the
inverse-variance weighted means of positions and rotations.

One compiled pass over people x joints x views: each joint takes a few dozen scalar steps per view, which
as array operations would cost more in numpy's per-call overhead than in arithmetic.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from .compiled import Kernel
from .merge import Views

__all__ = ["INFERRED_NOISE_FACTOR", "FusedJoints", "fuse_joints"]

# Noise assumed for a view with no sensor model (a node below), metres per axis.
_UNKNOWN_NOISE_M = 0.03
# Fixed per-joint offsets of skeleton trackers (metres per axis): they do not average out over time,
# only across views, so they bound how close to a view a good fused pose can be expected to lie.
_TRACKER_OFFSET_M = 0.025
#: How much noisier an inferred joint is than a seen one (standard deviation).
INFERRED_NOISE_FACTOR = 3.0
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


@Kernel
def _fuse(pos, rot, pconf, rconf, weights, ages, velocity, predicted, sensor_positions, sensor_axes,
          noise_m, noise_per_m2, quality, reject, sigmas,
          out_pos, out_var, out_conf, out_weight, out_rot, out_rconf):
    n_people, n_views, n_joints = pconf.shape
    # One person at a time, joints innermost (contiguous in memory). Unseen joints are zeros: they weigh
    # nothing in the sums, but NaN times nothing is NaN.
    xyz = np.empty((3, n_views, n_joints))
    variance = np.empty((n_views, n_joints))
    inverse = np.empty((n_views, n_joints))
    keep = np.empty((n_views, n_joints), dtype=np.bool_)
    close = np.empty((n_views, n_joints), dtype=np.bool_)
    reference = np.empty((3, n_joints))
    total = np.empty(n_joints)
    for p in range(n_people):
        _view_variances(pos, pconf, weights, velocity, ages, sensor_positions, sensor_axes, noise_m,
                        noise_per_m2, quality, p, xyz, variance, inverse, keep)
        if reject:
            reference[:] = predicted[:, p]
            # Without a prediction, the views' mean is the best guess of where they should agree.
            if not np.isfinite(reference).all():
                _weighted_mean(xyz, inverse, out_pos[p].T, total)
                for axis in range(3):
                    for j in range(n_joints):
                        if not math.isfinite(reference[axis, j]):
                            reference[axis, j] = out_pos[p, j, axis]
            _reject_outliers(xyz, variance, reference, sigmas, keep, close)
            for v in range(n_views):
                for j in range(n_joints):
                    inverse[v, j] *= keep[v, j]
        _weighted_mean(xyz, inverse, out_pos[p].T, total)
        for j in range(n_joints):
            out_var[p, j] = 1.0 / total[j] if total[j] > 0 else math.inf
            out_conf[p, j] = out_weight[p, j] = 0.0
        # Confidences, weights and inverse variances are finite and not negative.
        for v in range(n_views):
            for j in range(n_joints):
                if keep[v, j]:
                    out_conf[p, j] = max(out_conf[p, j], pconf[p, v, j])
                    out_weight[p, j] += weights[p, v, j]
        _mean_rotations(rot[p], rconf[p], keep, inverse, close, out_rot[p], out_rconf[p])


@numba.njit(cache=True)
def _view_variances(pos, conf, weights, velocity, ages, sensors, axes, noise_m, noise_per_m2, quality, p,
                    xyz, variance, inverse, seen):
    """Person p's joints as each view sees them (pos (3, people, views, joints)), brought forward by the
    view's age at the person's velocity into xyz (3, views, joints), zero where unseen; their expected
    variance per axis, metres squared (infinite where unseen), its inverse, and whether each is seen
    (conf > 0), all (views, joints). Indexed element by element: array slices in inner loops cost
    reference counting."""
    n_views, n_joints = seen.shape
    for v in range(n_views):
        age = ages[v]
        for j in range(n_joints):
            x = pos[0, p, v, j] + velocity[p, 0] * age
            y = pos[1, p, v, j] + velocity[p, 1] * age
            z = pos[2, p, v, j] + velocity[p, 2] * age
            if quality:
                ox, oy, oz = x - sensors[v, 0], y - sensors[v, 1], z - sensors[v, 2]
                depth_squared = ox * ox + oz * oz + oy * oy
                along = ox * axes[v, 0] + oz * axes[v, 2] + oy * axes[v, 1]
                cos_axis = along / max(math.sqrt(depth_squared), 1e-6)
                sigma = noise_m[v] + noise_per_m2[v] * depth_squared
                # Joints far off the sensor's axis sit near the edge of the depth image, where trackers are
                # worse: the noise grows by 1 + 2 (1 - cos), cos clipped to [0, 1].
                sigma *= min(max(cos_axis, 0.0), 1.0) * -2.0 + 3.0
                sigma = sigma if math.isfinite(sigma) else _UNKNOWN_NOISE_M
                sigma *= INFERRED_NOISE_FACTOR if conf[p, v, j] < 1.0 else 1.0
                var = (sigma * sigma + _TRACKER_OFFSET_M**2) / max(weights[p, v, j], 1e-9)
            else:
                var = _UNKNOWN_NOISE_M**2 / max(conf[p, v, j], 1e-3)
            is_seen = conf[p, v, j] > 0
            seen[v, j] = is_seen
            xyz[0, v, j] = x if is_seen else 0.0
            xyz[1, v, j] = y if is_seen else 0.0
            xyz[2, v, j] = z if is_seen else 0.0
            variance[v, j] = var if is_seen else math.inf
            inverse[v, j] = 1.0 / var if is_seen else 0.0


@numba.njit(cache=True)
def _reject_outliers(xyz, variance, reference, sigmas, keep, close):
    """Keep the seen views (keep, (views, joints)) within ``sigmas`` of their spread from the reference
    point (3, joints), or all of them where none is; close: (views, joints) room to work."""
    n_views, n_joints = keep.shape
    for v in range(n_views):
        for j in range(n_joints):
            dx = xyz[0, v, j] - reference[0, j]
            dy = xyz[1, v, j] - reference[1, j]
            dz = xyz[2, v, j] - reference[2, j]
            # The distance over three axes of the view's variance and the slack.
            gate = math.sqrt((variance[v, j] + _GATE_SLACK_M**2) * 3.0) * sigmas
            close[v, j] = keep[v, j] and math.sqrt(dx * dx + dz * dz + dy * dy) <= gate
    for j in range(n_joints):
        agreed = False
        for v in range(n_views):
            agreed |= close[v, j]
        if agreed:
            for v in range(n_views):
                keep[v, j] = close[v, j]


@numba.njit(cache=True)
def _weighted_mean(xyz, weights, mean, total):
    """The mean over views of xyz (3, views, joints) by weights (views, joints) into mean (3, joints), NaN
    where nothing weighs, and the weights' sum into total (joints,)."""
    n_views, n_joints = weights.shape
    total[:] = 0.0
    mean[:] = 0.0
    for v in range(n_views):
        for j in range(n_joints):
            total[j] += weights[v, j]
            for axis in range(3):
                mean[axis, j] += weights[v, j] * xyz[axis, v, j]
    for j in range(n_joints):
        for axis in range(3):
            mean[axis, j] = mean[axis, j] / total[j] if total[j] > 0 else math.nan


@numba.njit(cache=True)
def _mean_rotations(rot, rconf, keep, weights, usable, out, out_conf):
    """Weighted quaternion mean over the kept views (rot (views, joints, 4)) into out (joints, 4), NaN where
    no rotation is usable, with signs aligned to the most trusted view's, and its confidence into out_conf
    (joints,); usable: (views, joints) room to work."""
    n_views, n_joints = keep.shape
    anchor = np.full(n_joints, -1)
    out_conf[:] = 0.0
    for v in range(n_views):
        for j in range(n_joints):
            # A rotation missing where its confidence says it is there is left out.
            usable[v, j] = keep[v, j] and rconf[v, j] > 0 and math.isfinite(
                rot[v, j, 0] + rot[v, j, 1] + rot[v, j, 2] + rot[v, j, 3])
            if usable[v, j]:
                out_conf[j] = max(out_conf[j], rconf[v, j])
                if anchor[j] < 0 or weights[v, j] > weights[anchor[j], j]:
                    anchor[j] = v
    out[:] = 0.0
    for v in range(n_views):
        for j in range(n_joints):
            if usable[v, j] and weights[v, j] > 0:
                a = anchor[j]
                # q and -q are the same rotation: weigh each view's value on the anchor's side.
                dot = ((rot[v, j, 0] * rot[a, j, 0] + rot[v, j, 2] * rot[a, j, 2])
                       + (rot[v, j, 1] * rot[a, j, 1] + rot[v, j, 3] * rot[a, j, 3]))
                side = -weights[v, j] if dot < 0 else weights[v, j]
                for c in range(4):
                    out[j, c] += side * rot[v, j, c]
    for j in range(n_joints):
        norm = math.sqrt((out[j, 0] * out[j, 0] + out[j, 2] * out[j, 2])
                         + (out[j, 1] * out[j, 1] + out[j, 3] * out[j, 3]))
        for c in range(4):
            out[j, c] = out[j, c] / norm if norm > 1e-9 else math.nan
