"""Global identities: hand-over between cells, people passing close by, leaving and coming back."""

from __future__ import annotations

import numpy as np
import pytest

from wamt import quaternion
from wamt.identity import Assignment, IdentityParams, IdentityTracker, Sensors, behind_bodies, body_centres
from wamt.joints import N_JOINTS, PARENTS, REST_OFFSETS_M, joint_index
from wamt.pose import Frame, Sightings

DT = 1 / 30


def rest_pose(waist) -> np.ndarray:
    def place(j: int) -> np.ndarray:
        return (np.asarray(waist, float) if PARENTS[j] < 0 else place(PARENTS[j])) + REST_OFFSETS_M[j]

    return np.stack([place(j) for j in range(N_JOINTS)])


def frame(cell: str, t: float, users: dict[int, tuple[float, float]], clear: float = 1.0) -> Frame:
    """A cell's frame with one user per local id, waist at floor position (x, z); the first ``clear`` share
    of each user's joints tracked, the others inferred."""
    if not users:
        return Frame.empty(cell, t, 0)
    ids = np.array(sorted(users))
    confidence = np.where(np.arange(N_JOINTS) < round(clear * N_JOINTS), 1.0, 0.5)
    return Frame.from_arrays(
        cell, t, 0, ids,
        np.stack([rest_pose((users[u][0], 1.0, users[u][1])) for u in ids]),
        np.tile(quaternion.IDENTITY, (len(ids), N_JOINTS, 1)),
        np.tile(confidence, (len(ids), 1)),
    )


def reported(answer: Assignment) -> np.ndarray:
    """The global ids of an assignment's users as a node reports them: -1 for people not yet confirmed."""
    return np.where(answer.confirmed, answer.ids, -1)


def assign(tracker: IdentityTracker, t: float, frames: list[Frame]) -> list[np.ndarray]:
    """The reported global ids of each frame's users, in the order of ``frames``."""
    ids = reported(tracker.assign(Sightings.of_frames(frames), t))
    return np.split(ids, np.cumsum([f.n_users for f in frames])[:-1]) if frames else []


def run(tracker: IdentityTracker, steps) -> list[list[np.ndarray]]:
    """Assign every step's frames; steps: [(t, [frame, ...]), ...]."""
    return [assign(tracker, t, frames) for t, frames in steps]


@pytest.mark.parametrize(("clear", "reported"), [(0.4, [[-1], [-1], [1], [1]]), (0.5, [[1], [1], [1], [1]])])
def test_people_are_reported_once_confirmed_or_at_once_when_seen_clearly(clear, reported):
    """Most of the body inferred: confirmed after three merges; half tracked: no flicker, reported at once."""
    tracker = IdentityTracker(IdentityParams(confirm_after=3))
    out = run(tracker, [(k * DT, [frame("a", k * DT, {7: (0.0, 2.0)}, clear)]) for k in range(4)])
    assert [ids[0].tolist() for ids in out] == reported


def test_a_walker_keeps_one_id_from_one_cell_into_the_next():
    tracker = IdentityTracker()
    steps = []
    for k in range(150):
        t, x = k * DT, -2.0 + k * DT * 1.0
        frames = []
        if x < 0.5:
            frames.append(frame("left", t, {3: (x, 2.5)}))
        if x > -0.5:
            frames.append(frame("right", t, {9: (x + 0.02, 2.5)}))
        steps.append((t, frames))
    ids = {int(g) for assigned in run(tracker, steps) for a in assigned for g in a if g >= 0}
    assert ids == {1}


def test_two_people_passing_close_keep_their_ids():
    tracker = IdentityTracker()
    steps = []
    for k in range(120):
        t = k * DT
        a = (-2.0 + t * 1.0, 2.0)
        b = (2.0 - t * 1.0, 2.25)
        steps.append((t, [frame("a", t, {1: a, 2: b}), frame("b", t, {5: b, 6: a})]))
    out = run(tracker, steps)
    first = out[5]
    for assigned in out[5:]:
        assert assigned[0].tolist() == first[0].tolist()
        assert assigned[1].tolist() == first[1].tolist()
    assert first[0][0] != first[0][1]


