"""Strategy ``wamt``: quality-weighted, robust, mirror-aware, time-aligned and filtered per-joint fusion.

Each part can be switched off in :class:`FusionSettings` (and so in a rig's ``[merge]`` table), so that
``wamt eval`` can show what each one is worth:

1. *unmirror*: a tracker that sees a person from behind reports left and right swapped; such views are
   found (:mod:`wamt.mirror`) and their labels exchanged back. Views of a node below (no sensor model
   behind them) come unmirrored already.
2. *time_align* (this and the next two are the per-joint pass of :mod:`wamt.joint_fusion`): views are
   brought to the newest view's time with the person's fused velocity.
3. *quality_weights*: each view weighs by the inverse of its expected variance: the sensor model's noise
   at that distance, larger off the sensor's axis and for inferred joints.
4. *reject_outliers*: a view further from the predicted pose than a few of its standard deviations is
   left out, unless every view is.
5. *filter*: a constant-velocity Kalman filter per joint (or a One Euro filter), which also bridges short
   gaps with its prediction, reported with a low confidence. Where the views' labels change, left and right
   of the filter's tracks are exchanged with them. A person no view holds at all moves on as
   one body with the waist, the limbs relaxing towards a stance symmetric about the body's midplane.
6. *skeleton_profile*: bone lengths learned over the first confident seconds of a person hold the merged
   pose's bones to those lengths, the less sure end of a bone moving the more.
7. *refine_calibration*: each cell's calibration error against the reference cell (the rig's master)
   is learned from the joints both see, and undone; cells with no path to it are brought to agree with
   each other (:mod:`wamt.refinement`).
8. *complete_skeleton*: a joint no view holds, whose parent is there, is placed a bone's length (the
   profile's, else the rest pose's) from that parent, turned as the parent's rotation turns the rest
   pose: a guess for rigs that need every joint (feet below a near sensor's view, say), which the filter
   smooths as a noisy measurement, reported with confidence 0.1 and weight 0. So is a joint only inferred
   that lies much further from its clearly seen parent than the bone's length allows, or an inferred hip or
   knee on the other side of the waist than the clearly seen shoulders: a tracker's guess, which can land a
   body's width out and swap a leg or an arm with its mirror.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from . import quaternion
from .compiled import Kernel
from .joint_fusion import fuse_joints
from .joints import MIRROR, N_JOINTS, PARENTS, REST_OFFSETS_M, SIDED, joint_index
from .kinematics import depths
from .merge import Merged, Views
from .mirror import MirrorDecisions
from .refinement import CalibrationRefiner
from .table import CellCodes, KeyedTable
from .temporal import TRACK_DEFAULTS, Tracks, make_filter

__all__ = ["FusionSettings", "WamtFusion"]

_UP = np.array([0.0, 1.0, 0.0])
_ALONG_FLOOR = np.array([1.0, 0.0, 1.0])
_HALF_TURN = quaternion.from_axis_angle(_UP, math.pi)
_LEFT = np.array([joint_index(n) for n in ("left_hip", "left_shoulder")])
_RIGHT = np.array([joint_index(n) for n in ("right_hip", "right_shoulder")])
_WAIST = joint_index("waist")
_LH, _RH = joint_index("left_hip"), joint_index("right_hip")
# The hips and knees, and the side of the body each belongs on (+1 left).
_HIPS_KNEES = np.array([joint_index(f"{s}_{j}") for j in ("hip", "knee") for s in ("left", "right")])
_HIPS_KNEES_SIDE = np.array([1.0, -1.0, 1.0, -1.0])
_SHOULDERS = np.array([joint_index("left_shoulder"), joint_index("right_shoulder")])
_LEG_JOINTS = np.array([joint_index(f"{s}_{j}") for s in ("left", "right") for j in ("knee", "ankle", "foot")])
_LEG_SIDE = np.array([1.0] * 3 + [-1.0] * 3)
_BONE_CHILD = np.flatnonzero(PARENTS >= 0)
_BONE_PARENT = PARENTS[_BONE_CHILD]
_MAX_SPEED_M_S = 4.0
# Measured limbs whose squared distances from the prediction sum to less than this share of theirs with left
# and right exchanged (over at least so many joints) were labelled the other way last time.
_RELABEL_RATIO = 0.5
_RELABEL_MIN_JOINTS = 6
# A frame the filter has had before adds nothing new, and counting it again as a measurement makes the
# estimate hop whenever the set of views changes within a few milliseconds. Where only such frames hold
# a joint, the filter takes them as a hundred times less sure (ten times the noise): the joint stays
# measured (not bridged) and hardly moves.
_FUSED_BEFORE_VARIANCE_FACTOR = 100.0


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
    bridge_hidden_s: float = 1.5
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
    # How many merges that velocity has followed (since the person was first seen, or back after a gap).
    "followed": 0,
    # When the person's current stretch in view began (first seen, or back after a gap) and when a view last
    # held them: they are predicted for no longer than they were seen.
    "seen_from_s": math.nan,
    "seen_until_s": math.nan,
    **TRACK_DEFAULTS,
    "profile_started_s": math.nan,
    "bone_lengths_m": np.full(_BONES, math.nan),
    "learned": False,
}
# How much of the waist's filtered velocity each merge adds to the smoothed one.
_FOLLOW_SHARE = 0.15
# What a merge reads of each person's state.
_TRACKED = ("last_s", "velocity_m_s", "followed", "seen_from_s", "seen_until_s", "position", "velocity",
            "unseen_s", "covariance")
# How fast the limbs of a person no view holds relax towards a symmetric stance: a walker's feet change
# places every step (about 0.3 s), so the gait phase held goes wrong within a fraction of that.
_RELAX_S = 0.1
_WALKING_M_S = 1.0
# A walker's pose whose left-right axis lies more than 120 degrees off the left of their way (cosine below
# minus this) has its left and right the wrong way round.
_MIRRORED_COS = 0.5
# How fast a person no view holds slows down.
_COAST_S = 0.5
# A waist going this much off the smoothed velocity, this fast (a walk, not a stop's shuffle), is turning.
_TURNING_DEG = 60.0
_TURNING_M_S = 0.4
_TURNING_COS = math.cos(math.radians(_TURNING_DEG))
# How long out of the merge a person's pose and velocity still tell where they face: a walker turns round in
# under a second, so after a quarter of one they may face a good way off.
_TURN_MEMORY_S = 0.25
# How long after a settled view last held someone a view that finds them again goes by the pose it left, for
# its first frame: in the first frames of views alone in six scenarios, the pose kept for up to half a second
# faced the way the person did 19 times in 23, and 4 times in the 6 where the view's own cues got it wrong.
_TAKE_OVER_S = 0.5


class WamtFusion:
    """The ``wamt`` strategy: keeps per-person filters and per-view mirror decisions between merges."""

    def __init__(self, settings: FusionSettings | None = None, reference: frozenset[str] = frozenset()) -> None:
        self.settings = settings or FusionSettings()
        self._filter = make_filter(self.settings)
        self._people = KeyedTable(_PERSON_DEFAULTS)
        # Someone out of the merge for longer than this may have turned round meanwhile.
        self._turn_memory_s = min(_TURN_MEMORY_S, self.settings.bridge_s)
        self._mirror = MirrorDecisions(self.settings.bridge_s, min(_TAKE_OVER_S, self.settings.bridge_s),
                                       self._turn_memory_s)
        # Per merge, the ids (n,) of the people still learning their profile and their bone lengths (n, bones),
        # NaN where not seen confidently.
        self._samples: list[tuple[np.ndarray, np.ndarray]] = []
        refine = self.settings.refine_calibration and reference
        self._refiner = CalibrationRefiner(reference) if refine else None
        # The newest frame time of each cell fused so far (key: the cell's code).
        self._codes = CellCodes()
        self._fused_until = KeyedTable({"time": -math.inf})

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
        # Someone back after a gap may have turned or stopped meanwhile: their old pose and velocity would
        # misplace their views and mislead the mirror decision.
        velocity, followed = person["velocity_m_s"], person["followed"]
        seen = (views.position_confidence > 0).any(axis=(1, 2))
        back = (dt_s > self._turn_memory_s) | (seen & (now - person["seen_until_s"] > s.bridge_s))
        if back.any():
            # They most likely walk the way they went meanwhile: on past what hid them, or back from a wall they
            # turned at; from where they were last placed to where the views see them, along the floor. (Who
            # walked on and then turned round is taken to walk on, until the cues say otherwise, unless found
            # behind where they were last placed: then they walk back the way they came, as fast; the little
            # they moved on the whole would say they stand.)
            gap = _gap_velocity(person["position"][:, _WAIST], views, dt_s)
            went = back & np.isfinite(gap).all(axis=1)
            walked = np.sqrt((velocity[:, ::2] ** 2).sum(axis=1)) > _WALKING_M_S
            came_back = went & walked & ((gap * velocity).sum(axis=1) < 0.0)
            gap = np.where(came_back[:, None], -velocity * _ALONG_FLOOR, gap)
            velocity = np.where(back[:, None], np.where(went[:, None], gap, 0.0), velocity)
            # As if seen walking so for two merges: the filter, which starts afresh, then takes over.
            followed = np.where(back, np.where(went, 2, 0), followed)
            predicted[:, back] = np.nan
        pos = _by_axis(views.positions)
        rotations, pconf, rconf = views.rotations, views.position_confidence, views.rotation_confidence
        # A node below sends its people unmirrored already (no sensor model stands behind its views).
        if s.unmirror and np.isfinite(views.noise_m).any():
            # Someone back after a gap is not judged turning: their filtered velocity is from before it.
            walk = _unless_turning(velocity, np.where(back[:, None], velocity, tracks.velocity[:, _WAIST]))
            mirrored = self._mirror(views, pos, walk, predicted, now)
            rotations, pconf, rconf = _unmirror(mirrored, pos, rotations, pconf, rconf)
        if self._refiner is not None:
            as_given = pos.transpose(1, 2, 3, 0)
            corrected = self._refiner.correct(as_given, views.view_cells)
            self._refiner.learn(as_given, corrected, pconf >= 1.0, views.view_cells)
            if corrected is not as_given:
                as_given[...] = corrected
        joints = fuse_joints(views, pos, rotations, pconf, rconf, velocity, predicted, now,
                             time_align=s.time_align, quality_weights=s.quality_weights,
                             reject_outliers=s.reject_outliers, outlier_sigmas=s.outlier_sigmas)
        measured, fused_var, fused_conf = joints.positions, joints.variance, joints.confidence
        fused_rot, fused_rconf, count = joints.rotations, joints.rotation_confidence, joints.weight
        held = np.isfinite(measured[..., 0])
        if s.complete_skeleton:
            lengths = self._people.columns["bone_lengths_m"][rows]
            astray = _astray(measured, fused_conf, lengths)
            if astray.any():  # mostly not: the skeleton places these guesses as it places joints no view holds
                held &= ~astray
                measured = np.where(astray[..., None], np.nan, measured)
            measured, fused_conf, fused_var = _complete(
                measured, fused_conf, fused_var, fused_rot, fused_rconf, lengths)
        unseen = np.isnan(measured[..., 0]).all(axis=1)
        if unseen.any():
            tracks = _as_one_body(tracks, unseen, dt_s, velocity)
        # A glimpse says little of where someone goes next: a person is predicted for at most as long as
        # they were seen.
        seen_from = np.where(np.isnan(person["seen_from_s"]) | back, now, person["seen_from_s"])
        seen_until = np.where(unseen, person["seen_until_s"], now)
        seen_for_s = seen_until - seen_from
        bridge_s = np.minimum(np.where(unseen, s.bridge_hidden_s, s.bridge_s),
                              np.where(np.isnan(seen_for_s), 0.0, seen_for_s))
        fused_before = self._fused_before(views)
        if fused_before.any():
            fused_var = np.where(_only_held_by(fused_before, pconf), fused_var * _FUSED_BEFORE_VARIANCE_FACTOR,
                                 fused_var)
        guessed = ~held & np.isfinite(measured[..., 0])
        tracks, bridged = self._filter.update(_relabelled(tracks, measured, dt_s), measured, fused_var, guessed,
                                              dt_s, bridge_s)
        fused, fused_conf = tracks.position, np.where(bridged, 0.25, fused_conf)
        self._store(rows, tracks, _followed(velocity, followed, tracks), followed + 1, seen_from, seen_until, now)
        if s.skeleton_profile:
            fused = self._hold_bones(rows, fused, fused_conf, now)
        return Merged(fused, fused_rot, fused_conf, fused_rconf, count)

    def _fused_before(self, views: Views) -> np.ndarray:
        """(views,) bool: which views bring a frame this strategy has fused before (a node merges a cell's
        latest frame until the next arrives); remembers the newest of each cell."""
        rows = self._fused_until.rows(self._codes(views.view_cells))
        newest = self._fused_until.columns["time"]
        until = newest[rows]
        # A merge's views are distinct cells.
        newest[rows] = np.maximum(until, views.view_times)
        return views.view_times <= until

    def _store(self, rows: np.ndarray, tracks: Tracks, velocity_m_s: np.ndarray, followed: np.ndarray,
               seen_from_s: np.ndarray, seen_until_s: np.ndarray, now: float) -> None:
        columns = self._people.columns
        columns["position"][rows] = tracks.position
        columns["velocity"][rows] = tracks.velocity
        columns["unseen_s"][rows] = tracks.unseen_s
        columns["covariance"][rows] = tracks.covariance
        columns["velocity_m_s"][rows] = velocity_m_s
        columns["followed"][rows] = followed
        columns["seen_from_s"][rows] = seen_from_s
        columns["seen_until_s"][rows] = seen_until_s
        columns["last_s"][rows] = now

    def _forget(self, now: float) -> None:
        horizon = now - self.settings.forget_after_s
        alive = self._people.columns["last_s"] >= horizon
        if not alive.all():
            self._drop_samples(self._people.keys[~alive])
        self._people.keep(alive)
        self._mirror.forget(horizon)

    def _hold_bones(self, rows: np.ndarray, fused: np.ndarray, conf: np.ndarray, now: float) -> np.ndarray:
        columns = self._people.columns
        learned = columns["learned"][rows]
        if learned.all():
            return _hold_bone_lengths(fused, conf, columns["bone_lengths_m"][rows])
        if not learned.any():
            self._learn(rows, fused, conf, now)
            return fused
        self._learn(rows[~learned], fused[~learned], conf[~learned], now)
        out = fused.copy()
        out[learned] = _hold_bone_lengths(fused[learned], conf[learned], columns["bone_lengths_m"][rows[learned]])
        return out

    def _learn(self, rows: np.ndarray, pose: np.ndarray, conf: np.ndarray, now: float) -> None:
        """Collect the bone lengths of people still learning their profile; settle it after a while."""
        columns = self._people.columns
        lengths = _bone_lengths_m(pose)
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


def _as_one_body(tracks: Tracks, unseen: np.ndarray, dt_s: np.ndarray, walk_m_s: np.ndarray) -> Tracks:
    """The tracks with the ``unseen`` people (P,), of whom no view holds a joint, moving as one body with
    their waist, their limbs relaxing towards a stance symmetric about the body's midplane, feet under the
    hips: what a walker whose gait phase is no longer known most likely looks like (fully at a walking pace,
    not at all standing). Each joint's own velocity would turn and stretch the body within a few frames.
    walk_m_s (P, 3): the people's smoothed velocity."""
    position, velocity = tracks.position.copy(), tracks.velocity.copy()
    offsets = position[unseen] - position[unseen, _WAIST:_WAIST + 1]
    # The body's left-right axis along the floor, from its hips and shoulders.
    across = (offsets[:, _LEFT] - offsets[:, _RIGHT]).sum(axis=1) * _ALONG_FLOOR
    width = np.sqrt((across * across).sum(axis=-1, keepdims=True))
    across = np.divide(across, width, out=np.full(across.shape, np.nan), where=width > 1e-9)
    # A walker faces where they walk: a pose whose left lies on that way's right holds a tracker's last bad
    # guess (a body at a view's edge), and relaxes about the walker's midplane instead.
    heading = walk_m_s[unseen]
    speed = np.sqrt((heading[:, ::2] ** 2).sum(axis=-1, keepdims=True))
    left_of_heading = np.stack([heading[:, 2], np.zeros(speed.shape[0]), -heading[:, 0]], axis=-1)
    left_of_heading /= np.maximum(speed, 1e-9)
    reversed_axis = (speed[:, 0] > _WALKING_M_S) & ((across * left_of_heading).sum(axis=-1) < -_MIRRORED_COS)
    across = np.where(reversed_axis[:, None], left_of_heading, across)
    mirrored = offsets[:, MIRROR]
    mirrored -= 2.0 * (mirrored * across[:, None]).sum(axis=-1, keepdims=True) * across[:, None]
    target = 0.5 * (offsets + mirrored)
    # Feet under the hips, as someone standing has them: a stride's average would put them on the midline,
    # where a leg told from its mirror by centimetres is as likely labelled either way.
    hip_half = 0.5 * np.abs(((offsets[:, _LH] - offsets[:, _RH]) * across).sum(axis=-1))  # (k,)
    lateral = (target[:, _LEG_JOINTS] * across[:, None]).sum(axis=-1)  # (k, legs)
    wanted = _LEG_SIDE * np.maximum(_LEG_SIDE * lateral, hip_half[:, None])
    target[:, _LEG_JOINTS] += (wanted - lateral)[..., None] * across[:, None]
    target = np.where(np.isfinite(target), target, offsets)
    # Only a moving body's limbs swing through phases no longer known: someone standing keeps their pose,
    # unless out of sight for long enough to have turned round, which would swap their left and right.
    walk = tracks.velocity[unseen, _WAIST, ::2]
    pace = np.minimum(np.sqrt((walk * walk).sum(axis=-1)) / _WALKING_M_S, 1.0)
    pace = np.where(tracks.unseen_s[unseen, _WAIST] > _TURN_MEMORY_S, 1.0, np.where(np.isfinite(pace), pace, 0.0))
    share = (1.0 - np.exp(-np.maximum(dt_s[unseen], 0.0) / _RELAX_S)) * pace
    position[unseen] = position[unseen, _WAIST:_WAIST + 1] + offsets + share[:, None, None] * (target - offsets)
    # Along the floor, slowing down: a walker's bob would lift the body, and someone out of every tracker's
    # sight has as likely stopped or turned as walked on.
    coast = np.exp(-np.maximum(dt_s[unseen], 0.0) / _COAST_S)[:, None] * _ALONG_FLOOR
    velocity[unseen] = velocity[unseen, _WAIST:_WAIST + 1] * coast[:, None]
    return Tracks(position, velocity, tracks.unseen_s, tracks.covariance)


