"""Which poses belong to the same person: cells' local user ids -> global person ids.

Each cell's users are matched to the known people by the distance of their body centres in world
coordinates from where each person is predicted to be (optimal assignment within a gate, per cell, all
cells of a merge at once). A cell keeps the person it was paired with before while the pairing stays
inside the gate, so identities do not hop between people who pass close by. A user no known person is
near is a newcomer, whom the other cells seeing them in the same merge join by position.

A person's life: *tentative* when first seen, *confirmed* once seen in ``confirm_after`` merges or seen
clearly (``confirm_clear_share`` of the joints tracked, not inferred) in one (only confirmed people are
reported), *lost* when unseen for ``lost_after_s`` (``hidden_keep_s`` for someone who was standing still:
a tracker drops a body half in its view now and then, and someone standing has not walked off) and then
*re-identified* if someone appears within ``reidentify_m`` of where they were predicted to be (farther, at
``search_speed_m_s``, the longer they have been lost: they walked on out of sight), and reported again at
once, until they are forgotten after ``forget_after_s``.

People lost together are told apart by their size as well: the lengths of a few bones and their stature
(the height of their neck above the floor), learned from every sighting, weigh in the re-identification of
someone lost.

Where the node knows the cells' sensors, bodies hide one another: a person unseen but predicted behind a
user's body, in view of that user's sensor, stays predicted, not lost, for up to ``hidden_keep_s`` while
hidden so. And a tracker that loses someone because a body stepped in front of them finds that body
instead: a new user of a cell, well in front of someone that cell lost within ``lost_after_s`` and no other
cell still follows, with nobody else near, is someone else (who hides them), not them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numba
import numpy as np
from scipy.optimize import linear_sum_assignment

from .compiled import Kernel
from .joints import joint_index
from .pose import Sightings
from .table import CellCodes, KeyedTable, pair_keys

__all__ = ["Assignment", "IdentityParams", "IdentityTracker", "Sensors", "behind_bodies", "body_centres"]

_CORE = np.array([joint_index(n) for n in ("torso", "waist", "neck", "left_hip", "right_hip")])


@dataclass(frozen=True)
class IdentityParams:
    gate_m: float = 0.7
    keep_bonus_m: float = 0.3
    # One merge's flicker is nobody, new or found again; from the second merge on, a person is reported.
    # A body a tracker sees this share of clearly (not inferred) is no flicker: reported at once.
    confirm_after: int = 2
    confirm_clear_share: float = 0.5
    lost_after_s: float = 0.5
    reidentify_m: float = 1.5
    search_speed_m_s: float = 1.5
    forget_after_s: float = 6.0
    max_speed_m_s: float = 3.0
    hidden_keep_s: float = 1.5


# A cost no match may have: the gate's refusal, finite so that an assignment always exists.
_FAR = 1e6
# Someone whose body centre moved less than this pace over the last window of sightings stands still.
_STILL_WINDOW_S = 1.0
_STILL_M_S = 0.3

# Seen from its sensor, a standing body hides what lies within this radius of its centre's line of sight on
# the floor, scaled with distance (a torso and arms), and beyond it by more than this depth (a body's own
# thickness and the trackers' depth noise).
_HIDING_RADIUS_M = 0.3
_HIDING_DEPTH_M = 0.15
# A cell's new user this much nearer to it than someone it just lost stands in front of them: about a body's
# thickness, more than a partly seen body's centre wanders.
_IN_FRONT_DEPTH_M = 0.25
_FLOOR = np.array([0, 2])


@dataclass(frozen=True, eq=False)
class Sensors:
    """One sensor per view (or per user), world coordinates: positions (n, 3) metres, axes (n, 3) unit view
    directions, range_m (n,) the farthest it tracks skeletons, fov_h_deg (n,) its horizontal field of
    view; NaN where no single sensor stands behind a view (a node below)."""

    positions: np.ndarray
    axes: np.ndarray
    range_m: np.ndarray
    fov_h_deg: np.ndarray

    def __getitem__(self, index: np.ndarray) -> Sensors:
        return Sensors(self.positions[index], self.axes[index], self.range_m[index], self.fov_h_deg[index])


def behind_bodies(points: np.ndarray, sensors: Sensors, centres: np.ndarray) -> np.ndarray:
    """(k, users) whether each world point (k, 3) lies behind each user's body centre (users, 3) and in
    view of that user's sensor (users,), world metres, on the floor plane (bodies stand upright, and their
    centres' heights vary with what the trackers see); False where the sensor is unknown."""
    offset = points[:, None, _FLOOR] - sensors.positions[None, :, _FLOOR]
    looking = sensors.axes[:, _FLOOR]
    looking = looking / np.maximum(np.linalg.norm(looking, axis=-1), 1e-9)[:, None]
    distance = np.linalg.norm(offset, axis=-1)
    in_view = np.einsum("kuc,uc->ku", offset, looking) >= distance * np.cos(np.radians(sensors.fov_h_deg / 2))
    return _shadowed(points, sensors, centres, _HIDING_DEPTH_M) & in_view & (distance <= sensors.range_m)


