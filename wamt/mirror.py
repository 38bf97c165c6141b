"""The mirror decision: whether a view reports a person with left and right swapped.

A tracker that sees a person from behind labels the left limbs right. A view is taken to be mirrored when
its labels disagree with where the person's toes point, with the way the knees and the elbows bend,
with the way the person walks (the fused pace, or where that is not known yet, the view's own), and with
the previous fused pose (which counts for much in a view that joins others settled on their labels, or
takes over from a view gone, and not at all in a view's first frames on its own: that pose is its own
decision); a cue read off inferred joints counts for a third. A tracker that changes its mind swaps the
labels of the whole body from one frame to the next: where the limbs are clear enough to tell, that jump
(or its absence) is surer than any one frame's cues. The decision has hysteresis per (cell, user), and
where the limbs show neither a jump nor its absence (too few of them, or guesses), only sure cues overturn a
settled decision.

The decision is one compiled pass over the (person, view) pairs: a few dozen scalar operations per pair,
which as array operations on a hundred pairs would cost far more in numpy's per-call overhead than in
arithmetic.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from .compiled import Kernel
from .joint_fusion import INFERRED_NOISE_FACTOR
from .joints import MIRROR, SIDED, joint_index
from .merge import Views
from .table import CellCodes, KeyedTable, pair_keys

__all__ = ["MirrorDecisions"]

_SIDED_SWAPPED = MIRROR[SIDED]
_HIPS = np.array([joint_index(n) for n in ("left_hip", "right_hip")])
_SHOULDERS = np.array([joint_index(n) for n in ("left_shoulder", "right_shoulder")])
_ANKLES = np.array([joint_index(n) for n in ("left_ankle", "right_ankle")])
_FEET = np.array([joint_index(n) for n in ("left_foot", "right_foot")])
_KNEES = np.array([joint_index(n) for n in ("left_knee", "right_knee")])
_ELBOWS = np.array([joint_index(n) for n in ("left_elbow", "right_elbow")])
_WRISTS = np.array([joint_index(n) for n in ("left_wrist", "right_wrist")])
_TOE_JOINTS = np.concatenate([_FEET, _ANKLES])
_KNEE_JOINTS = np.concatenate([_HIPS, _KNEES, _ANKLES])
_ELBOW_JOINTS = np.concatenate([_SHOULDERS, _ELBOWS, _WRISTS])
# Weights of the cues: toes, walking direction, previous fused pose, knees, elbows.
_CUE_WEIGHTS = np.array([2.0, 1.0, 0.25, 1.0, 1.0])
# The previous fused pose's weight for a view that joins views settled on their labels (or takes over from
# one gone): that pose is theirs, not the joining view's own, and surer than any one frame's toes.
_JOINING_WEIGHT = 4.0
# A knee this far in front of the point halfway from hip to ankle (bent by about 14 degrees) is a sure cue,
# and so is an elbow this far behind the point halfway from shoulder to wrist (bent by about 13 degrees).
_KNEE_BEND_M = 0.05
_ELBOW_BEND_M = 0.03
# Arms held straight (within this of it), as they often are, say nothing of where the person faces.
_STRAIGHT_ELBOW_M = 0.01
# Walking slower than this says nothing of where a person faces.
_WALK_CUE_M_S = 0.4
# A view's own pace (its torso's displacement since its first frame) counts where the fused pace does not
# tell (someone just found: the filters start afresh) and is this many times its noise.
_OWN_PACE_SIGMAS = 3.0
_TORSO = joint_index("torso")
_WAIST = joint_index("waist")
_NECK = joint_index("neck")
# An inferred joint's noise variance relative to a seen one's.
_INFERRED_VARIANCE = INFERRED_NOISE_FACTOR**2
# How much of a view's score carries over to the next merge (while its labels are steady, and otherwise),
# and the score a label jump sets.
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
# The score beyond which the decision flips: hysteresis, so that noise cannot make a view flicker.
_FLIP_SCORE = 0.2

# Per (cell, the cell's user id): the decision, its smoothed evidence, and the limbs as the cell labelled
# them last time, (axes, limbs) world metres, with their noise variance relative to a seen joint's.
_VIEW_DEFAULTS = {
    "score": 0.0, "mirrored": False, "last_s": -math.inf, "merges": 0,
    "limbs": np.full((3, SIDED.size), math.nan), "limb_noise": np.ones(SIDED.size),
    # Where and when (the frame's time) the view first held the person's torso since it started afresh.
    "first_torso": np.full(3, math.nan), "first_s": math.nan,
}


class MirrorDecisions:
    """The decision of every (cell, user) pair, kept from merge to merge."""

    def __init__(self, bridge_s: float, take_over_s: float, settle_s: float) -> None:
        # A view back after more than this starts afresh: the person may have turned meanwhile.
        self.bridge_s = bridge_s
        # A view takes a person over from a settled view gone at most this long ago, and settles at once if
        # that view went at most settle_s ago (see _decide).
        self.take_over_s = take_over_s
        self.settle_s = settle_s
        self._views = KeyedTable(_VIEW_DEFAULTS)
        self._codes = CellCodes()
        # Per global person id: when a view settled on its labels last held them.
        self._people = KeyedTable({"settled_s": -math.inf})

    def __call__(
        self, views: Views, pos: np.ndarray, velocity_m_s: np.ndarray, predicted: np.ndarray, now: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """The (person, view) index pairs of the views that report a person with left and right swapped.

        pos: (3, people, views, joints) the views' world positions; predicted: (3, people, joints) the
        fused pose expected now, NaN where unknown; velocity_m_s: (people, 3)."""
        pair = np.flatnonzero(views.local_ids >= 0)
        person, view = np.divmod(pair, pos.shape[2])
        keys = pair_keys(self._codes(views.view_cells)[view], views.local_ids.ravel()[pair])
        rows = self._views.rows(keys)
        c = self._views.columns
        mirrored = np.empty(pair.size, dtype=np.bool_)
        people = self._people.rows(views.person_ids)
        settled_s = self._people.columns["settled_s"]
        _decide(pos, predicted, views.position_confidence, velocity_m_s, person, view, rows, now,
                self.bridge_s, self.take_over_s, self.settle_s, settled_s[people], views.view_times,
                views.sensor_positions, views.noise_m, views.noise_per_m2, c["score"], c["mirrored"], c["last_s"],
                c["merges"], c["limbs"], c["limb_noise"], c["first_torso"], c["first_s"], mirrored)
        settled_s[people[person[c["merges"][rows] >= _SETTLE_MERGES]]] = now
        return person[mirrored], view[mirrored]

    def forget(self, horizon_s: float) -> None:
        """Drop the decisions of views last seen before ``horizon_s``."""
        self._views.keep(self._views.columns["last_s"] >= horizon_s)
        self._people.keep(self._people.columns["settled_s"] >= horizon_s)


@numba.njit(cache=True)
def _pair_mean(a: float, b: float) -> float:
    """The mean of a and b where both are known, else the known one, else NaN."""
    if math.isnan(a):
        return b
    if math.isnan(b):
        return a
    return (a + b) * 0.5


@Kernel
def _decide(pos, predicted, confidence, velocity, person, view, rows, now, bridge_s, take_over_s, settle_s,
            settled_s, view_times, sensor_positions, noise_m, noise_per_m2, score, was_mirrored, last_s, merges,
            limbs, limb_noise, first_torso, first_s, mirrored):
    """Decide each pair (person[k], view[k]) into mirrored[k], updating its table row rows[k] in place.

    pos: (3, people, views, joints); predicted: (3, people, joints); confidence: (people, views, joints);
    velocity: (people, 3); settled_s: (people,) when a settled view last held each; view_times: (views,);
    sensor_positions (views, 3), noise_m, noise_per_m2 (views,): each view's sensor and its noise model
    (:class:`wamt.merge.Views`); the table columns are indexed by row."""
    n = person.size
    # Who is back after a gap, and which views settled on their labels already (per person, how many).
    fresh = np.empty(n, dtype=np.bool_)
    settled_views = np.zeros(predicted.shape[1], dtype=np.int64)
    for k in range(n):
        fresh[k] = now - last_s[rows[k]] > bridge_s
        if not fresh[k] and merges[rows[k]] >= _SETTLE_MERGES:
            settled_views[person[k]] += 1
    for k in range(n):
        p, v, r = person[k], view[k], rows[k]
        was = was_mirrored[r] and not fresh[k]
        count = 0 if fresh[k] else merges[r]
        settled = count >= _SETTLE_MERGES
        # A view that takes a person over from a settled view gone (a tracker that lost them and found
        # them again under a new id) has the fused pose of that view to go by: at its first merge it trusts
        # that pose as a view joining settled views does. A pose no settled view stood behind lately
        # (take_over_s: time enough to turn round, while the pose kept faces the old way) is no better than
        # the view's own cues.
        taking_over = (count == 0 and settled_views[p] == 0 and now - settled_s[p] <= take_over_s
                       and not math.isnan(predicted[0, p, _HIPS[0]]))
        joining = taking_over or (not settled and settled_views[p] > 0)
        walk_x, walk_z = _pace(pos, confidence, velocity, view_times, sensor_positions, noise_m, noise_per_m2,
                               first_torso, first_s, p, v, r, count, not settled and not joining)
        evidence = _evidence(pos, predicted, confidence, walk_x, walk_z, p, v, joining, settled)
        jumped, steady = _continuity(pos, confidence, limbs, limb_noise, p, v, r, fresh[k])
        memory = _STEADY_MEMORY if steady and settled else _SCORE_MEMORY
        # Clear evidence (the cues agree) moves the score at least halfway: a tracker may turn its labels
        # while the person is side-on, where no jump shows, and the cues then say so frame after frame.
        if abs(evidence) > _SURE_EVIDENCE:
            memory = min(memory, _SURE_MEMORY)
        new_score = memory * score[r] + (1 - memory) * evidence if count > 0 else evidence
        if jumped:
            decided = not was
            new_score = -_JUMP_SCORE if decided else _JUMP_SCORE
        else:
            decided = new_score < (_FLIP_SCORE if was else -_FLIP_SCORE)
            # Limbs too few or too noisy to show a jump or its absence are mostly guesses (a view at its edge,
            # the body half out of it): cues read off them that are short of sure do not overturn a settled
            # decision.
            if settled and not steady and abs(evidence) <= _SURE_EVIDENCE:
                decided = was
        score[r], was_mirrored[r], last_s[r] = new_score, decided, now
        # A take-over the cues leave in doubt (the pose kept may face the old way of someone turning), or from
        # a view gone long enough for the person to have half turned (settle_s), is not settled at once: its
        # score stays quick to follow the next frames' cues.
        sure = abs(evidence) > _FLIP_SCORE and now - settled_s[p] <= settle_s
        merges[r] = _SETTLE_MERGES if taking_over and sure else count + 1
        for i in range(SIDED.size):
            joint = SIDED[i]
            for axis in range(3):
                limbs[r, axis, i] = pos[axis, p, v, joint]
            limb_noise[r, i] = _relative_variance(confidence, p, v, joint)
        mirrored[k] = decided


@numba.njit(cache=True)
def _pace(pos, confidence, velocity, view_times, sensor_positions, noise_m, noise_per_m2, first_torso, first_s,
          p, v, r, count, alone):
    """Where person p walks along the floor (x, z) m/s, as view v sees it: the fused pace where it says so,
    else the view's own torso displacement since its first frame (table row r; restarted at count 0) where
    that stands out of its noise, else the fused pace. A view ``alone`` (in its first frames, joining no
    settled view) goes by its own pace first: the fused pace of someone kept while out of sight is the one
    they had before (walking on into the wall they turned round at)."""
    x, y, z = pos[0, p, v, _TORSO], pos[1, p, v, _TORSO], pos[2, p, v, _TORSO]
    t = view_times[v]
    if count == 0 or math.isnan(first_torso[r, 0]):
        first_torso[r, 0], first_torso[r, 1], first_torso[r, 2], first_s[r] = x, y, z, t
    walk_x, walk_z = velocity[p, 0], velocity[p, 2]
    if math.sqrt(walk_x * walk_x + walk_z * walk_z) > _WALK_CUE_M_S and not alone:
        return walk_x, walk_z
    elapsed = t - first_s[r]
    if not elapsed > 1e-3:
        return walk_x, walk_z
    own_x, own_z = (x - first_torso[r, 0]) / elapsed, (z - first_torso[r, 2]) / elapsed
    own = math.sqrt(own_x * own_x + own_z * own_z)
    # Two frames' noise in the displacement (the sensor's at the torso's depth), over the time between them.
    dx, dy, dz = x - sensor_positions[v, 0], y - sensor_positions[v, 1], z - sensor_positions[v, 2]
    depth = math.sqrt(dx * dx + dy * dy + dz * dz)
    torso_noise = noise_m[v] + noise_per_m2[v] * (depth * depth)
    if confidence[p, v, _TORSO] < 1.0:
        torso_noise *= INFERRED_NOISE_FACTOR
    noise = math.sqrt(2.0) * torso_noise / elapsed
    if own > _WALK_CUE_M_S and own > _OWN_PACE_SIGMAS * noise:
        return own_x, own_z
    return walk_x, walk_z


@numba.njit(cache=True)
def _evidence(pos, predicted, confidence, walk_x, walk_z, p, v, joining, settled):
    """In [-1, 1]: > 0 where view v's left and right of person p look right, < 0 where swapped; joining,
    settled: whether the view joins others settled on their labels, whether it has settled itself; walk_x,
    walk_z: where the person walks, m/s."""
    # Along the floor (x, z): where the toes point (foot less ankle) and the line across the body (left
    # less right hip and shoulder, or what a side-on view holds of them), each the mean of both.
    toes_x = _pair_mean(pos[0, p, v, _FEET[0]] - pos[0, p, v, _ANKLES[0]],
                        pos[0, p, v, _FEET[1]] - pos[0, p, v, _ANKLES[1]])
    toes_z = _pair_mean(pos[2, p, v, _FEET[0]] - pos[2, p, v, _ANKLES[0]],
                        pos[2, p, v, _FEET[1]] - pos[2, p, v, _ANKLES[1]])
    across_x = _pair_mean(_across(pos, 0, p, v, _HIPS, _WAIST), _across(pos, 0, p, v, _SHOULDERS, _NECK))
    across_z = _pair_mean(_across(pos, 2, p, v, _HIPS, _WAIST), _across(pos, 2, p, v, _SHOULDERS, _NECK))
    # (x, z) -> (-z, x): from the line across the body to where it faces.
    facing_x, facing_z = -across_z, across_x
    facing_m = math.sqrt(facing_x * facing_x + facing_z * facing_z)
    toes_m = math.sqrt(toes_x * toes_x + toes_z * toes_z)
    walk_m = math.sqrt(walk_x * walk_x + walk_z * walk_z)
    toes = walk = previous = knees = elbows = math.nan
    # The toes are the surest cue: a tracker swaps the labels, but the feet still point where the person
    # faces.
    if facing_m * toes_m > 1e-9:
        toes = (facing_x * toes_x + facing_z * toes_z) / (facing_m * toes_m)
    if facing_m * walk_m > 1e-9 and walk_m > _WALK_CUE_M_S:
        walk = (facing_x * walk_x + facing_z * walk_z) / (facing_m * walk_m)
    # The previous pose counts least, since it carries any earlier mistake forward, unless it comes from
    # other views: the limbs' mean distance from it as labelled, against with left and right exchanged. A
    # pose that only this view's first few frames made says nothing new: it is this view's decision itself.
    previous = math.nan
    if settled or joining:
        as_is, swapped = _mean_distances(pos, predicted, p, v)
        previous = 2.0 * (swapped - as_is) / max(swapped + as_is, 1e-6)
    # Knees bend forwards, whichever labels a tracker gives the legs: how far each knee lies in front of
    # the point halfway from its hip to its ankle (thigh and shin are about as long), along the floor.
    # Elbows bend the other way, and a sensor close enough to lose the feet still sees the arms.
    if facing_m > 1e-9:
        forward = _pair_mean(_bend_forward(pos, p, v, _HIPS[0], _KNEES[0], _ANKLES[0], facing_x, facing_z),
                             _bend_forward(pos, p, v, _HIPS[1], _KNEES[1], _ANKLES[1], facing_x, facing_z))
        knees = forward / (facing_m * _KNEE_BEND_M)
        backward = -_pair_mean(
            _bend_forward(pos, p, v, _SHOULDERS[0], _ELBOWS[0], _WRISTS[0], facing_x, facing_z),
            _bend_forward(pos, p, v, _SHOULDERS[1], _ELBOWS[1], _WRISTS[1], facing_x, facing_z))
        if abs(backward) > facing_m * _STRAIGHT_ELBOW_M:
            elbows = backward / (facing_m * _ELBOW_BEND_M)
    # An inferred joint is INFERRED_NOISE_FACTOR times noisier than a seen one: a cue read off one must be
    # that much clearer to count as much (a half-visible newcomer's guessed arm is no evidence).
    toes *= _seen_factor(confidence, p, v, _TOE_JOINTS)
    knees *= _seen_factor(confidence, p, v, _KNEE_JOINTS)
    elbows *= _seen_factor(confidence, p, v, _ELBOW_JOINTS)
    cues = (toes, walk, previous, knees, elbows)
    cue_weights = (_CUE_WEIGHTS[0], _CUE_WEIGHTS[1], _JOINING_WEIGHT if joining else _CUE_WEIGHTS[2],
                   _CUE_WEIGHTS[3], _CUE_WEIGHTS[4])
    total = weights = 0.0
    for i in range(5):
        if not math.isnan(cues[i]):
            total += min(max(cues[i], -1.0), 1.0) * cue_weights[i]
            weights += cue_weights[i]
    # Where no cue is known, nothing weighs and the evidence is 0.
    return total / max(weights, 1e-9)


@numba.njit(cache=True)
def _across(pos, axis, p, v, pair, middle):
    """Along ``axis``, left less right of a pair of joints (hips, shoulders) of person p in view v; where one
    is unknown (a view side-on to the body holds the near side only), twice the other's offset from the joint
    between them (waist, neck); NaN where neither is known."""
    left, right, mid = pos[axis, p, v, pair[0]], pos[axis, p, v, pair[1]], pos[axis, p, v, middle]
    if not math.isnan(left) and not math.isnan(right):
        return left - right
    if not math.isnan(left):
        return 2.0 * (left - mid)
    return 2.0 * (mid - right)


@numba.njit(cache=True)
def _seen_factor(confidence, p, v, joints):
    """1 where view v tracks all of ``joints`` of person p, else 1 / INFERRED_NOISE_FACTOR."""
    for j in joints:
        if confidence[p, v, j] < 1.0:
            return 1.0 / INFERRED_NOISE_FACTOR
    return 1.0


@numba.njit(cache=True)
def _bend_forward(pos, p, v, top, joint, end, facing_x, facing_z):
    """How far a limb's middle joint (knee, elbow) lies in front of the point halfway from its top (hip,
    shoulder) to its end (ankle, wrist), times facing's length."""
    bent_x = pos[0, p, v, joint] - 0.5 * (pos[0, p, v, top] + pos[0, p, v, end])
    bent_z = pos[2, p, v, joint] - 0.5 * (pos[2, p, v, top] + pos[2, p, v, end])
    return bent_x * facing_x + bent_z * facing_z