def _relabelled(tracks: Tracks, measured: np.ndarray, dt_s: np.ndarray) -> Tracks:
    """The tracks with left and right exchanged for the people whose measured limbs (P, J, 3) lie far
    nearer the prediction so: the views' labels changed (a mirror decision flipped, or a view took over from
    one that labelled them the other way), and a filter smoothing from the old labels to the new would show
    the limbs swapped for a frame or two more, crossing through the body."""
    exchange = np.empty(dt_s.shape, dtype=np.bool_)
    _relabel(tracks.position, tracks.velocity, measured, np.maximum(dt_s, 0.0), exchange)
    if not exchange.any():
        return tracks
    parts = []
    for state in (tracks.position, tracks.velocity, tracks.unseen_s, tracks.covariance):
        state = state.copy()
        state[exchange] = state[exchange][:, MIRROR]
        parts.append(state)
    return Tracks(*parts)


@Kernel
def _relabel(position, velocity, measured, dt, exchange):
    """:func:`_relabelled`'s choice into exchange (P,), a person at a time: a dozen array calls on a few
    people would cost more than the arithmetic."""
    for p in range(exchange.size):
        as_is = swapped = 0.0
        known = 0
        for joint in SIDED:
            other = MIRROR[joint]
            a = b = 0.0
            for axis in range(3):
                expected = position[p, joint, axis] + velocity[p, joint, axis] * dt[p]
                a += (measured[p, joint, axis] - expected) ** 2
                b += (measured[p, other, axis] - expected) ** 2
            if math.isfinite(a) and math.isfinite(b):
                as_is += a
                swapped += b
                known += 1
        exchange[p] = known >= _RELABEL_MIN_JOINTS and swapped < _RELABEL_RATIO * as_is


