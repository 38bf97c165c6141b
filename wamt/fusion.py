"""Strategy ``wamt``: quality-weighted, robust, mirror-aware, time-aligned and filtered per-joint fusion.

Each part can be switched off in :class:`FusionSettings` (and so in a rig's ``[merge]`` table), so that
``wamt eval`` can show what each one is worth:

1. *unmirror*: a tracker that sees a person from behind reports left and right swapped. A view is taken
   to be mirrored when its labels disagree with where the person's toes point, with the way the person
   walks, and with the previous fused pose; the decision has hysteresis per cell and user.
2. *time_align*: views are brought to the newest view's time with the person's fused velocity.
3. *quality_weights*: each view weighs by the inverse of its expected variance: the sensor model's noise
   at that distance, larger off the sensor's axis and for inferred joints.
4. *reject_outliers*: a view further from the predicted pose than a few of its standard deviations is
   left out, unless every view is.
5. *filter*: a constant-velocity Kalman filter per joint (or a One Euro filter), which also bridges short
   gaps with its prediction, reported with a low confidence.
6. *skeleton_profile*: bone lengths learned over the first confident seconds of a person hold the merged
   pose's bones to those lengths.
7. *refine_calibration*: each cell's calibration error against the reference cell (the rig's master)
   is learned from the joints both see, and undone (:mod:`wamt.refinement`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import quaternion
from .joints import MIRROR, N_JOINTS, PARENTS, joint_index
from .merge import Merged, Views
from .refinement import CalibrationRefiner
from .table import KeyedTable, pair_keys
from .temporal import TRACK_DEFAULTS, Tracks, make_filter

__all__ = ["FusionSettings", "WamtFusion", "PersonProfile"]

_UP = np.array([0.0, 1.0, 0.0])
_HALF_TURN = quaternion.from_axis_angle(_UP, math.pi)
_LEFT = np.array([joint_index(n) for n in ("left_hip", "left_shoulder")])
_RIGHT = np.array([joint_index(n) for n in ("right_hip", "right_shoulder")])
_ANKLES = np.array([joint_index(n) for n in ("left_ankle", "right_ankle")])
_FEET = np.array([joint_index(n) for n in ("left_foot", "right_foot")])
_LIMBS = np.array([i for i, m in enumerate(MIRROR) if m != i])
_LIMBS_BOTH_WAYS = np.concatenate((_LIMBS, MIRROR[_LIMBS]))
# Where each limb's mirror sits within _LIMBS.
_LIMB_MIRROR = np.searchsorted(_LIMBS, MIRROR[_LIMBS])
_LIMBS_TWICE = np.concatenate((_LIMBS, _LIMBS))
_WAIST = joint_index("waist")
_BONE_CHILD = np.flatnonzero(PARENTS >= 0)
_BONE_PARENT = PARENTS[_BONE_CHILD]
# Noise assumed for a view with no sensor model (a node below), metres per axis.
_UNKNOWN_NOISE_M = 0.03
# Fixed per-joint offsets of skeleton trackers (metres per axis): they do not average out over time,
# only across views, so they bound how close to a view a good fused pose can be expected to lie.
_TRACKER_OFFSET_M = 0.025
_INFERRED_NOISE_FACTOR = 3.0
_MAX_SPEED_M_S = 4.0
# Weights of the mirror cues: toes, walking direction, previous fused pose.
_CUE_WEIGHTS = np.array([2.0, 1.0, 0.25])


@dataclass(frozen=True)
class FusionSettings:
    """Which parts of the fusion run, and their parameters."""

    unmirror: bool = True
    time_align: bool = True
    quality_weights: bool = True
    reject_outliers: bool = True
    outlier_sigmas: float = 3.5
    filter: str = "kalman"
    kalman_acceleration_m_s2: float = 5.0
    one_euro_min_cutoff_hz: float = 1.5
    one_euro_beta_s_m: float = 4.0
    bridge_s: float = 0.5
    skeleton_profile: bool = True
    profile_seconds: float = 2.0
    refine_calibration: bool = True
    forget_after_s: float = 2.0


@dataclass(frozen=True)
class PersonProfile:
    """A person's skeleton, learned from their first confident seconds: bone lengths (bones,) metres,
    NaN for bones never seen confidently; None while still learning."""

    bone_lengths_m: np.ndarray | None


_BONES = _BONE_CHILD.size
# Per person, kept from merge to merge (rows of a KeyedTable by global id).
_PERSON_DEFAULTS = {
    "last_s": -math.inf,
    # The waist's smoothed velocity (at most a sprinter's): views moved along a velocity that answered
    # quickly to them would feed back into it.
    "velocity_m_s": np.zeros(3),
    **TRACK_DEFAULTS,
    "profile_started_s": math.nan,
    "bone_lengths_m": np.full(_BONES, math.nan),
    "learned": False,
}
# Per (cell, the cell's user id): the mirror decision and its smoothed evidence.
_VIEW_DEFAULTS = {
    "score": 0.0, "mirrored": False, "known": False, "last_s": -math.inf, "merges": 0,
    # The limbs as the cell labelled them last time, world metres: to see the labels jump.
    "limbs": np.full((_LIMBS.size, 3), math.nan),
}
# How much of a view's mirror score carries over to the next merge (while its labels are steady, and
# otherwise), and the score a label jump sets.
_SCORE_MEMORY = 0.3
_STEADY_MEMORY = 0.9
_JUMP_SCORE = 0.5
# Labels jump (or stay) when the limbs lie at least _JUMP_MIN_M (mean, m) closer to last time's with
# left and right exchanged (as labelled), and at most _JUMP_RATIO of the other distance.
_JUMP_MIN_M = 0.08
_JUMP_RATIO = 0.55
_JUMP_MIN_JOINTS = 6
_STEADY_MAX_M = 0.12
_SETTLE_MERGES = 5


class WamtFusion:
    """The ``wamt`` strategy: keeps per-person filters and per-view mirror decisions between merges."""

    def __init__(self, settings: FusionSettings | None = None, reference: frozenset[str] = frozenset()) -> None:
        self.settings = settings or FusionSettings()
        self._filter = make_filter(self.settings)
        self._people = KeyedTable(_PERSON_DEFAULTS)
        self._views = KeyedTable(_VIEW_DEFAULTS)
        self._cell_codes: dict[str, int] = {}
        self._samples: dict[int, list[np.ndarray]] = {}
        refine = self.settings.refine_calibration and reference
        self._refiner = CalibrationRefiner(reference) if refine else None

    @property
    def profiles(self) -> dict[int, PersonProfile]:
        """The skeleton profile of every person being tracked, by global id (to hand down the tree)."""
        columns = self._people.columns
        return {
            int(pid): PersonProfile(lengths.copy() if learned else None)
            for pid, lengths, learned in zip(self._people.keys, columns["bone_lengths_m"], columns["learned"])
        }

    def __call__(self, views: Views) -> Merged:
        s = self.settings
        now = float(np.max(views.view_times)) if views.view_times.size else views.time
        self._forget(now)
        rows = self._people.rows(views.person_ids)
        person = {name: column[rows] for name, column in self._people.columns.items()}
        known = np.isfinite(person["last_s"])
        dt_s = np.where(known, now - person["last_s"], 0.0)
        tracks = Tracks(person["position"], person["velocity"], person["unseen_s"], person["covariance"])
        velocity = person["velocity_m_s"]
        predicted = tracks.predict(dt_s)
        positions, rotations = views.positions, views.rotations
        pconf, rconf = views.position_confidence, views.rotation_confidence
        if s.unmirror:
            mirrored = self._mirrored(views, velocity, predicted, now)
            positions, rotations, pconf, rconf = _unmirror(mirrored, positions, rotations, pconf, rconf)
        if self._refiner is not None:
            self._refiner.learn(positions, pconf >= 1.0, views.view_cells)
            positions = self._refiner.correct(positions, views.view_cells)
        if s.time_align:
            positions = _align(positions, views.view_times, now, velocity)
        variance = _variance(views, positions, pconf, s.quality_weights)
        keep = pconf > 0
        if s.reject_outliers:
            keep &= _consistent(positions, variance, predicted, keep, s.outlier_sigmas)
        fused, fused_var, fused_conf, count = _weighted_mean(positions, variance, pconf, keep, views.weights)
        fused_rot, fused_rconf = _mean_rotations(rotations, rconf, keep, variance)
        tracks, bridged = self._filter.update(tracks, fused, fused_var, dt_s, s.bridge_s)
        fused, fused_conf = tracks.position, np.where(bridged, 0.25, fused_conf)
        self._store(rows, tracks, _followed(velocity, tracks), now)
        if s.skeleton_profile:
            fused = self._hold_bones(rows, fused, fused_conf, now)
        return Merged(fused, fused_rot, fused_conf, fused_rconf, count)

    def _store(self, rows: np.ndarray, tracks: Tracks, velocity_m_s: np.ndarray, now: float) -> None:
        columns = self._people.columns
        columns["position"][rows] = tracks.position
        columns["velocity"][rows] = tracks.velocity
        columns["unseen_s"][rows] = tracks.unseen_s
        columns["covariance"][rows] = tracks.covariance
        columns["velocity_m_s"][rows] = velocity_m_s
        columns["last_s"][rows] = now

    def _forget(self, now: float) -> None:
        horizon = now - self.settings.forget_after_s
        alive = self._people.columns["last_s"] >= horizon
        for pid in self._people.keys[~alive]:
            self._samples.pop(int(pid), None)
        self._people.keep(alive)
        self._views.keep(self._views.columns["last_s"] >= horizon)

    def _mirrored(self, views: Views, velocity: np.ndarray, predicted: np.ndarray, now: float) -> np.ndarray:
        """(people, views) bool: which views report a person with left and right swapped."""
        evidence = _mirror_evidence(views.positions, velocity, predicted)
        person, view = np.nonzero(views.local_ids >= 0)
        codes = np.array([self._cell_codes.setdefault(c, len(self._cell_codes)) for c in views.view_cells],
                         dtype=np.int64)
        rows = self._views.rows(pair_keys(codes[view], views.local_ids[person, view]))
        c = self._views.columns
        seen = evidence[person, view]
        limbs = views.positions[person, view][:, _LIMBS]
        was = c["mirrored"][rows]
        # A tracker that changes its mind swaps the labels of the whole body from one frame to the next.
        # Where its limbs are clear enough to tell, that jump (or its absence) is surer than any single
        # frame's cues: the decision flips with a jump, and otherwise keeps to its course.
        jumped, steady = _label_continuity(limbs, c["limbs"][rows])
        # A view new to the merge decides on its first frames' cues alone, which may mislead at first.
        memory = np.where(steady & (c["merges"][rows] >= _SETTLE_MERGES), _STEADY_MEMORY, _SCORE_MEMORY)
        score = np.where(c["known"][rows], memory * c["score"][rows] + (1 - memory) * seen, seen)
        # Hysteresis: flip only on clear evidence, so noise cannot make a view flicker.
        now_mirrored = np.where(was, score < 0.2, score < -0.2)
        now_mirrored = np.where(jumped, ~was, now_mirrored)
        score = np.where(jumped, np.where(now_mirrored, -_JUMP_SCORE, _JUMP_SCORE), score)
        c["score"][rows], c["mirrored"][rows], c["known"][rows], c["last_s"][rows] = score, now_mirrored, True, now
        c["limbs"][rows] = limbs
        c["merges"][rows] += 1
        mirrored = np.zeros(views.local_ids.shape, dtype=bool)
        mirrored[person, view] = now_mirrored
        return mirrored

    def _hold_bones(self, rows: np.ndarray, fused: np.ndarray, conf: np.ndarray, now: float) -> np.ndarray:
        columns = self._people.columns
        learned = columns["learned"][rows]
        out = fused.copy()
        if learned.any():
            out[learned] = _hold_bone_lengths(fused[learned], columns["bone_lengths_m"][rows[learned]])
        if not learned.all():
            self._learn(rows[~learned], fused[~learned], conf[~learned], now)
        return out

    def _learn(self, rows: np.ndarray, pose: np.ndarray, conf: np.ndarray, now: float) -> None:
        """Collect the bone lengths of people still learning their profile; settle it after a while."""
        columns = self._people.columns
        lengths = np.linalg.norm(pose[:, _BONE_CHILD] - pose[:, _BONE_PARENT], axis=-1)
        seen = (conf[:, _BONE_CHILD] >= 1.0) & (conf[:, _BONE_PARENT] >= 1.0)
        columns["profile_started_s"][rows] = np.where(
            np.isnan(columns["profile_started_s"][rows]), now, columns["profile_started_s"][rows])
        for row, sample in zip(rows, np.where(seen, lengths, np.nan)):
            samples = self._samples.setdefault(int(self._people.keys[row]), [])
            samples.append(sample)
            if now - columns["profile_started_s"][row] >= self.settings.profile_seconds:
                columns["bone_lengths_m"][row] = _median_lengths(np.stack(samples))
                columns["learned"][row] = True
                del self._samples[int(self._people.keys[row])]


def _label_continuity(limbs: np.ndarray, previous: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(n,) whether views' limbs (n, limbs, 3) match their previous labelling (n, limbs, 3) far better
    with left and right exchanged (jumped), or far better as labelled (steady); neither when unclear."""
    as_is = _norm(limbs - previous)
    swapped = _norm(limbs[:, _LIMB_MIRROR] - previous)
    both = np.isfinite(as_is) & np.isfinite(swapped)
    count = both.sum(axis=-1)
    as_is = np.where(both, as_is, 0.0).sum(axis=-1) / np.maximum(count, 1)
    swapped = np.where(both, swapped, 0.0).sum(axis=-1) / np.maximum(count, 1)
    enough = count >= _JUMP_MIN_JOINTS
    jumped = enough & (as_is - swapped >= _JUMP_MIN_M) & (swapped <= _JUMP_RATIO * as_is)
    # Steady also needs the limbs close to last time: far from the sensor, noise hides a jump.
    steady = enough & (swapped - as_is >= _JUMP_MIN_M) & (as_is <= _JUMP_RATIO * swapped)
    steady &= as_is <= _STEADY_MAX_M
    return jumped, steady