@numba.njit(cache=True)
def _mean_distances(pos, predicted, p, v):
    """The mean distance of view v's limbs of person p from the predicted pose's, as labelled and with
    left and right exchanged; NaN where none is known."""
    as_is = swapped = 0.0
    n_as_is = n_swapped = 0
    for i in range(SIDED.size):
        expected = SIDED[i]
        d = _distance(pos, p, v, SIDED[i], predicted[0, p, expected], predicted[1, p, expected],
                      predicted[2, p, expected])
        if not math.isnan(d):
            as_is += d
            n_as_is += 1
        d = _distance(pos, p, v, _SIDED_SWAPPED[i], predicted[0, p, expected], predicted[1, p, expected],
                      predicted[2, p, expected])
        if not math.isnan(d):
            swapped += d
            n_swapped += 1
    if n_as_is == 0 or n_swapped == 0:
        return math.nan, math.nan
    return as_is / n_as_is, swapped / n_swapped


@numba.njit(cache=True)
def _continuity(pos, confidence, limbs, limb_noise, p, v, r, fresh):
    """Whether view v's limbs of person p match its previous labelling (table row r) far better with left
    and right exchanged (jumped), or far better as labelled (steady); neither when unclear or fresh."""
    if fresh:
        return False, False
    as_is = swapped = 0.0
    count = 0
    for i in range(SIDED.size):
        labelled, exchanged = SIDED[i], _SIDED_SWAPPED[i]
        x, y, z = limbs[r, 0, i], limbs[r, 1, i], limbs[r, 2, i]
        d_as_is = _squared_distance(pos, p, v, labelled, x, y, z)
        d_swapped = _squared_distance(pos, p, v, exchanged, x, y, z)
        if math.isnan(d_as_is) or math.isnan(d_swapped):
            continue
        # Each difference over its noise variance (relative to the sensor's noise at that depth, which
        # cancels in the comparison): near a sensor's range limit inferred joints are noise mostly, and
        # weighed by their noise the seen joints tell a jump from noise even there.
        as_is += d_as_is / (_relative_variance(confidence, p, v, labelled) + limb_noise[r, i])
        swapped += d_swapped / (_relative_variance(confidence, p, v, exchanged) + limb_noise[r, i])
        count += 1
    if count < _JUMP_MIN_JOINTS:
        return False, False
    return swapped < _JUMP_RATIO * as_is, as_is < _JUMP_RATIO * swapped


@numba.njit(cache=True)
def _relative_variance(confidence, p, v, joint):
    """A joint's noise variance relative to a seen joint's at the same depth."""
    return _INFERRED_VARIANCE if confidence[p, v, joint] < 1.0 else 1.0


@numba.njit(cache=True)
def _squared_distance(pos, p, v, joint, x, y, z):
    dx, dy, dz = pos[0, p, v, joint] - x, pos[1, p, v, joint] - y, pos[2, p, v, joint] - z
    return dx * dx + dz * dz + dy * dy


@numba.njit(cache=True)
def _distance(pos, p, v, joint, x, y, z):
    return math.sqrt(_squared_distance(pos, p, v, joint, x, y, z))