def _gap_velocity(last_waist_m: np.ndarray, views: Views, dt_s: np.ndarray) -> np.ndarray:
    """(P, 3) m/s along the floor from each person's last waist (P, 3) to the views' mean waist now, over
    dt_s (P,) seconds, at most a sprinter's speed; NaN where either is unknown."""
    with np.errstate(invalid="ignore", divide="ignore"):
        velocity = (views.joint_mean_m(_WAIST) - last_waist_m) * _ALONG_FLOOR / dt_s[:, None]
    speed = np.sqrt((velocity * velocity).sum(axis=-1, keepdims=True))
    return np.where(speed > _MAX_SPEED_M_S, velocity * _MAX_SPEED_M_S / np.maximum(speed, 1e-9), velocity)


def _only_held_by(views: np.ndarray, confidence: np.ndarray) -> np.ndarray:
    """(P, J) bool: the joints some view holds and only the ``views`` (V,) hold; confidence (P, V, J)."""
    held = confidence > 0
    return held.any(axis=1) & ~(held & ~views[None, :, None]).any(axis=1)


def _unless_turning(velocity_m_s: np.ndarray, waist_m_s: np.ndarray) -> np.ndarray:
    """(P, 3) the smoothed velocities, zero for people whose waist's filtered velocity (P, 3) points more than
    _TURNING_DEG away from it: they are turning, and where they walked no longer tells where they face."""
    out = np.empty(velocity_m_s.shape)
    _zero_if_turning(velocity_m_s, waist_m_s, out)
    return out


