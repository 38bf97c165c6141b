"""Strategy ``wamt``: quality-weighted, robust, mirror-aware, time-aligned and filtered per-joint fusion.

Each part can be switched off in :class:`FusionSettings` (and so in a rig's ``[merge]`` table), so that
``wamt eval`` can show what each one is worth:

1. *unmirror*: a tracker that sees a person from behind reports left and right swapped. A view is taken
   to be mirrored when its labels disagree with where the person's toes point, with the way the knees
   bend, with the way the person walks, and with the previous fused pose (which counts for much in a
   view that joins others settled on their labels); the decision has hysteresis per cell and user. Views
   of a node below (no sensor model behind them) come unmirrored already.
2. *time_align*: views are brought to the newest view's time with the person's fused velocity.
3. *quality_weights*: each view weighs by the inverse of its expected variance: the sensor model's noise
   at that distance, larger off the sensor's axis and for inferred joints.
4. *reject_outliers*: a view further from the predicted pose than a few of its standard deviations is
   left out, unless every view is.
5. *filter*: a constant-velocity Kalman filter per joint (or a One Euro filter), which also bridges short
   gaps with its prediction, reported with a low confidence. A person no view holds at all moves on as
   one body with the waist, the limbs relaxing towards a stance symmetric about the body's midplane.
6. *skeleton_profile*: bone lengths learned over the first confident seconds of a person hold the merged
   pose's bones to those lengths.
7. *refine_calibration*: each cell's calibration error against the reference cell (the rig's master)
   is learned from the joints both see, and undone (:mod:`wamt.refinement`).
8. *complete_skeleton*: a joint no view holds, whose parent is there, is placed a bone's length (the
   profile's, else the rest pose's) from that parent, turned as the parent's rotation turns the rest
   pose: a guess for rigs that need every joint (feet below a near sensor's view, say), which the filter
   smooths as a noisy measurement, reported with confidence 0.1 and weight 0.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from . import quaternion
from .joints import MIRROR, N_JOINTS, PARENTS, REST_OFFSETS_M, joint_index
from .kinematics import depths
from .merge import Merged, Views
from .refinement import CalibrationRefiner
from .table import CellCodes, KeyedTable, pair_keys
from .temporal import TRACK_DEFAULTS, Tracks, make_filter

__all__ = ["FusionSettings", "WamtFusion"]

_UP = np.array([0.0, 1.0, 0.0])
_ALONG_FLOOR = np.array([1.0, 0.0, 1.0])
_HALF_TURN = quaternion.from_axis_angle(_UP, math.pi)
_LEFT = np.array([joint_index(n) for n in ("left_hip", "left_shoulder")])
_RIGHT = np.array([joint_index(n) for n in ("right_hip", "right_shoulder")])
_ANKLES = np.array([joint_index(n) for n in ("left_ankle", "right_ankle")])
_FEET = np.array([joint_index(n) for n in ("left_foot", "right_foot")])
_LIMBS = np.array([i for i, m in enumerate(MIRROR) if m != i])
# (x, z) -> (-z, x) on the floor: from the line across the body (left less right) to where it faces.
_TURN_LEFT = np.array([[-1.0], [1.0]])
# The limbs as labelled, then with left and right exchanged.
_LIMBS_BOTH_WAYS = np.concatenate((_LIMBS, MIRROR[_LIMBS]))
_KNEES = np.array([joint_index(n) for n in ("left_knee", "right_knee")])
# Each foot and each side's hip and shoulder, then what they are measured from: the ankles, the other
# side's hip and shoulder; then the knees.
_SIDES = np.concatenate((_FEET, _LEFT, _ANKLES, _RIGHT, _KNEES))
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
# Weights of the mirror cues: toes, walking direction, previous fused pose, knees.
_CUE_WEIGHTS = np.array([2.0, 1.0, 0.25, 1.0])
# The previous fused pose's weight for a view that joins views settled on their labels: that pose is
# theirs, not the joining view's own, and surer than any one frame's toes.
_JOINING_WEIGHT = 4.0
# A knee this far in front of the point halfway from hip to ankle (bent by about 15 degrees) is a sure cue.
_KNEE_BEND_M = 0.05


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
    complete_skeleton: bool = True
    forget_after_s: float = 2.0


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
    "score": 0.0, "mirrored": False, "last_s": -math.inf, "merges": 0,
    # The limbs as the cell labelled them last time, (axes, limbs) world metres, and their noise variance
    # relative to a seen joint's: to see the labels jump.
    "limbs": np.full((3, _LIMBS.size), math.nan), "limb_noise": np.ones(_LIMBS.size),
}
# What a merge reads of each person's state.
_TRACKED = ("last_s", "velocity_m_s", "position", "velocity", "unseen_s", "covariance")
# How much of a view's mirror score carries over to the next merge (while its labels are steady, and
# otherwise), and the score a label jump sets.
_SCORE_MEMORY = 0.3
_STEADY_MEMORY = 0.9
_JUMP_SCORE = 0.5
# Labels jump (or stay) when the limbs' squared distances to last time's, each over its expected noise,
# sum to at most _JUMP_RATIO of the other labelling's with left and right exchanged (as labelled).
_JUMP_RATIO = 0.8
_JUMP_MIN_JOINTS = 6
_SETTLE_MERGES = 5
# Evidence clearer than this (the cues agree) keeps at most this share of a view's old score.
_SURE_EVIDENCE = 0.8
_SURE_MEMORY = 0.5
# How fast the limbs of a person no view holds relax towards a symmetric stance: a walker's feet change
# places every step (about 0.3 s), so the gait phase held goes wrong within a fraction of that.
_RELAX_S = 0.1
_WALKING_M_S = 1.0
# How fast a person no view holds slows down.
_COAST_S = 0.5


class WamtFusion:
    """The ``wamt`` strategy: keeps per-person filters and per-view mirror decisions between merges."""

    def __init__(self, settings: FusionSettings | None = None, reference: frozenset[str] = frozenset()) -> None:
        self.settings = settings or FusionSettings()
        self._filter = make_filter(self.settings)
        self._people = KeyedTable(_PERSON_DEFAULTS)
        self._views = KeyedTable(_VIEW_DEFAULTS)
        self._codes = CellCodes()
        # Per merge, the ids (n,) of the people still learning their profile and their bone lengths (n, bones),
        # NaN where not seen confidently.
        self._samples: list[tuple[np.ndarray, np.ndarray]] = []
        refine = self.settings.refine_calibration and reference
        self._refiner = CalibrationRefiner(reference) if refine else None

    def skeleton_profiles(self) -> dict[int, np.ndarray]:
        """The learned skeleton of every person tracked who has one: global id -> bone lengths (bones,)
        metres, NaN for a bone never seen confidently (what a node hands down the tree)."""
        learned = self._people.columns["learned"]
        lengths = self._people.columns["bone_lengths_m"][learned]
        return {int(pid): person for pid, person in zip(self._people.keys[learned], lengths)}

    def adopt_profiles(self, profiles: Mapping[int, np.ndarray]) -> int:
        """Hold the people with these ids to these bone lengths from now on (learned by a node above,
        from more views); how many of them are tracked here."""
        ids = np.fromiter(profiles, dtype=np.int64, count=len(profiles))
        rows = self._people.find(ids)
        tracked = rows >= 0
        if tracked.any():
            columns = self._people.columns
            columns["bone_lengths_m"][rows[tracked]] = np.stack([profiles[int(i)] for i in ids[tracked]])
            columns["learned"][rows[tracked]] = True
            self._drop_samples(ids[tracked])
        return int(tracked.sum())

    def __call__(self, views: Views) -> Merged:
        s = self.settings
        now = float(views.view_times.max()) if views.view_times.size else views.time
        self._forget(now)
        rows = self._people.rows(views.person_ids)
        person = {name: self._people.columns[name][rows] for name in _TRACKED}
        dt_s = np.where(np.isfinite(person["last_s"]), now - person["last_s"], 0.0)
        tracks = Tracks(person["position"], person["velocity"], person["unseen_s"], person["covariance"])
        # Positions are component-major from here on, (3, people, views, joints) and (3, people, joints):
        # sums over the axes are sums of planes, and (people, views, joints) masks broadcast along the first
        # axis. pos is the merge's own copy, changed in place.
        predicted = _by_axis(tracks.predict(dt_s))
        # Someone back after more than a gap the filter bridges may have turned or stopped meanwhile: their
        # old pose and velocity would misplace their views and mislead the mirror decision.
        velocity = person["velocity_m_s"]
        back = dt_s > s.bridge_s
        if back.any():
            velocity = np.where(back[:, None], 0.0, velocity)
            predicted[:, back] = np.nan
        pos = _by_axis(views.positions)
        rotations, pconf, rconf = views.rotations, views.position_confidence, views.rotation_confidence
        # A node below sends its people unmirrored already (no sensor model stands behind its views).
        if s.unmirror and np.isfinite(views.noise_m).any():
            mirrored = self._mirrored(views, pos, velocity, predicted, now)
            rotations, pconf, rconf = _unmirror(mirrored, pos, rotations, pconf, rconf)
        if self._refiner is not None:
            as_given = pos.transpose(1, 2, 3, 0)
            self._refiner.learn(as_given, pconf >= 1.0, views.view_cells)
            self._refiner.correct(as_given, views.view_cells, out=as_given)
        if s.time_align:
            _align(pos, views.view_times, now, velocity)
        seen = pconf > 0
        variance = _variance(views, pos, pconf, seen, s.quality_weights)
        # Unseen joints as zeros: they weigh nothing in the sums below, but NaN times nothing is NaN.
        np.copyto(pos, 0.0, where=~seen)
        inverse = 1.0 / variance
        keep = seen
        if s.reject_outliers:
            keep = _consistent(pos, variance, inverse, predicted, seen, s.outlier_sigmas)
            inverse = inverse * keep
        fused, fused_var = _weighted_mean(pos, inverse)
        # Confidences, weights and inverse variances are finite and not negative: masks multiply them.
        fused_conf = (pconf * keep).max(axis=1, initial=0.0)
        count = (views.weights * keep).sum(axis=1)
        fused_rot, fused_rconf = _mean_rotations(rotations, rconf, keep, inverse)
        measured = _by_point(fused)
        if s.complete_skeleton:
            lengths = self._people.columns["bone_lengths_m"][rows]
            measured, fused_conf, fused_var = _complete(
                measured, fused_conf, fused_var, fused_rot, fused_rconf, lengths)
        unseen = np.isnan(measured[..., 0]).all(axis=1)
        if unseen.any():
            tracks = _as_one_body(tracks, unseen, dt_s)
        tracks, bridged = self._filter.update(tracks, measured, fused_var, dt_s, s.bridge_s)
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
        if not alive.all():
            self._drop_samples(self._people.keys[~alive])
        self._people.keep(alive)
        self._views.keep(self._views.columns["last_s"] >= horizon)

    def _mirrored(
        self, views: Views, pos: np.ndarray, velocity: np.ndarray, predicted: np.ndarray, now: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """The (person, view) index pairs of the views that report a person with left and right swapped.

        pos: (3, people, views, joints) the views' positions; predicted: (3, people, joints) the fused pose
        expected now, NaN where unknown; velocity: (people, 3) m/s."""
        pair = np.flatnonzero(views.local_ids >= 0)
        n_people, n_views, n_joints = pos.shape[1:]
        person, view = np.divmod(pair, n_views)
        rows = self._views.rows(pair_keys(self._codes(views.view_cells)[view], views.local_ids.ravel()[pair]))
        c = self._views.columns
        # Joints of the seen (person, view) pairs as (3, joints, pairs): the pairs last, for long inner loops.
        # The limbs are (3, as labelled or exchanged, limbs, pairs), and measured from the predicted pose's.
        flat, at = pos.reshape(3, -1), pair * n_joints
        both_ways = _LIMBS_BOTH_WAYS[:, None] + at
        limbs = np.take(flat, both_ways, axis=1).reshape(3, 2, _LIMBS.size, at.size)
        expected = np.take(predicted.reshape(3, -1), _LIMBS[:, None] + person * n_joints, axis=1)
        sides = np.take(flat, _SIDES[:, None] + at, axis=1)
        # The limbs' noise variance, as labelled and exchanged, relative to a seen joint's at that depth.
        noise = np.where(np.take(views.position_confidence, both_ways) < 1.0, _INFERRED_NOISE_FACTOR**2, 1.0)
        noise = noise.reshape(2, _LIMBS.size, at.size)
        was, merges = c["mirrored"][rows], c["merges"][rows]
        # A view back after more than a gap the filter bridges starts afresh: the person may have turned.
        away = now - c["last_s"][rows] > self.settings.bridge_s
        if away.any():
            was, merges = was & ~away, np.where(away, 0, merges)
        settled = merges >= _SETTLE_MERGES
        others = np.bincount(person, weights=settled, minlength=n_people)[person] - settled
        seen = _mirror_evidence(sides, velocity[person], _distance(limbs, expected[:, None]),
                                ~settled & (others > 0))
        # A tracker that changes its mind swaps the labels of the whole body from one frame to the next.
        # Where its limbs are clear enough to tell, that jump (or its absence) is surer than any single
        # frame's cues: the decision flips with a jump, and otherwise keeps to its course.
        last = np.ascontiguousarray(c["limbs"][rows].transpose(1, 2, 0))
        if away.any():
            last[:, :, away] = np.nan
        squared = _squared_distance(limbs, last[:, None])
        jumped, steady = _label_continuity(squared, noise + c["limb_noise"][rows].T)
        # A view new to the merge decides on its first frames' cues alone, which may mislead at first.
        memory = np.where(steady & settled, _STEADY_MEMORY, _SCORE_MEMORY)
        # Clear evidence (the cues agree) moves the score at least halfway: a tracker may turn its labels
        # while the person is side-on, where no jump shows, and the cues then say so frame after frame.
        memory = np.where(np.abs(seen) > _SURE_EVIDENCE, np.minimum(memory, _SURE_MEMORY), memory)
        score = np.where(merges > 0, memory * c["score"][rows] + (1 - memory) * seen, seen)
        # Hysteresis: flip only on clear evidence, so noise cannot make a view flicker.
        mirrored = np.where(jumped, ~was, score < np.where(was, 0.2, -0.2))
        if jumped.any():
            score = np.where(jumped, np.where(mirrored, -_JUMP_SCORE, _JUMP_SCORE), score)
        c["score"][rows], c["mirrored"][rows], c["last_s"][rows] = score, mirrored, now
        c["merges"][rows], c["limbs"][rows] = merges + 1, limbs[:, 0].transpose(2, 0, 1)
        c["limb_noise"][rows] = noise[0].T
        return person[mirrored], view[mirrored]

    def _hold_bones(self, rows: np.ndarray, fused: np.ndarray, conf: np.ndarray, now: float) -> np.ndarray:
        columns = self._people.columns
        learned = columns["learned"][rows]
        if learned.all():
            return _hold_bone_lengths(fused, columns["bone_lengths_m"][rows])
        if not learned.any():
            self._learn(rows, fused, conf, now)
            return fused
        self._learn(rows[~learned], fused[~learned], conf[~learned], now)
        out = fused.copy()
        out[learned] = _hold_bone_lengths(fused[learned], columns["bone_lengths_m"][rows[learned]])
        return out

    def _learn(self, rows: np.ndarray, pose: np.ndarray, conf: np.ndarray, now: float) -> None:
        """Collect the bone lengths of people still learning their profile; settle it after a while."""
        columns = self._people.columns
        # The norm as np.linalg.norm takes it, without its checks.
        lengths = np.sqrt(np.square(pose[:, _BONE_CHILD] - pose[:, _BONE_PARENT]).sum(axis=-1))
        sure = conf >= 1.0
        seen = sure[:, _BONE_CHILD] & sure[:, _BONE_PARENT]
        started = columns["profile_started_s"][rows]
        started = np.where(np.isnan(started), now, started)
        columns["profile_started_s"][rows] = started
        ids = self._people.keys[rows]
        self._samples.append((ids, np.where(seen, lengths, np.nan)))
        due = now - started >= self.settings.profile_seconds
        if due.any():
            columns["bone_lengths_m"][rows[due]] = _median_lengths(*self._logged(), ids[due])
            columns["learned"][rows[due]] = True
            self._drop_samples(ids[due])

    def _logged(self) -> tuple[np.ndarray, np.ndarray]:
        """Every collected sample: the person's id (n,) and bone lengths (n, bones)."""
        ids, lengths = zip(*self._samples)
        return np.concatenate(ids), np.concatenate(lengths)

    def _drop_samples(self, ids: np.ndarray) -> None:
        if self._samples:
            logged_ids, logged = self._logged()
            kept = ~np.isin(logged_ids, ids)
            self._samples = [(logged_ids[kept], logged[kept])]