def gone_and_back(gone_frames: int, back_at: tuple[float, float], clear: float = 1.0) -> list[list[np.ndarray]]:
    """The ids of a person seen for 10 frames at (0, 2), then by no cell, then as a new user at back_at,
    the ``clear`` share of their joints tracked."""
    tracker = IdentityTracker()
    back = 10 + gone_frames
    steps = [(k * DT, [frame("a", k * DT, {1: (0.0, 2.0)})]) for k in range(10)]
    steps += [(k * DT, [frame("a", k * DT, {})]) for k in range(10, back)]
    steps += [(k * DT, [frame("a", k * DT, {2: back_at}, clear)]) for k in range(back, back + 5)]
    return run(tracker, steps)


def test_someone_who_leaves_and_comes_back_nearby_gets_their_id_again():
    out = gone_and_back(30, (0.4, 2.0))
    assert out[9][0].tolist() == [1] and out[-1][0].tolist() == [1]


def test_someone_back_after_being_lost_is_reported_at_once_under_their_old_id():
    # A known person found again is no flicker, even mostly inferred; a newcomer so is not reported at once.
    out = gone_and_back(30, (0.4, 2.0), clear=0.4)
    assert [ids[0].tolist() for ids in out[-5:]] == [[1]] * 5
    out = gone_and_back(30, (3.0, 2.0), clear=0.4)
    assert out[-5][0].tolist() == [-1] and out[-4][0].tolist() not in ([-1], [1])
    # Unseen for a moment only (not lost), they are reported at once.
    out = gone_and_back(5, (0.1, 2.0))
    assert [ids[0].tolist() for ids in out[-5:]] == [[1]] * 5


def test_someone_lost_for_longer_is_looked_for_farther_away():
    # Lost for 2 s (beyond the 0.5 s of being merely unseen), they may have walked on out of sight.
    assert gone_and_back(60, (2.6, 2.0))[-1][0].tolist() == [1]


def test_someone_new_far_away_is_a_new_person():
    tracker = IdentityTracker()
    steps = [(k * DT, [frame("a", k * DT, {1: (0.0, 2.0)})]) for k in range(10)]
    steps += [(k * DT, [frame("a", k * DT, {2: (4.0, 2.0)})]) for k in range(10, 16)]
    out = run(tracker, steps)
    assert out[-1][0].tolist() == [2]


def test_a_forgotten_person_is_not_reidentified():
    tracker = IdentityTracker(IdentityParams(forget_after_s=0.5))
    steps = [(k * DT, [frame("a", k * DT, {1: (0.0, 2.0)})]) for k in range(10)]
    steps += [(2.0 + k * DT, [frame("a", 2.0 + k * DT, {2: (0.0, 2.0)})]) for k in range(5)]
    out = run(tracker, steps)
    assert out[-1][0].tolist() == [2]


def test_two_users_of_one_cell_nearest_to_the_same_person_are_assigned_optimally():
    tracker = IdentityTracker(IdentityParams(confirm_after=1))
    first = assign(tracker, 0.0, [frame("a", 0.0, {1: (0.0, 2.0), 2: (0.6, 2.0)})])[0]
    # Both now stand nearest to where person 1 was; the cheapest whole pairing keeps each id.
    then = assign(tracker, DT, [frame("b", DT, {5: (0.15, 2.0), 6: (0.25, 2.0)})])[0]
    assert first.tolist() == [1, 2]
    assert then.tolist() == [1, 2]


def test_two_cells_seeing_a_newcomer_in_the_same_merge_give_them_one_id():
    tracker = IdentityTracker(IdentityParams(confirm_after=1))
    assign(tracker, 0.0, [frame("a", 0.0, {1: (0.0, 2.0)})])
    out = assign(tracker, DT, [frame("a", DT, {1: (0.0, 2.0), 2: (3.0, 2.0)}),
                               frame("b", DT, {7: (3.1, 2.0), 8: (0.05, 2.0)})])
    assert out[0].tolist() == [1, 2]
    assert out[1].tolist() == [2, 1]


# A sensor 1 m above the origin looking along +z, tracking skeletons out to 4.5 m in a 70 degree wide view;
# one row per view of a merge.
SENSOR = Sensors(np.array([[0.0, 1.0, 0.0]]), np.array([[0.0, 0.0, 1.0]]), np.array([4.5]), np.array([70.0]))