@Kernel
def _zero_if_turning(velocity_m_s, waist_m_s, out):
    """:func:`_unless_turning` into out (P, 3), a person at a time, along the floor; an unknown waist velocity
    counts as none."""
    for p in range(out.shape[0]):
        sx, sz = velocity_m_s[p, 0], velocity_m_s[p, 2]
        wx = waist_m_s[p, 0] if not math.isnan(waist_m_s[p, 0]) else 0.0
        wz = waist_m_s[p, 2] if not math.isnan(waist_m_s[p, 2]) else 0.0
        smoothed_speed, waist_speed = math.sqrt(sx * sx + sz * sz), math.sqrt(wx * wx + wz * wz)
        turning = waist_speed > _TURNING_M_S and sx * wx + sz * wz < _TURNING_COS * smoothed_speed * waist_speed
        for axis in range(3):
            out[p, axis] = 0.0 if turning else velocity_m_s[p, axis]


def _followed(velocity_m_s: np.ndarray, followed: np.ndarray, tracks: Tracks) -> np.ndarray:
    """(P, 3) the people's smoothed velocity after the waist's filtered velocity of this merge; followed
    (P,) how many merges it has followed so far."""
    out = np.empty(velocity_m_s.shape)
    _follow(velocity_m_s, followed, tracks.position, tracks.velocity, out)
    return out