def _label_continuity(squared: np.ndarray, noise: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(n,) whether views' limbs match their previous labelling far better with left and right exchanged
    (jumped), or far better as labelled (steady); neither when unclear. squared: (2, limbs, n) squared
    metres from the previous labelling, as labelled and exchanged; noise: (2, limbs, n) the variance of
    each difference, relative to the sensor's noise at that depth (which cancels in the comparison)."""
    both = np.isfinite(squared).all(axis=0)
    count = both.sum(axis=0)
    # Near a sensor's range limit inferred joints are noise mostly: weighed by their noise, the seen
    # joints tell a jump from noise even there.
    as_is, swapped = np.where(both, squared / noise, 0.0).sum(axis=1)
    enough = count >= _JUMP_MIN_JOINTS
    jumped = enough & (swapped < _JUMP_RATIO * as_is)
    steady = enough & (as_is < _JUMP_RATIO * swapped)
    return jumped, steady


def _as_one_body(tracks: Tracks, unseen: np.ndarray, dt_s: np.ndarray) -> Tracks:
    """The tracks with the ``unseen`` people (P,), of whom no view holds a joint, moving as one body with
    their waist, their limbs relaxing towards a stance symmetric about the body's midplane: what a walker
    whose gait phase is no longer known most likely looks like (fully at a walking pace, not at all
    standing). Each joint's own velocity would turn and stretch the body within a few frames."""
    position, velocity = tracks.position.copy(), tracks.velocity.copy()
    offsets = position[unseen] - position[unseen, _WAIST:_WAIST + 1]
    # The body's left-right axis along the floor, from its hips and shoulders.
    across = (offsets[:, _LEFT] - offsets[:, _RIGHT]).sum(axis=1) * _ALONG_FLOOR
    width = np.sqrt((across * across).sum(axis=-1, keepdims=True))
    across = np.divide(across, width, out=np.full(across.shape, np.nan), where=width > 1e-9)
    mirrored = offsets[:, MIRROR]
    mirrored -= 2.0 * (mirrored * across[:, None]).sum(axis=-1, keepdims=True) * across[:, None]
    target = 0.5 * (offsets + mirrored)
    target = np.where(np.isfinite(target), target, offsets)
    # Only a moving body's limbs swing through phases no longer known: someone standing keeps their pose.
    walk = tracks.velocity[unseen, _WAIST, ::2]
    pace = np.minimum(np.sqrt((walk * walk).sum(axis=-1)) / _WALKING_M_S, 1.0)
    share = (1.0 - np.exp(-np.maximum(dt_s[unseen], 0.0) / _RELAX_S)) * np.where(np.isfinite(pace), pace, 0.0)
    position[unseen] = position[unseen, _WAIST:_WAIST + 1] + offsets + share[:, None, None] * (target - offsets)
    # Along the floor, slowing down: a walker's bob would lift the body, and someone out of every tracker's
    # sight has as likely stopped or turned as walked on.
    coast = np.exp(-np.maximum(dt_s[unseen], 0.0) / _COAST_S)[:, None] * _ALONG_FLOOR
    velocity[unseen] = velocity[unseen, _WAIST:_WAIST + 1] * coast[:, None]
    return Tracks(position, velocity, tracks.unseen_s, tracks.covariance)


def _followed(velocity_m_s: np.ndarray, tracks: Tracks) -> np.ndarray:
    """(P, 3) the people's smoothed velocity after the waist's filtered velocity of this merge."""
    v = tracks.velocity[:, _WAIST]
    v = np.where(np.isfinite(tracks.position[:, _WAIST]).all(axis=-1, keepdims=True) & np.isfinite(v), v, 0.0)
    speed = np.sqrt((v * v).sum(axis=-1, keepdims=True))
    if not (speed <= _MAX_SPEED_M_S).all():
        v = np.where(speed <= _MAX_SPEED_M_S, v, v * (_MAX_SPEED_M_S / np.maximum(speed, 1e-9)))
    return 0.85 * velocity_m_s + 0.15 * v


def _median_lengths(ids: np.ndarray, samples: np.ndarray, of: np.ndarray) -> np.ndarray:
    """(people, bones) the median of the samples (n, bones) of each of the people ``of``, by their ids (n,);
    bones never seen confidently stay free (NaN)."""
    mine = np.isin(ids, of)
    by_id = np.argsort(of)
    person = by_id[np.searchsorted(of, ids[mine], sorter=by_id)]
    order = np.argsort(person, kind="stable")
    person, samples = person[order], samples[mine][order]
    counts = np.bincount(person, minlength=of.size)
    # Each person's samples in a row, padded with NaN, which the median passes over.
    padded = np.full((of.size, counts.max(), samples.shape[1]), np.nan)
    padded[person, np.arange(person.size) - np.repeat(np.cumsum(counts) - counts, counts)] = samples
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # the all-NaN median of a bone never seen
        return np.nanmedian(padded, axis=1)


def _mirror_evidence(
    sides: np.ndarray, velocity: np.ndarray, distance: np.ndarray, joining: np.ndarray
) -> np.ndarray:
    """(n,) in [-1, 1]: > 0 where a view's left and right look right, < 0 where swapped.

    sides: (3, 10, n) world metres, each foot and each side's hip and shoulder, then the ankles and the
    other side's hip and shoulder, then the knees; velocity: (n, 3) the person's, m/s; distance: (2, limbs,
    n) metres of the limbs from the predicted fused pose as labelled and with left and right swapped, NaN
    where unknown; joining: (n,) views new to a person whom other views settled on their labels see."""
    # Along the floor (x, z), foot less ankle on each side and left less right hip and shoulder, averaged:
    # where the toes point, and the line across the body.
    offsets = (sides[::2, :4] - sides[::2, 4:8]).reshape(2, 2, 2, sides.shape[-1])
    towards = _mean_of_pair(offsets[:, :, 0], offsets[:, :, 1])
    facing = towards[::-1, 1] * _TURN_LEFT
    # The facing against where the toes point and where the person walks, (x and z, 2, n), at once.
    towards[:, 1] = velocity[:, ::2].T
    lengths = _norm(towards)
    facing_m = _norm(facing)
    norms = facing_m * lengths
    cues = np.empty((4, facing.shape[1]))
    # Knees bend forwards, whichever labels a tracker gives the legs: how far each knee lies in front of
    # the point halfway from its hip to its ankle (thigh and shin are about as long), along the floor.
    bent = sides[::2, 8:10] - 0.5 * (sides[::2, 2:7:4] + sides[::2, 4:6])
    forward = _dot(bent, facing[:, None])
    cues[3] = _mean_of_pair(forward[0], forward[1])
    cues[3] /= np.where(facing_m > 1e-9, facing_m * _KNEE_BEND_M, np.nan)
    np.divide(_dot(facing[:, None], towards), np.where(norms > 1e-9, norms, np.nan), out=cues[:2])
    cues[1] = np.where(lengths[1] > 0.4, cues[1], np.nan)
    as_is, swapped = _mean_known(distance)
    cues[2] = 2.0 * (swapped - as_is) / np.maximum(swapped + as_is, 1e-6)
    np.minimum(np.maximum(cues, -1.0, out=cues), 1.0, out=cues)
    # The toes are the surest cue: a tracker swaps the labels, but the feet still point where the person
    # faces. The previous pose counts least, since it carries any earlier mistake forward, unless it
    # comes from other views.
    known = np.isfinite(cues)
    weights = np.where(known, _CUE_WEIGHTS[:, None], 0.0)
    weights[2] = np.where(joining & known[2], _JOINING_WEIGHT, weights[2])
    # Where no cue is known, nothing weighs and the evidence is 0.
    return (np.where(known, cues, 0.0) * weights).sum(axis=0) / np.maximum(weights.sum(axis=0), 1e-9)


def _by_axis(a: np.ndarray) -> np.ndarray:
    """(..., k) -> a component-major copy (k, ...)."""
    return np.ascontiguousarray(a.transpose(a.ndim - 1, *range(a.ndim - 1)))


def _by_point(a: np.ndarray) -> np.ndarray:
    """(k, ...) component-major -> a copy (..., k)."""
    return np.ascontiguousarray(a.transpose(*range(1, a.ndim), 0))


def _norm(v: np.ndarray) -> np.ndarray:
    """Length of component-major vectors (k, ...)."""
    return np.sqrt(_dot(v, v))


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Dot product of component-major vectors (k, ...), k = 2 to 4. One plane at a time, so that large
    arrays stay in the cache; even and odd components apart first, the order np.einsum sums a contiguous
    (..., k) axis in, so that results agree with those of points (..., k) to the bit."""
    even = a[0] * b[0]
    if len(a) > 2:
        even += a[2] * b[2]
    odd = a[1] * b[1]
    if len(a) > 3:
        odd += a[3] * b[3]
    even += odd
    return even


def _distance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance between component-major points a and b (3, ...), summed as :func:`_dot` sums."""
    total = _squared_distance(a, b)
    return np.sqrt(total, out=total)


def _squared_distance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Squared distance between component-major points a and b (3, ...)."""
    total = np.square(a[0] - b[0])
    total += np.square(a[2] - b[2])
    total += np.square(a[1] - b[1])
    return total


def _mean_known(distance: np.ndarray) -> np.ndarray:
    """(2, n) mean over the limbs of distances (2, limbs, n) where known, NaN where none is."""
    count = np.isfinite(distance).sum(axis=1)
    # Distances are not negative: fmax passes them, and puts zero for the unknown (NaN) ones.
    total = np.fmax(distance, 0.0).sum(axis=1)
    return np.divide(total, count, out=np.full(total.shape, np.nan), where=count > 0)


def _mean_of_pair(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Mean of vectors a and b where both are known, else the known one (np.fmax passes over NaN), else NaN
    (a vector is NaN in all its components or none)."""
    mean = (a + b) * 0.5
    return np.where(np.isnan(mean), np.fmax(a, b), mean)


def _unmirror(
    mirrored: tuple[np.ndarray, np.ndarray], pos: np.ndarray, rot: np.ndarray, pconf: np.ndarray,
    rconf: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exchange left and right in the (person, view) pairs ``mirrored``: in pos (3, people, views, joints)
    itself, and in copies of the rotations (turned half round) and confidences, which are returned."""
    person, view = mirrored
    if person.size == 0:
        return rot, pconf, rconf
    pos[:, person, view] = pos[:, person, view][:, :, MIRROR]
    rot, pconf, rconf = rot.copy(), pconf.copy(), rconf.copy()
    rot[person, view] = quaternion.multiply(quaternion.conjugate(_HALF_TURN), rot[person, view][:, MIRROR])
    pconf[person, view] = pconf[person, view][:, MIRROR]
    rconf[person, view] = rconf[person, view][:, MIRROR]
    return rot, pconf, rconf


def _align(pos: np.ndarray, times: np.ndarray, now: float, velocity: np.ndarray) -> None:
    """Move each view (3, people, views, joints) forward to ``now`` along the person's fused velocity
    (people, 3) (at most 0.2 s), in place."""
    age = np.minimum(np.maximum(now - times, 0.0), 0.2)
    pos += velocity.T[:, :, None, None] * age[:, None]


def _variance(views: Views, pos: np.ndarray, conf: np.ndarray, seen: np.ndarray, quality: bool) -> np.ndarray:
    """(people, views, joints) expected variance per axis of each view's joint (3, people, views, joints),
    metres squared; infinite where unseen."""
    if not quality:
        return np.where(seen, _UNKNOWN_NOISE_M**2 / np.maximum(conf, 1e-3), np.inf)
    offset = pos - views.sensor_positions.T[:, None, :, None]
    depth_squared = _dot(offset, offset)
    cos_axis = _dot(offset, views.sensor_axes.T[:, None, :, None])
    cos_axis /= np.maximum(np.sqrt(depth_squared), 1e-6)
    sigma = views.noise_m[:, None] + views.noise_per_m2[:, None] * depth_squared
    # Joints far off the sensor's axis sit near the edge of the depth image, where trackers are worse:
    # the noise grows by 1 + 2 (1 - cos), cos clipped to [0, 1].
    np.minimum(np.maximum(cos_axis, 0.0, out=cos_axis), 1.0, out=cos_axis)
    cos_axis *= -2.0
    cos_axis += 3.0
    sigma *= cos_axis
    sigma = np.where(np.isfinite(sigma), sigma, _UNKNOWN_NOISE_M)
    sigma *= np.where(conf < 1.0, _INFERRED_NOISE_FACTOR, 1.0)
    variance = np.square(sigma, out=sigma)
    variance += _TRACKER_OFFSET_M**2
    variance /= np.maximum(views.weights, 1e-9)
    np.copyto(variance, np.inf, where=~seen)
    return variance


def _consistent(
    pos: np.ndarray, var: np.ndarray, inverse: np.ndarray, predicted: np.ndarray, seen: np.ndarray,
    sigmas: float
) -> np.ndarray:
    """(people, views, joints) bool: seen views close enough to the prediction (all, where no view is).

    pos: (3, people, views, joints), zero where unseen; var and its inverse, (people, views, joints);
    predicted: (3, people, joints), NaN where unknown."""
    reference = predicted
    unknown = ~np.isfinite(predicted)
    if unknown.any():
        # Without a prediction, the views' mean is the best guess of where they should agree.
        reference = np.where(unknown, _weighted_mean(pos, inverse)[0], predicted)
    gate = var + 0.05**2
    gate *= 3.0
    gate = np.sqrt(gate, out=gate)
    gate *= sigmas
    close = seen & (_distance(pos, reference[:, :, None]) <= gate)
    agreed = close.any(axis=1, keepdims=True)
    return close if agreed.all() else close | (~agreed & seen)


def _weighted_mean(pos: np.ndarray, weights: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean over views of pos (3, people, views, joints), zero where unweighed, by inverse-variance weights
    (people, views, joints): (3, people, joints) metres, NaN where nothing weighs, and its variance
    (people, joints), infinite there."""
    total = weights.sum(axis=1)
    weighed = total > 0
    mean = np.full((3, *total.shape), np.nan)
    np.divide(np.einsum("pvj,kpvj->kpj", weights, pos), total, out=mean, where=weighed)
    return mean, np.divide(1.0, total, out=np.full(total.shape, np.inf), where=weighed)


def _mean_rotations(
    rot: np.ndarray, conf: np.ndarray, keep: np.ndarray, weights: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Weighted quaternion mean over views (signs aligned to the most trusted view), and confidence.

    rot: (people, views, joints, 4); conf, keep and the positions' weights: (people, views, joints)."""
    n_people, n_views, n_joints = keep.shape
    if n_views == 0:
        return np.full((n_people, n_joints, 4), np.nan), np.zeros((n_people, n_joints))
    usable = keep & (conf > 0)
    q = _by_axis(rot)
    np.copyto(q, 0.0, where=~usable)
    total = _aligned_sum(q, weights * usable)
    if not np.isfinite(total).all():
        # A rotation missing where its confidence says it is there: left out.
        usable &= np.isfinite(q).all(axis=0)
        np.copyto(q, 0.0, where=~usable)
        total = _aligned_sum(q, weights * usable)
    norm = _norm(total)
    np.divide(total, norm, out=total, where=norm > 1e-9)
    total[:, norm <= 1e-9] = np.nan
    return _by_point(total), (conf * usable).max(axis=1)


def _aligned_sum(q: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """(4, people, joints) weighted sum over views of quaternions (4, people, views, joints), each on the
    side of the most trusted view's."""
    n_people, _, n_joints = weights.shape
    anchor = q[:, np.arange(n_people)[:, None], np.argmax(weights, axis=1), np.arange(n_joints)]
    # q and -q are the same rotation: weigh each view's value on the anchor's side.
    weights = np.where(_dot(q, anchor[:, :, None]) < 0, -weights, weights)
    return np.einsum("pvj,kpvj->kpj", weights, q)


# Bone ends as a (bones, joints) matrix: a bone's shift moves its parent by +1 and its child by -1 of it.
_INCIDENCE = np.zeros((_BONES, N_JOINTS))
_INCIDENCE[np.arange(_BONES), _BONE_PARENT] = 1.0
_INCIDENCE[np.arange(_BONES), _BONE_CHILD] = -1.0
# Child less parent: each bone's vector.
_BONE_VECTORS = -_INCIDENCE
_ABS_INCIDENCE_T = np.abs(_INCIDENCE).T


_DEPTH = depths(PARENTS)
# The joints below the root, a level of the tree at a time: each level's parents are all in the levels before.
_LEVELS = tuple(np.flatnonzero(_DEPTH == d) for d in range(1, int(_DEPTH.max()) + 1))
_BONE_OF_JOINT = np.full(N_JOINTS, -1, dtype=np.intp)
_BONE_OF_JOINT[_BONE_CHILD] = np.arange(_BONES)
_REST_LENGTHS_M = np.sqrt(np.square(REST_OFFSETS_M[_BONE_CHILD]).sum(axis=-1))
# Each bone's direction in the rest pose, (bones, 3).
_REST_DIRECTIONS = REST_OFFSETS_M[_BONE_CHILD] / _REST_LENGTHS_M[:, None]
_COMPLETED_CONFIDENCE = 0.1
# A guessed joint's error: about a forearm's length. The rotation that places it may be an inferred
# joint's, off by much, and the errors of guesses placed from guesses add up along the limb.
_COMPLETED_NOISE_M = 0.3


def _complete(
    pose: np.ndarray, conf: np.ndarray, variance: np.ndarray, rot: np.ndarray, rconf: np.ndarray,
    lengths: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The pose with each missing joint whose parent is known placed from that parent, its confidence and
    its variance per axis (metres squared; the guess's is large, so that the filter smooths it).

    pose: (people, joints, 3) metres, NaN where missing; conf, variance, rconf: (people, joints); rot:
    (people, joints, 4) global rotations of the segments that start at each joint; lengths: (people,
    bones) metres, NaN for a bone not learned (the rest pose's length then)."""
    missing = np.isnan(pose[..., 0])
    if not missing.any():
        return pose, conf, variance
    pose = pose.copy()
    lengths = np.where(np.isfinite(lengths), lengths, _REST_LENGTHS_M)
    turn = np.where((rconf > 0)[..., None], rot, np.nan)
    # A joint without a rotation of its own (one placed here, too) turns as its parent does.
    for level in _LEVELS:
        turn[:, level] = np.where(np.isnan(turn[:, level, 3:]), turn[:, PARENTS[level]], turn[:, level])
    # Every bone (people, bones, 3) as its parent's rotation turns it and as long as the profile says.
    bones = quaternion.rotate(turn[:, _BONE_PARENT], _REST_DIRECTIONS) * lengths[..., None]
    placed = np.zeros(missing.shape, dtype=bool)
    for level in _LEVELS:
        need = missing[:, level]
        if not need.any():
            continue
        end = pose[:, PARENTS[level]] + bones[:, _BONE_OF_JOINT[level]]
        need &= np.isfinite(end[..., 0])
        pose[:, level] = np.where(need[..., None], end, pose[:, level])
        placed[:, level] = need
    return (pose, np.where(placed, _COMPLETED_CONFIDENCE, conf),
            np.where(placed, _COMPLETED_NOISE_M**2, variance))


def _hold_bone_lengths(pose: np.ndarray, lengths: np.ndarray, iterations: int = 3) -> np.ndarray:
    """Move the ends of every bone towards its profile length, half each, a few rounds at once.

    pose: (people, joints, 3) metres; lengths: (people, bones) metres, NaN for a free bone."""
    n_people = pose.shape[0]
    # Joint-major (joints, people * 3): each round is two plain matrix products for everyone at once.
    joints = np.ascontiguousarray(pose.transpose(1, 0, 2)).reshape(N_JOINTS, 3 * n_people)
    known = np.isfinite(joints)
    # Unknown joints as zeros, so that the matrix products below do not spread NaN to other bones.
    out = np.where(known, joints, 0.0)
    known_joint = known[:, ::3]
    valid = known_joint[_BONE_CHILD] & known_joint[_BONE_PARENT] & np.isfinite(lengths.T)
    counts = np.maximum(_ABS_INCIDENCE_T @ valid, 1.0)
    per_axis = np.repeat(counts, 3, axis=1)
    target = np.where(valid, lengths.T, 0.0)
    for _ in range(iterations):
        bone = _BONE_VECTORS @ out
        by_person = bone.reshape(_BONES, n_people, 3)
        length = np.sqrt(np.einsum("bpk,bpk->bp", by_person, by_person))
        stretch = np.where(valid & (length > 1e-6), 0.5 * (length - target) / np.maximum(length, 1e-6), 0.0)
        by_person *= stretch[..., None]
        out += (_INCIDENCE.T @ bone) / per_axis
    out = np.where(known, out, np.nan)
    return out.reshape(N_JOINTS, n_people, 3).transpose(1, 0, 2)