def _shadowed(points: np.ndarray, sensors: Sensors, centres: np.ndarray, depth_m: float) -> np.ndarray:
    """(k, users) whether each world point (k, 3) lies in the shadow of each user's body (centres (users, 3))
    seen from that user's sensor (users,), more than depth_m beyond the body, on the floor plane; False
    where the sensor is unknown."""
    at = sensors.positions[:, _FLOOR]
    ray = centres[:, _FLOOR] - at
    depth = np.linalg.norm(ray, axis=-1)
    axis = ray / np.maximum(depth, 1e-9)[:, None]
    offset = points[:, None, _FLOOR] - at[None]
    along = np.einsum("kuc,uc->ku", offset, axis)
    across = np.linalg.norm(offset - along[..., None] * axis[None], axis=-1)
    return (along > depth + depth_m) & (across * depth < _HIDING_RADIUS_M * along)


# Bones whose lengths tell people apart where their positions cannot (both lost for seconds): the spine,
# upper arms, thighs and shins, as (parent, child) joints. (Strategy wamt's skeleton profile belongs to the
# merge; association comes before any merge, for every strategy.)
_SIZE_BONES = np.array([[joint_index(a), joint_index(b)] for a, b in (
    ("waist", "torso"), ("torso", "neck"), ("left_shoulder", "left_elbow"), ("right_shoulder", "right_elbow"),
    ("left_hip", "left_knee"), ("right_hip", "right_knee"), ("left_knee", "left_ankle"),
    ("right_knee", "right_ankle"))])
# A person's sizes (bone lengths, stature): the mean of their sightings, a running mean once there are this
# many.
_SIZE_SAMPLES = 300.0
# A size is told from at least this many bones seen at both ends; a difference in size (the mean log
# ratio of bone lengths) costs a re-identification this many metres per unit.
_SIZE_MIN_BONES = 3
_SIZE_COST_M = 15.0
# Stature needs one clear joint, the neck (the floor is at y = 0), where a first sighting at a view's edge
# often holds no bone at both ends: a child among adults, or someone a head taller, is told apart by it.
# Someone crouching is shorter for a while, so it weighs less than the bones.
_NECK = joint_index("neck")
_STATURE_COST_M = 10.0


@Kernel
def _sizes_into(positions, confidence, bones, neck, out):
    """Into out (users, B + 1): each user's lengths of ``bones`` (B, 2) joint pairs, then the height of
    joint ``neck``, metres, NaN where an end is not tracked."""
    n_bones = bones.shape[0]
    for u in range(out.shape[0]):
        for b in range(n_bones):
            i, j = bones[b, 0], bones[b, 1]
            if confidence[u, i] >= 1.0 and confidence[u, j] >= 1.0:
                dx = positions[u, j, 0] - positions[u, i, 0]
                dy = positions[u, j, 1] - positions[u, i, 1]
                dz = positions[u, j, 2] - positions[u, i, 2]
                out[u, b] = math.sqrt(dx * dx + dy * dy + dz * dz)
            else:
                out[u, b] = math.nan
        out[u, n_bones] = positions[u, neck, 1] if confidence[u, neck] >= 1.0 else math.nan


def _sizes(positions: np.ndarray, confidence: np.ndarray) -> np.ndarray:
    """(users, B + 1) metres: each user's _SIZE_BONES lengths, then their stature; NaN where not tracked."""
    sizes = np.empty((positions.shape[0], len(_SIZE_BONES) + 1))
    _sizes_into(positions, confidence, _SIZE_BONES, _NECK, sizes)
    return sizes