def _followed(velocity_m_s: np.ndarray, tracks: Tracks) -> np.ndarray:
    """(P, 3) the people's smoothed velocity after the waist's filtered velocity of this merge."""
    waist_known = np.isfinite(tracks.position[:, _WAIST]).all(axis=-1, keepdims=True)
    v = np.where(waist_known, np.nan_to_num(tracks.velocity[:, _WAIST]), 0.0)
    speed = np.linalg.norm(v, axis=-1, keepdims=True)
    v = np.where(speed <= _MAX_SPEED_M_S, v, v * (_MAX_SPEED_M_S / np.maximum(speed, 1e-9)))
    return 0.85 * velocity_m_s + 0.15 * v


def _median_lengths(samples: np.ndarray) -> np.ndarray:
    """(bones,) median of (samples, bones) lengths; bones never seen confidently stay free (NaN)."""
    known = np.isfinite(samples).any(axis=0)
    lengths = np.full(known.shape, np.nan)
    lengths[known] = np.nanmedian(samples[:, known], axis=0)
    return lengths


def _mirror_evidence(pos: np.ndarray, velocity: np.ndarray, previous: np.ndarray) -> np.ndarray:
    """(people, views) in [-1, 1]: > 0 where a view's left and right look right, < 0 where swapped.

    pos: the views' (people, views, joints, 3); velocity: (people, 3) m/s; previous: (people, joints, 3)
    the predicted fused pose, NaN where unknown."""
    across = _nanmean(pos[:, :, _LEFT] - pos[:, :, _RIGHT], axis=2)
    facing = np.stack((-across[..., 2], across[..., 0]), axis=-1)
    toes = _nanmean(pos[:, :, _FEET] - pos[:, :, _ANKLES], axis=2)[..., [0, 2]]
    cues = [_cosine(facing, toes)]
    ground = velocity[:, [0, 2]]
    walking = np.linalg.norm(ground, axis=-1, keepdims=True) > 0.4
    cues.append(np.where(walking, _cosine(facing, np.broadcast_to(ground[:, None], facing.shape)), np.nan))
    previous = previous[:, None]
    # The limbs' distances from the previous pose as labelled and with left and right swapped, at once.
    distance = _norm(pos[:, :, _LIMBS_BOTH_WAYS] - previous[:, :, _LIMBS_TWICE])
    as_is, swapped = _nanmean(distance.reshape(*distance.shape[:2], 2, _LIMBS.size), axis=-1).transpose(2, 0, 1)
    cues.append(2.0 * (swapped - as_is) / np.maximum(swapped + as_is, 1e-6))
    stacked = np.clip(np.stack(cues), -1.0, 1.0)
    # The toes are the surest cue: a tracker swaps the labels, but the feet still point where the person
    # faces. The previous pose counts least, since it carries any earlier mistake forward.
    weights = np.where(np.isfinite(stacked), _CUE_WEIGHTS[:, None, None], 0.0)
    total = weights.sum(axis=0)
    return np.where(total > 0, np.nansum(stacked * weights, axis=0) / np.maximum(total, 1e-9), 0.0)