@Kernel
def _follow(velocity_m_s, followed, position, velocity, out):
    """:func:`_followed` into out (P, 3), a person at a time: a dozen array calls on a few people would cost
    more than the arithmetic."""
    for p in range(out.shape[0]):
        vx, vy, vz = velocity[p, _WAIST, 0], velocity[p, _WAIST, 1], velocity[p, _WAIST, 2]
        placed = (math.isfinite(position[p, _WAIST, 0]) and math.isfinite(position[p, _WAIST, 1])
                  and math.isfinite(position[p, _WAIST, 2]))
        vx = vx if placed and math.isfinite(vx) else 0.0
        vy = vy if placed and math.isfinite(vy) else 0.0
        vz = vz if placed and math.isfinite(vz) else 0.0
        speed = math.sqrt(vx * vx + vy * vy + vz * vz)
        if not speed <= _MAX_SPEED_M_S:
            scale = _MAX_SPEED_M_S / max(speed, 1e-9)
            vx, vy, vz = vx * scale, vy * scale, vz * scale
        # A mean of what the filter has said so far (its first merge knows no velocity) until that weighs a
        # merge less than the smoothing does: a blend with a zero nobody measured would lag for a second.
        share = max(_FOLLOW_SHARE, 1.0 / max(followed[p], 1))
        out[p, 0] = (1.0 - share) * velocity_m_s[p, 0] + share * vx
        out[p, 1] = (1.0 - share) * velocity_m_s[p, 1] + share * vy
        out[p, 2] = (1.0 - share) * velocity_m_s[p, 2] + share * vz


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