def _size_cost_m(sizes: np.ndarray, known: np.ndarray) -> np.ndarray:
    """(users, people) metres a re-identification costs for the users' sizes (users, B + 1) against the
    people's (people, B + 1) (see _sizes)."""
    with np.errstate(invalid="ignore", divide="ignore"):
        stature = np.abs(np.log(sizes[:, None, -1] / known[None, :, -1]))
    return (_SIZE_COST_M * _size_mismatch(sizes[:, :-1], known[:, :-1])
            + _STATURE_COST_M * np.where(np.isfinite(stature), stature, 0.0))


def _size_mismatch(lengths: np.ndarray, known: np.ndarray) -> np.ndarray:
    """(users, people) |mean log ratio| of users' bone lengths (users, bones) to people's (people, bones),
    0 where fewer than _SIZE_MIN_BONES are known on both."""
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio = np.log(lengths[:, None, :] / known[None, :, :])
    both = np.isfinite(ratio)
    count = both.sum(axis=-1)
    mean = np.where(both, ratio, 0.0).sum(axis=-1) / np.maximum(count, 1)
    return np.where(count >= _SIZE_MIN_BONES, np.abs(mean), 0.0)


def body_centres(positions: np.ndarray, position_confidence: np.ndarray) -> np.ndarray:
    """(users, 3) metres from positions (users, joints, 3) and their confidence (users, joints): mean of
    the tracked core joints (all tracked joints if no core joint is)."""
    out = np.empty((positions.shape[0], 3))
    _centres(positions, position_confidence, out)
    return out


@Kernel
def _centres(positions, confidence, out):
    all_joints = np.arange(positions.shape[1])
    for u in range(positions.shape[0]):
        if not _mean_of(positions, confidence, u, _CORE, out):
            _mean_of(positions, confidence, u, all_joints, out)


@numba.njit(cache=True)
def _mean_of(positions, confidence, u, joints, out):
    """Into out[u]: the mean of user u's tracked ones of ``joints`` (zero if none is); whether any is."""
    count = 0
    x = y = z = 0.0
    for j in joints:
        if confidence[u, j] > 0:
            count += 1
            x, y, z = x + positions[u, j, 0], y + positions[u, j, 1], z + positions[u, j, 2]
    n = max(count, 1)
    out[u, 0], out[u, 1], out[u, 2] = x / n, y / n, z / n
    return count > 0


@Kernel
def _nearest(centres, centre, velocity, unseen_s, lost_after_s, gate_m, reidentify_m, search_speed_m_s, kept,
             bonus, extra, view, cost, rows, contested):
    """Into cost (users, people): each user's distance from each person's predicted centre (less the
    bonus for the person the user was paired with, kept[u]) plus extra (users, people) metres, _FAR where
    the distance is beyond the person's gate; into rows (users,): the nearest person within the gate, -1
    for none; into contested (views,): the views where two users are nearest to the same person.

    A person (centre, velocity (people, 3), unseen for unseen_s (people,)) is predicted along their
    velocity for at most lost_after_s, since someone out of sight may well have stopped or turned round;
    the gate is gate_m, or once they are lost, reidentify_m growing at search_speed_m_s."""
    predicted = np.empty(centre.shape)
    gate = np.empty(unseen_s.size)
    for k in range(unseen_s.size):
        horizon = min(max(unseen_s[k], 0.0), lost_after_s)
        for axis in range(3):
            predicted[k, axis] = centre[k, axis] + velocity[k, axis] * horizon
        lost_s = unseen_s[k] - lost_after_s
        gate[k] = reidentify_m + search_speed_m_s * lost_s if lost_s > 0 else gate_m
    n_users, n_people = cost.shape
    claimed = np.zeros((contested.size, n_people), dtype=np.bool_)
    for u in range(n_users):
        nearest, least = 0, math.inf
        for k in range(n_people):
            dx = centres[u, 0] - predicted[k, 0]
            dy = centres[u, 1] - predicted[k, 1]
            dz = centres[u, 2] - predicted[k, 2]
            distance = math.sqrt(dx * dx + dy * dy + dz * dz)
            if kept[u] == k:
                distance -= bonus
            cost[u, k] = distance + extra[u, k] if distance <= gate[k] else _FAR
            if cost[u, k] < least:
                nearest, least = k, cost[u, k]
        rows[u] = nearest if least < _FAR else -1
        if rows[u] >= 0:
            contested[view[u]] |= claimed[view[u], nearest]
            claimed[view[u], nearest] = True