def _norm(v: np.ndarray) -> np.ndarray:
    """Length of the vectors (..., 3); np.linalg.norm costs more in checks than in sums at these sizes."""
    return np.sqrt(np.einsum("...k,...k->...", v, v))


def _nanmean(values: np.ndarray, axis: int) -> np.ndarray:
    """Mean over ``axis`` of the finite values, NaN where there are none (without numpy's warning)."""
    finite = np.isfinite(values)
    count = finite.sum(axis=axis)
    total = np.where(finite, values, 0.0).sum(axis=axis)
    return np.where(count > 0, total / np.maximum(count, 1), np.nan)


def _cosine(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    norms = _norm(a) * _norm(b)
    return np.einsum("...k,...k->...", a, b) / np.where(norms > 1e-9, norms, np.nan)


def _unmirror(
    mirrored: np.ndarray, pos: np.ndarray, rot: np.ndarray, pconf: np.ndarray, rconf: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    if not mirrored.any():
        return pos, rot, pconf, rconf
    m = mirrored[..., None]
    unturned = quaternion.multiply(quaternion.conjugate(_HALF_TURN), rot[:, :, MIRROR])
    return (
        np.where(m[..., None], pos[:, :, MIRROR], pos),
        np.where(m[..., None], unturned, rot),
        np.where(m, pconf[:, :, MIRROR], pconf),
        np.where(m, rconf[:, :, MIRROR], rconf),
    )


def _align(pos: np.ndarray, times: np.ndarray, now: float, velocity: np.ndarray) -> np.ndarray:
    """Move each view forward to ``now`` along the person's fused velocity (people, 3) (at most 0.2 s)."""
    age = np.clip(now - times, 0.0, 0.2)
    return pos + velocity[:, None, None, :] * age[None, :, None, None]


def _variance(views: Views, pos: np.ndarray, conf: np.ndarray, quality: bool) -> np.ndarray:
    """(people, views, joints) expected variance per axis of each view's joint, metres squared."""
    if not quality:
        return np.where(conf > 0, _UNKNOWN_NOISE_M**2 / np.maximum(conf, 1e-3), np.inf)
    offset = pos - views.sensor_positions[None, :, None, :]
    depth = _norm(offset)
    cos_axis = np.einsum("pvjk,vk->pvj", offset, views.sensor_axes) / np.maximum(depth, 1e-6)
    sigma = views.noise_m[None, :, None] + views.noise_per_m2[None, :, None] * depth**2
    # Joints far off the sensor's axis sit near the edge of the depth image, where trackers are worse.
    sigma = sigma * (1.0 + 2.0 * (1.0 - np.clip(cos_axis, 0.0, 1.0)))
    sigma = np.where(np.isfinite(sigma), sigma, _UNKNOWN_NOISE_M)
    sigma = np.where(conf < 1.0, sigma * _INFERRED_NOISE_FACTOR, sigma)
    variance = sigma**2 + _TRACKER_OFFSET_M**2
    variance = variance / np.maximum(views.weights, 1e-9)
    return np.where(conf > 0, variance, np.inf)


def _consistent(
    pos: np.ndarray, var: np.ndarray, predicted: np.ndarray, keep: np.ndarray, sigmas: float
) -> np.ndarray:
    """(people, views, joints) bool: views close enough to the prediction (all, where no view is)."""
    reference = np.where(np.isfinite(predicted)[:, None], predicted[:, None], np.nan)
    fallback, _, _, _ = _weighted_mean(pos, var, keep.astype(float), keep, np.ones(keep.shape))
    reference = np.where(np.isfinite(reference), reference, fallback[:, None])
    distance = _norm(pos - reference)
    gate = sigmas * np.sqrt(3.0 * (var + 0.05**2))
    close = keep & (distance <= gate)
    nobody = ~close.any(axis=1, keepdims=True)
    return close | (nobody & keep)


def _weighted_mean(
    pos: np.ndarray, var: np.ndarray, conf: np.ndarray, keep: np.ndarray, weights: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Inverse-variance mean over views: positions (P, J, 3), variance (P, J), confidence, sensor count."""
    w = np.where(keep, 1.0 / var, 0.0)
    total = w.sum(axis=1)
    safe = np.where(total > 0, total, 1.0)
    mean = np.einsum("pvj,pvjk->pjk", w, np.nan_to_num(pos)) / safe[..., None]
    mean = np.where((total > 0)[..., None], mean, np.nan)
    confidence = np.where(keep, conf, 0.0).max(axis=1, initial=0.0)
    count = np.where(keep, weights, 0.0).sum(axis=1)
    return mean, np.where(total > 0, 1.0 / safe, np.inf), confidence, count


def _mean_rotations(
    rot: np.ndarray, conf: np.ndarray, keep: np.ndarray, var: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Weighted quaternion mean over views (signs aligned to the most trusted view), and confidence."""
    usable = keep & (conf > 0) & np.isfinite(rot).all(axis=-1)
    if rot.shape[1] == 0:
        return np.full((rot.shape[0], N_JOINTS, 4), np.nan), np.zeros((rot.shape[0], N_JOINTS))
    w = np.where(usable, 1.0 / var, 0.0)
    q = np.where(usable[..., None], rot, 0.0)
    anchor = np.take_along_axis(q, np.argmax(w, axis=1)[:, None, :, None], axis=1)[:, 0]
    # q and -q are the same rotation: weigh each view's value on the anchor's side.
    w = np.where(np.einsum("pvjk,pjk->pvj", q, anchor) < 0, -w, w)
    total = np.einsum("pvj,pvjk->pjk", w, q)
    norm = np.sqrt(np.einsum("pjk,pjk->pj", total, total))[..., None]
    mean = np.where(norm > 1e-9, total / np.where(norm > 1e-9, norm, 1.0), np.nan)
    return mean, np.where(usable, conf, 0.0).max(axis=1)


# Bone ends as a (bones, joints) matrix: a bone's shift moves its parent by +1 and its child by -1 of it.
_INCIDENCE = np.zeros((_BONES, N_JOINTS))
_INCIDENCE[np.arange(_BONES), _BONE_PARENT] = 1.0
_INCIDENCE[np.arange(_BONES), _BONE_CHILD] = -1.0


def _hold_bone_lengths(pose: np.ndarray, lengths: np.ndarray, iterations: int = 3) -> np.ndarray:
    """Move the ends of every bone towards its profile length, half each, a few rounds at once.

    pose: (people, joints, 3) metres; lengths: (people, bones) metres, NaN for a free bone."""
    known = np.isfinite(pose).all(axis=-1, keepdims=True)
    # Unknown joints as zeros, so that the matrix products below do not spread NaN to other bones.
    out = np.where(known, pose, 0.0)
    valid = (known[:, _BONE_CHILD, 0] & known[:, _BONE_PARENT, 0]) & np.isfinite(lengths)
    counts = np.maximum(valid.astype(float) @ np.abs(_INCIDENCE), 1.0)[..., None]
    for _ in range(iterations):
        bone = -(_INCIDENCE @ out)
        length = _norm(bone)
        stretch = np.where(valid & (length > 1e-6), 0.5 * (length - lengths) / np.maximum(length, 1e-6), 0.0)
        out = out + (_INCIDENCE.T @ (bone * stretch[..., None])) / counts
    return np.where(known, out, np.nan)