def test_a_body_hides_what_lies_behind_it_from_its_sensor_within_its_range():
    centres = np.array([[0.0, 1.0, 2.0]])
    points = np.array([
        [0.0, 1.0, 3.0],   # right behind
        [0.35, 0.6, 3.5],  # behind, a little aside and lower: the body's shadow widens with distance
        [0.0, 1.0, 2.1],   # the body itself, give or take its thickness
        [0.0, 1.0, 1.0],   # in front of it
        [1.0, 1.0, 3.0],   # beside its shadow
        [0.0, 1.0, 5.0],   # behind, but beyond the sensor's reach
    ])
    assert behind_bodies(points, SENSOR, centres)[:, 0].tolist() == [True, True, False, False, False, False]
    # A view with no single sensor behind it (a node below).
    unknown = Sensors(np.full((1, 3), np.nan), np.full((1, 3), np.nan), np.full(1, np.nan), np.full(1, np.nan))
    assert not behind_bodies(points, unknown, centres).any()
    # A body near the sensor at the edge of its view hides a cone that partly leaves the view.
    edge = np.array([[0.6, 1.0, 1.0]])
    shadow = np.array([[1.5, 1.0, 2.5], [2.06, 1.0, 2.26]])
    assert behind_bodies(shadow, SENSOR, edge)[:, 0].tolist() == [True, False]


def hiding(tracker: IdentityTracker, t: float, users: dict[int, tuple[float, float]]) -> tuple[list, object]:
    """One merge of cell "a" at the origin (SENSOR): the reported ids of its users, and the assignment."""
    answer = tracker.assign(Sightings.of_frames([frame("a", t, users)]), t, SENSOR)
    return reported(answer).tolist(), answer


def test_a_person_hidden_behind_a_passer_by_stays_predicted_and_keeps_their_id():
    tracker = IdentityTracker()
    # Person A stands 3 m out; B steps in front of them from the side (the tracker drops A as B covers
    # them), and walks on; A reappears, to the tracker a new user.
    steps = [{1: (0.0, 3.0)}] * 10 + [{2: (0.25 - k * 0.01, 2.2)} for k in range(36)]
    steps += [{2: (-0.6, 2.2), 3: (0.02, 3.0)}] * 5
    out = [hiding(tracker, k * DT, users) for k, users in enumerate(steps)]
    a = out[9][0][0]
    assert {ids[0] for ids, _ in out[12:46]} == {a + 1}
    # A, hidden, stays predicted for longer than someone merely unseen (lost_after_s) ...
    for _, answer in out[11:46]:
        assert answer.unseen.tolist() == [a] and answer.hidden.tolist() == [True]
    # ... and is the same person when seen again.
    assert out[-1][0] == [a + 1, a]


def test_a_person_no_body_hides_is_lost_as_usual():
    tracker = IdentityTracker()
    steps = [{1: (0.0, 3.0)}] * 10 + [{2: (1.5, 2.6)}] * 30
    out = [hiding(tracker, k * DT, users) for k, users in enumerate(steps)]
    lost_at = next(k for k, (_, answer) in enumerate(out) if k > 10 and answer.unseen.size == 0)
    assert (lost_at - 9) * DT == pytest.approx(IdentityParams().lost_after_s, abs=1.5 * DT)
    assert not any(answer.hidden.any() for _, answer in out)


@pytest.mark.parametrize(("pace_m_s", "kept"), [(0.0, "hidden_keep_s"), (1.0, "lost_after_s")])
def test_someone_standing_still_whom_the_tracker_drops_stays_predicted_for_longer(pace_m_s, kept):
    # A tracker drops a body half in its view now and then: someone who stood still for the last second is
    # still there; someone walking may have walked on anywhere.
    tracker = IdentityTracker()
    seen = [frame("a", k * DT, {1: (pace_m_s * k * DT, 3.0)}) for k in range(60)]
    dropped = [Frame.empty("a", (60 + k) * DT, 0) for k in range(60)]
    answers = [tracker.assign(Sightings.of_frames([f]), f.timestamp) for f in seen + dropped]
    lost_at = next(k for k, answer in enumerate(answers) if k >= 60 and answer.unseen.size == 0)
    assert (lost_at - 59) * DT == pytest.approx(getattr(IdentityParams(), kept), abs=1.5 * DT)