@Kernel
def _move(rows, centres, now, max_speed_m_s, lost_after_s, centre, velocity, last_seen, hidden_s, hits):
    """Each person (table rows) to the mean of the centres (users, 3) of the users who are them (rows
    (users,)), with a velocity along the floor smoothed from the step and bounded by max_speed_m_s; someone
    back after more than lost_after_s neither seen nor kept hidden (hidden_s: when last kept so) starts
    counting merges (hits) and their velocity afresh; in place."""
    counts = np.zeros(centre.shape[0], dtype=np.int64)
    totals = np.zeros(centre.shape)
    for u in range(rows.size):
        counts[rows[u]] += 1
        for axis in range(3):
            totals[rows[u], axis] += centres[u, axis]
    for k in range(counts.size):
        if counts[k] == 0:
            continue
        x, y, z = totals[k, 0] / counts[k], totals[k, 1] / counts[k], totals[k, 2] / counts[k]
        dt = now - last_seen[k]
        if hits[k] > 0 and now - max(last_seen[k], hidden_s[k]) > lost_after_s:
            hits[k] = 0
            velocity[k, 0], velocity[k, 1], velocity[k, 2] = 0.0, 0.0, 0.0
        if hits[k] > 0 and dt > 1e-3:
            # People walk, they do not fly: a body's centre rises and falls with how much of it the trackers
            # see, and that rise would both lift the prediction and, within the speed bound, slow it down.
            sx, sz = (x - centre[k, 0]) / dt, (z - centre[k, 2]) / dt
            speed = math.sqrt(sx * sx + sz * sz)
            if speed > max_speed_m_s:
                scale = max_speed_m_s / speed
                sx, sz = sx * scale, sz * scale
            velocity[k, 0] = 0.7 * velocity[k, 0] + 0.3 * sx
            velocity[k, 2] = 0.7 * velocity[k, 2] + 0.3 * sz
        centre[k, 0], centre[k, 1], centre[k, 2] = x, y, z
        last_seen[k] = now
        hits[k] += 1


@Kernel
def _learn_sizes(rows, sizes, most, known, samples):
    """Fold each user's sizes (users, S; NaN where unknown) into the person they are (rows (users,)):
    known (people, S) metres, the mean of their sightings (a running mean after ``most``), and samples
    (people, S) how many; in place."""
    total = np.zeros(known.shape)
    count = np.zeros(known.shape)
    for u in range(rows.size):
        for b in range(sizes.shape[1]):
            if math.isfinite(sizes[u, b]):
                total[rows[u], b] += sizes[u, b]
                count[rows[u], b] += 1.0
    for k in range(known.shape[0]):
        for b in range(known.shape[1]):
            if count[k, b] > 0:
                n = min(samples[k, b], most)
                mean = total[k, b] / count[k, b]
                known[k, b] = mean if n == 0 else (known[k, b] * n + mean) / (n + 1)
                samples[k, b] += 1.0


@Kernel
def _confirm_clear(rows, confidence, share, confirm_after, hits):
    """Confirm at once (hits (people,) at least confirm_after) each person a user (table rows (users,)) shows
    clearly: at least ``share`` of its joints tracked, not inferred (confidence (users, joints) 1); in
    place."""
    n_joints = confidence.shape[1]
    for u in range(rows.size):
        clear = 0
        for j in range(n_joints):
            clear += confidence[u, j] >= 1.0
        if clear >= share * n_joints:
            hits[rows[u]] = max(hits[rows[u]], confirm_after)


@dataclass(frozen=True, eq=False)
class Assignment:
    """One merge's identities: ``ids`` (users,) the global id of each stacked user and ``confirmed``
    (users,) whether that person is confirmed (only they are reported); ``unseen`` (k,) the confirmed people
    no cell saw in this merge who are not lost yet, ``unseen_centres`` (k, 3) where their bodies are
    predicted to be, world metres, and ``hidden`` (k,) which of them are predicted behind someone's body,
    seen from a sensor."""

    ids: np.ndarray
    confirmed: np.ndarray
    unseen: np.ndarray
    unseen_centres: np.ndarray
    hidden: np.ndarray