def _by_axis(a: np.ndarray) -> np.ndarray:
    """(..., k) -> a component-major copy (k, ...)."""
    return np.ascontiguousarray(a.transpose(a.ndim - 1, *range(a.ndim - 1)))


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


_DEPTH = depths(PARENTS)
# The joints below the root, a level of the tree at a time: each joint's parent comes before it.
_TOP_DOWN = np.concatenate([np.flatnonzero(_DEPTH == d) for d in range(1, int(_DEPTH.max()) + 1)])
_BONE_OF_JOINT = np.full(N_JOINTS, -1, dtype=np.intp)
_BONE_OF_JOINT[_BONE_CHILD] = np.arange(_BONES)
_REST_LENGTHS_M = np.sqrt(np.square(REST_OFFSETS_M[_BONE_CHILD]).sum(axis=-1))
# Each bone's direction in the rest pose, (bones, 3).
_REST_DIRECTIONS = REST_OFFSETS_M[_BONE_CHILD] / _REST_LENGTHS_M[:, None]
# Where a segment's rotation is not known it takes its parent's, except in the lower leg, which takes the
# waist's: a walker's shin swings about the vertical and the foot mostly stands flat, while the thigh's or the
# shin's way would double their swing.
_ROTATION_FROM = np.array(PARENTS, dtype=np.intp)
_ROTATION_FROM[[joint_index(f"{s}_{j}") for s in ("left", "right") for j in ("knee", "ankle")]] = _WAIST
_COMPLETED_CONFIDENCE = 0.1
# Rounds of moving bone ends towards the profile's lengths.
_HOLD_ROUNDS = 3
# A guessed joint's error: about a forearm's length. The rotation that places it may be an inferred
# joint's, off by much, and the errors of guesses placed from guesses add up along the limb.
_COMPLETED_NOISE_M = 0.3
# How far off its bone's length an inferred joint may lie before the skeleton places it instead: half the
# length and 0.1 m, about an inferred joint's noise at a Kinect's range and half a body's width.
_BONE_STRETCH = 0.5
_BONE_SLACK_M = 0.1