def sized_frame(t: float, users: dict[int, tuple[float, float, float]], clear: tuple[str, ...] = ()) -> Frame:
    """Cell "a"'s frame: one user per local id, (x, z, scale): waist at floor position (x, z), a rest pose
    scaled by ``scale``; only the ``clear`` joints tracked (the others inferred), or all if none are named."""
    ids = np.array(sorted(users))
    rest = rest_pose((0.0, 1.0, 0.0)) - [0.0, 1.0, 0.0]
    poses = np.stack([rest * users[u][2] + [users[u][0], users[u][2], users[u][1]] for u in ids])
    confidence = np.ones(N_JOINTS)
    if clear:
        confidence[:] = 0.5
        confidence[[joint_index(name) for name in clear]] = 1.0
    return Frame.from_arrays("a", t, 0, ids, poses, np.tile(quaternion.IDENTITY, (len(ids), N_JOINTS, 1)),
                             np.tile(confidence, (len(ids), 1)))


def test_two_people_lost_together_are_told_apart_by_their_size_when_they_come_back():
    tracker = IdentityTracker()
    tall, short = (-1.0, 2.0, 1.1), (1.0, 2.0, 0.9)
    steps = [(k * DT, [sized_frame(k * DT, {1: tall, 2: short})]) for k in range(60)]
    steps += [(k * DT, [frame("a", k * DT, {})]) for k in range(60, 120)]
    # Back after 2 s, each where the other was last seen.
    back = {3: (0.9, 2.0, 1.1), 4: (-0.9, 2.0, 0.9)}
    steps += [(k * DT, [sized_frame(k * DT, back)]) for k in range(120, 125)]
    out = run(tracker, steps)
    assert out[59][0].tolist() == [1, 2]
    assert out[-1][0].tolist() == [1, 2]


@pytest.mark.parametrize(("scale", "person"), [(0.8, 2), (1.1, 1)])
def test_people_lost_together_are_told_apart_by_their_stature_where_a_sighting_holds_no_bone(scale, person):
    """Back after 2 s with only their head and neck clear (no bone seen at both ends), between the spots where
    the two were last seen: the short one or the tall one, by the height of their neck."""
    tracker = IdentityTracker()
    tall, short = (-1.0, 2.0, 1.1), (1.0, 2.0, 0.8)
    steps = [(k * DT, [sized_frame(k * DT, {1: tall, 2: short})]) for k in range(60)]
    steps += [(k * DT, [frame("a", k * DT, {})]) for k in range(60, 120)]
    back = {3: (-0.1, 2.0, scale)}
    steps += [(k * DT, [sized_frame(k * DT, back, clear=("head", "neck"))]) for k in range(120, 125)]
    out = run(tracker, steps)
    assert out[59][0].tolist() == [1, 2]
    assert out[-1][0].tolist() == [person]


@pytest.mark.parametrize(("new_z", "is_them"), [(2.55, False), (2.95, True)])
def test_a_new_user_in_front_of_someone_their_cell_just_lost_is_the_body_that_hides_them(new_z, is_them):
    tracker = IdentityTracker()
    # A stands 3 m out; the tracker loses them for a merge, then finds a new user on their line of sight:
    # 0.45 m in front of them (someone who stepped in, hiding them), or where they stand (A found again).
    steps = [{1: (0.0, 3.0)}] * 10 + [{}] + [{2: (0.05, new_z)}] * 5
    out = [hiding(tracker, k * DT, users) for k, users in enumerate(steps)]
    a = out[9][0][0]
    assert all((ids == [a]) == is_them for ids, _ in out[11:])
    if not is_them:
        # A stays predicted, hidden behind the newcomer, who is someone else.
        assert out[-1][1].unseen.tolist() == [a] and out[-1][1].hidden.tolist() == [True]
        assert out[-1][0] == [a + 1]


def test_a_person_is_predicted_along_the_floor_though_their_seen_centre_rises():
    # Walking at 1 m/s into a low sensor's view: the tracker sees more of the body each frame, and the
    # body's centre rises with it; then the tracker loses them.
    tracker = IdentityTracker()
    for k in range(10):
        frame_ = frame("a", k * DT, {1: (k * DT, 2.0)})
        rising = Sightings.of_frames([frame_])
        rising.positions[..., 1] += 0.05 * k
        tracker.assign(rising, k * DT)
    answer = tracker.assign(Sightings.of_frames([frame("a", 12 * DT, {})]), 12 * DT)
    last_y = float(body_centres(rising.positions, rising.position_confidence)[0, 1])
    (centre,) = answer.unseen_centres
    assert centre[1] == pytest.approx(last_y)
    assert centre[0] > 9 * DT + 0.5 * 3 * DT