def _people_table() -> KeyedTable:
    return KeyedTable({"centre": np.zeros(3), "velocity": np.zeros(3), "last_seen": 0.0, "hidden_s": -math.inf,
                       "hits": 0, "confirmed": False, "sizes_m": np.full(len(_SIZE_BONES) + 1, np.nan),
                       "size_samples": np.zeros(len(_SIZE_BONES) + 1),
                       # Where and when the current window of sightings began, and whether the person
                       # stood still over the last one.
                       "still_from_m": np.full(3, np.nan), "still_from_s": -math.inf, "still": False})


def _pairing_table() -> KeyedTable:
    return KeyedTable({"person": -1})


def _lost_by_table() -> KeyedTable:
    return KeyedTable({"at_s": -math.inf})


@dataclass
class IdentityTracker:
    """Global ids for the users of many cells, kept from merge to merge.

    State: the people (key: global id; their centre and velocity, when last seen, when last kept hidden,
    in how many merges since found or found again, whether ever confirmed, their sizes and from how many
    sightings),
    the pairing of the last merge (key: :func:`~wamt.table.pair_keys` of cell code and user id) and when
    a cell last lost a person it was following (key: pair_keys of cell code and global id).
    """

    params: IdentityParams = field(default_factory=IdentityParams)
    _people: KeyedTable = field(default_factory=_people_table)
    _pairing: KeyedTable = field(default_factory=_pairing_table)
    _lost_by: KeyedTable = field(default_factory=_lost_by_table)
    _codes: CellCodes = field(default_factory=CellCodes)
    _next_id: int = 1

    def assign(self, sightings: Sightings, now: float, sensors: Sensors | None = None) -> Assignment:
        """The global id of each stacked user and whether they are confirmed people (the merge follows the
        others but leaves them out of its output), and the people out of sight for less than
        ``lost_after_s`` (``hidden_keep_s`` while hidden). sensors: each view's sensor (None: none known)."""
        self._forget(now)
        centres = body_centres(sightings.positions, sightings.position_confidence)
        # Every user of the merge has a pairing row; one new to the merge starts paired with nobody (-1).
        codes = self._codes(sightings.cells)[sightings.view]
        paired = self._pairing.rows(pair_keys(codes, sightings.user_ids))
        before = self._pairing.columns["person"][paired]
        sizes = _sizes(sightings.positions, sightings.position_confidence)
        in_front = self._in_front(codes, sightings.view, before, centres, sensors, now)
        rows = self._match(sightings, before, centres, sizes, in_front, now)
        rows = self._welcome(sightings.view, centres, rows)
        ids = self._people.keys[rows]
        self._pairing.columns["person"][paired] = ids
        # Only this merge's pairings count next time: a user who was not seen here is no longer tracked.
        # (A merge's pairs are distinct: a cell's user ids are.)
        if len(self._pairing) > paired.size:
            current = np.zeros(len(self._pairing), dtype=bool)
            current[paired] = True
            self._remember_lost(~current, now)
            self._pairing.keep(current)
        self._update(rows, centres, sizes, now)
        people = self._people.columns
        _confirm_clear(rows, sightings.position_confidence, self.params.confirm_clear_share,
                       self.params.confirm_after, people["hits"])
        # A known person found again is no flicker: reported at once, as someone out of sight for a moment is.
        confirmed = people["confirmed"] | (people["hits"] >= self.params.confirm_after)
        people["confirmed"] |= confirmed
        unseen, predicted, hidden = self._out_of_sight(confirmed, sightings, centres, sensors, now)
        return Assignment(ids, confirmed[rows], unseen, predicted, hidden)

    def _out_of_sight(
        self, confirmed: np.ndarray, sightings: Sightings, centres: np.ndarray, sensors: Sensors | None, now: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The confirmed people (``confirmed`` (people,)) no cell saw in this merge who are kept: their ids
        (k,), where their bodies are predicted (k, 3) and whether each is hidden behind a user's body (k,)."""
        people, p = self._people.columns, self.params
        since = now - people["last_seen"]
        unseen = np.flatnonzero(confirmed & (since > 0.0) & (since <= max(p.lost_after_s, p.hidden_keep_s)))
        if unseen.size == 0:  # mostly: everyone is in view
            return unseen, np.zeros((0, 3)), np.zeros(0, dtype=bool)
        last = people["centre"][unseen]
        predicted = last + people["velocity"][unseen] * since[unseen, None]
        hidden = np.zeros(unseen.size, dtype=bool)
        if sensors is not None:
            # Where last seen or where predicted: a velocity from a body half in view is not much to go by.
            users = sensors[sightings.view]
            hidden = (behind_bodies(last, users, centres) | behind_bodies(predicted, users, centres)).any(axis=1)
        kept = (since[unseen] <= p.lost_after_s) | ((hidden | people["still"][unseen])
                                                    & (since[unseen] <= p.hidden_keep_s))
        people["hidden_s"][unseen[kept & hidden]] = now
        return self._people.keys[unseen[kept]], predicted[kept], hidden[kept]

    def _remember_lost(self, gone: np.ndarray, now: float) -> None:
        """Note which cell lost whom: the pairings ``gone`` (bool per pairing row) whose users left."""
        person = self._pairing.columns["person"][gone]
        following = person >= 0
        if following.any():
            rows = self._lost_by.rows(pair_keys(self._pairing.keys[gone][following] >> 32, person[following]))
            self._lost_by.columns["at_s"][rows] = now

    def _in_front(
        self, codes: np.ndarray, view: np.ndarray, before: np.ndarray, centres: np.ndarray,
        sensors: Sensors | None, now: float,
    ) -> np.ndarray | None:
        """(users, people) bool: which new users (paired with nobody before) are a body that stepped in front
        of a person their cell just lost, and so are not that person; None for none. codes, view (users,):
        each user's cell code and view; sensors: each view's sensor."""
        p = self.params
        if len(self._lost_by):
            self._lost_by.keep(self._lost_by.columns["at_s"] >= now - p.lost_after_s)
        fresh = np.flatnonzero(before < 0)
        if sensors is None or fresh.size == 0 or len(self._lost_by) == 0:
            return None
        cell, lost_id = self._lost_by.keys >> 32, self._lost_by.keys & 0xFFFFFFFF
        rows = self._people.find(lost_id)
        # Someone another cell still follows is in sight: a new user in front of them may be them.
        gone = (rows >= 0) & ~(lost_id[:, None] == before[None, before >= 0]).any(axis=1)
        if not gone.any():
            return None
        cell, rows = cell[gone], rows[gone]
        people = self._people.columns
        unseen_s = np.clip(now - people["last_seen"], 0.0, p.lost_after_s)
        predicted = people["centre"] + people["velocity"] * unseen_s[:, None]  # (people, 3)
        # In line, whether or not the prediction is still in view: a tracker often loses someone at its edge.
        hidden = _shadowed(predicted[rows], sensors[view[fresh]], centres[fresh], _IN_FRONT_DEPTH_M)
        hidden &= cell[:, None] == codes[fresh][None, :]  # (lost, fresh)
        # Among others near, who stepped in front of whom is anyone's guess.
        near = np.linalg.norm(centres[fresh, None] - predicted[None], axis=-1) <= p.gate_m  # (fresh, people)
        hidden &= (near.sum(axis=1)[None, :] - near[:, rows].T) == 0
        if not hidden.any():
            return None
        out = np.zeros((before.size, len(self._people)), dtype=bool)
        lost, user = np.nonzero(hidden)
        out[fresh[user], rows[lost]] = True
        return out

    def _match(
        self, sightings: Sightings, before: np.ndarray, centres: np.ndarray, sizes: np.ndarray,
        in_front: np.ndarray | None, now: float,
    ) -> np.ndarray:
        """The row of the known person each user is, -1 for none: optimal within each view. ``before``: the
        id of the person each user was paired with in the last merge, -1 for none; sizes: the users' bone
        lengths and stature (see _sizes); in_front: (users, people) the pairs that may not match (see
        :meth:`_in_front`)."""
        view = sightings.view
        people = self._people.columns
        n_users, n_people = centres.shape[0], len(self._people)
        if n_users == 0 or n_people == 0:
            return np.full(n_users, -1, dtype=np.int64)
        p = self.params
        # The person paired before may have been forgotten since.
        kept = self._people.find(before)
        # Where someone lost may be is vague: their size tells them apart from others lost as well.
        extra = np.zeros((n_users, n_people))
        unseen_s = now - people["last_seen"]
        lost = np.flatnonzero(unseen_s - p.lost_after_s > 0)
        if lost.size:
            extra[:, lost] = _size_cost_m(sizes, people["sizes_m"][lost])
        if in_front is not None:
            extra[in_front] = _FAR
        cost = np.empty((n_users, n_people))
        rows = np.empty(n_users, dtype=np.int64)
        # Distinct nearest people within a view reach the lower bound (the sum of row minima), so they are
        # the optimal assignment; only a view where two users want the same person needs solving.
        contested = np.zeros(sightings.n_views, dtype=np.bool_)
        _nearest(centres, people["centre"], people["velocity"], unseen_s, p.lost_after_s,
                 p.gate_m, p.reidentify_m, p.search_speed_m_s, kept, p.keep_bonus_m, extra, view, cost, rows,
                 contested)
        for v in np.flatnonzero(contested):
            mine = np.flatnonzero(view == v)
            users_of_v, chosen = linear_sum_assignment(cost[mine])
            ok = cost[mine[users_of_v], chosen] < _FAR
            rows[mine] = -1
            rows[mine[users_of_v[ok]]] = chosen[ok]
        return rows

    def _welcome(self, view: np.ndarray, centres: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """``rows`` with every unmatched user made a newcomer, or matched to one that another view of the
        same merge saw within the gate."""
        strangers = np.flatnonzero(rows < 0)
        if strangers.size == 0:
            return rows
        owner = np.full(strangers.size, -1, dtype=np.int64)
        founders: list[int] = []
        views_of: list[set[int]] = []
        # Strangers are few, and each may join a newcomer made by a view before it in this merge.
        for k, u in enumerate(strangers):
            v = int(view[u])
            others = [n for n, seen in enumerate(views_of) if v not in seen]
            if others:
                distance = np.linalg.norm(centres[[founders[n] for n in others]] - centres[u], axis=-1)
                best = int(distance.argmin())
                if distance[best] <= self.params.gate_m:
                    owner[k] = others[best]
                    views_of[others[best]].add(v)
                    continue
            owner[k] = len(founders)
            founders.append(int(u))
            views_of.append({v})
        ids = np.arange(self._next_id, self._next_id + len(founders), dtype=np.int64)
        self._next_id += len(founders)
        # Adding rows may move those of the known people.
        known = self._people.keys[rows[rows >= 0]]
        self._people.rows(ids)
        rows[rows >= 0] = self._people.find(known)
        rows[strangers] = self._people.find(ids[owner])
        return rows

    def _update(self, rows: np.ndarray, centres: np.ndarray, sizes: np.ndarray, now: float) -> None:
        """Move the people seen to the mean of their sightings, smoothing their velocity, and learn their
        sizes (users, B + 1; see _sizes)."""
        people = self._people.columns
        _move(rows, centres, now, self.params.max_speed_m_s, self.params.lost_after_s, people["centre"],
              people["velocity"], people["last_seen"], people["hidden_s"], people["hits"])
        _learn_sizes(rows, sizes, _SIZE_SAMPLES, people["sizes_m"], people["size_samples"])
        self._note_stillness(np.unique(rows), now)

    def _note_stillness(self, rows: np.ndarray, now: float) -> None:
        """For the people seen (rows) whose window of sightings is over: whether they stood still over it.
        The pace between two sightings a window apart, not the smoothed velocity: a half-seen body's centre
        jitters by more than a slow walk's step between two merges."""
        people = self._people.columns
        due = rows[now - people["still_from_s"][rows] >= _STILL_WINDOW_S]
        if due.size == 0:
            return
        moved = np.sqrt(np.square(people["centre"][due] - people["still_from_m"][due]).sum(axis=-1))
        people["still"][due] = moved < _STILL_M_S * (now - people["still_from_s"][due])
        people["still_from_m"][due] = people["centre"][due]
        people["still_from_s"][due] = now

    def _forget(self, now: float) -> None:
        self._people.keep(self._people.columns["last_seen"] >= now - self.params.forget_after_s)