def _bone_lengths_m(pose: np.ndarray) -> np.ndarray:
    """(people, bones) metres: every bone's length in the poses (people, joints, 3), NaN where an end is."""
    # The norm as np.linalg.norm takes it, without its checks.
    return np.sqrt(np.square(pose[:, _BONE_CHILD] - pose[:, _BONE_PARENT]).sum(axis=-1))


def _astray(pose: np.ndarray, conf: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """(people, joints) bool: the tracker's guesses that the skeleton places better (pose (people, joints, 3),
    conf (people, joints), lengths (people, bones), the rest pose's where NaN). Two kinds, both of joints no view
    sees clearly: one hanging from a parent that a view does, whose distance from it is off the bone's length
    by more than _BONE_STRETCH of it and _BONE_SLACK_M; and a hip or knee on the other side of the waist than
    the shoulders, seen clearly, put it (a leg on the wrong side is its mirror's)."""
    out = np.zeros(conf.shape, dtype=np.bool_)
    _find_astray(pose, conf, lengths, out)
    return out


@Kernel
def _find_astray(pose, conf, lengths, out):
    """:func:`_astray` into out, a person at a time: a dozen array calls on a few people would cost more than
    the arithmetic."""
    for p in range(out.shape[0]):
        for b in range(_BONE_CHILD.size):
            child, parent = _BONE_CHILD[b], _BONE_PARENT[b]
            if conf[p, child] < 1.0 and conf[p, parent] >= 1.0:
                expected = lengths[p, b] if math.isfinite(lengths[p, b]) else _REST_LENGTHS_M[b]
                dx = pose[p, child, 0] - pose[p, parent, 0]
                dy = pose[p, child, 1] - pose[p, parent, 1]
                dz = pose[p, child, 2] - pose[p, parent, 2]
                out[p, child] = abs(math.sqrt(dx * dx + dy * dy + dz * dz) - expected) > (
                    _BONE_STRETCH * expected + _BONE_SLACK_M)
        if not (conf[p, _SHOULDERS[0]] >= 1.0 and conf[p, _SHOULDERS[1]] >= 1.0):
            continue
        across_x = pose[p, _SHOULDERS[0], 0] - pose[p, _SHOULDERS[1], 0]
        across_z = pose[p, _SHOULDERS[0], 2] - pose[p, _SHOULDERS[1], 2]
        for k in range(_HIPS_KNEES.size):
            joint = _HIPS_KNEES[k]
            side = ((pose[p, joint, 0] - pose[p, _WAIST, 0]) * across_x
                    + (pose[p, joint, 2] - pose[p, _WAIST, 2]) * across_z)
            if conf[p, joint] < 1.0 and _HIPS_KNEES_SIDE[k] * side < 0.0:
                out[p, joint] = True


def _complete(
    pose: np.ndarray, conf: np.ndarray, variance: np.ndarray, rot: np.ndarray, rconf: np.ndarray,
    lengths: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The pose with each missing joint whose parent is known placed from that parent, its confidence and
    its variance per axis (metres squared; the guess's is large, so that the filter smooths it).

    pose: (people, joints, 3) metres, NaN where missing; conf, variance, rconf: (people, joints); rot:
    (people, joints, 4) global rotations of the segments that start at each joint; lengths: (people,
    bones) metres, NaN for a bone not learned (the rest pose's length then)."""
    if not np.isnan(pose[..., 0]).any():
        return pose, conf, variance
    out = np.empty(pose.shape), np.empty(conf.shape), np.empty(variance.shape)
    _place(pose, conf, variance, rot, rconf, lengths, *out)
    return out


@Kernel
def _place(pose, conf, variance, rot, rconf, lengths, out_pose, out_conf, out_variance):
    """:func:`_complete` into the out arrays, a person at a time, parents before their children."""
    n_people, n_joints, _ = pose.shape
    # Each joint's rotation, or where it has none (or is placed here), its parent's.
    turn = np.empty((n_joints, 4))
    for p in range(n_people):
        out_pose[p], out_conf[p], out_variance[p] = pose[p], conf[p], variance[p]
        for j in range(n_joints):
            for c in range(4):
                turn[j, c] = rot[p, j, c] if rconf[p, j] > 0 else math.nan
        for j in _TOP_DOWN:
            if math.isnan(turn[j, 3]):
                turn[j] = turn[_ROTATION_FROM[j]]
        for j in _TOP_DOWN:
            if not math.isnan(pose[p, j, 0]):
                continue
            parent, bone = PARENTS[j], _BONE_OF_JOINT[j]
            length = lengths[p, bone] if math.isfinite(lengths[p, bone]) else _REST_LENGTHS_M[bone]
            # The bone's rest direction as the parent's rotation turns it: v + w t + u x t, t = 2 u x v.
            ux, uy, uz, w = turn[parent, 0], turn[parent, 1], turn[parent, 2], turn[parent, 3]
            vx, vy, vz = _REST_DIRECTIONS[bone, 0], _REST_DIRECTIONS[bone, 1], _REST_DIRECTIONS[bone, 2]
            tx, ty, tz = 2.0 * (uy * vz - uz * vy), 2.0 * (uz * vx - ux * vz), 2.0 * (ux * vy - uy * vx)
            x = out_pose[p, parent, 0] + (vx + w * tx + (uy * tz - uz * ty)) * length
            y = out_pose[p, parent, 1] + (vy + w * ty + (uz * tx - ux * tz)) * length
            z = out_pose[p, parent, 2] + (vz + w * tz + (ux * ty - uy * tx)) * length
            if math.isfinite(x):
                out_pose[p, j, 0], out_pose[p, j, 1], out_pose[p, j, 2] = x, y, z
                out_conf[p, j], out_variance[p, j] = _COMPLETED_CONFIDENCE, _COMPLETED_NOISE_M**2


def _hold_bone_lengths(pose: np.ndarray, conf: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """Move the ends of every bone towards its profile length, the less sure end the more, a few rounds at
    once.

    pose: (people, joints, 3) metres; conf: (people, joints) the joints' confidence; lengths: (people, bones)
    metres, NaN for a free bone."""
    out = np.empty(pose.shape)
    _hold(pose, conf, lengths, _BONE_PARENT, _BONE_CHILD, out)
    return out


@Kernel
def _hold(pose, conf, lengths, parents, children, out):
    """Into out (people, joints, 3): each round moves every bone's two ends along it by its error, shared
    between them in inverse proportion to their confidence, each joint by the mean of the moves its bones
    ask for, all bones from the same pose (Jacobi)."""
    n_people, n_joints, _ = pose.shape
    n_bones = parents.size
    moved = np.zeros((n_joints, 3))
    pulls = np.zeros(n_joints)
    for p in range(n_people):
        # Unknown joints (NaN) stay out, and no bone with an unknown end or length moves.
        pulls[:] = 0.0
        for b in range(n_bones):
            if math.isfinite(pose[p, parents[b], 0] + pose[p, children[b], 0] + lengths[p, b]):
                pulls[parents[b]] += 1.0
                pulls[children[b]] += 1.0
        out[p] = pose[p]
        for _ in range(_HOLD_ROUNDS):
            moved[:] = 0.0
            for b in range(n_bones):
                parent, child = parents[b], children[b]
                if not math.isfinite(pose[p, parent, 0] + pose[p, child, 0] + lengths[p, b]):
                    continue
                dx = out[p, child, 0] - out[p, parent, 0]
                dy = out[p, child, 1] - out[p, parent, 1]
                dz = out[p, child, 2] - out[p, parent, 2]
                length = math.sqrt(dx * dx + dy * dy + dz * dz)
                if length <= 1e-6:
                    continue
                # A guess (a joint completed, or inferred) gives way to the joint a view sees that it hangs
                # from or carries: moved half each, a guessed hand would drag a seen elbow along with its
                # noise.
                stretch = (length - lengths[p, b]) / length
                sure_parent, sure_child = max(conf[p, parent], 1e-3), max(conf[p, child], 1e-3)
                to_parent = stretch * sure_child / (sure_parent + sure_child)
                to_child = stretch * sure_parent / (sure_parent + sure_child)
                moved[parent, 0] += to_parent * dx
                moved[parent, 1] += to_parent * dy
                moved[parent, 2] += to_parent * dz
                moved[child, 0] -= to_child * dx
                moved[child, 1] -= to_child * dy
                moved[child, 2] -= to_child * dz
            for j in range(n_joints):
                if pulls[j] > 0:
                    for axis in range(3):
                        out[p, j, axis] += moved[j, axis] / pulls[j]
