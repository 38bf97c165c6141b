"""When the node merges, which cells' data it uses, and that calibration and identities apply."""

from __future__ import annotations

import numpy as np
import pytest

from wamt import merge, quaternion
from wamt.calibration import Transform
from wamt.errors import FrameError
from wamt.fusion import FusionSettings, WamtFusion
from wamt.identity import IdentityParams, IdentityTracker
from wamt.joints import N_JOINTS, PARENTS, REST_OFFSETS_M, joint_index
from wamt.node import Node
from wamt.pose import Frame
from wamt.sensor import sensor_model

RATE = 30.0
PERIOD = 1.0 / RATE


def rest_pose(at) -> np.ndarray:
    """(joints, 3) rest-pose positions with the waist at ``at``."""
    def place(j: int) -> np.ndarray:
        base = np.asarray(at, float) if PARENTS[j] < 0 else place(PARENTS[j])
        return base + REST_OFFSETS_M[j]

    return np.stack([place(j) for j in range(N_JOINTS)])


def frame(cell, t, *people, seq=1):
    """A frame of ``cell`` at time t with one user per waist position in ``people``."""
    if not people:
        return Frame.empty(cell, t, seq)
    n = len(people)
    return Frame.from_arrays(
        cell, t, seq, np.arange(1, n + 1),
        np.stack([rest_pose(p) for p in people]),
        np.tile(quaternion.IDENTITY, (n, N_JOINTS, 1)),
        np.ones((n, N_JOINTS)),
    )


def node(*cells, **offsets):
    """A node over these cells, reporting people from their first merge on (no confirmation wait)."""
    placements = {c: Transform(quaternion.IDENTITY, offsets.get(c, np.zeros(3))) for c in cells}
    return Node("root", placements, RATE, identities=IdentityTracker(IdentityParams(confirm_after=1)))


def recording_paper():
    """The paper strategy, keeping every Views it is given: (that list, the strategy)."""
    views = []
    paper = merge.strategy("paper")

    def recording(v):
        views.append(v)
        return paper(v)

    return views, recording


def test_merges_once_every_tracking_cell_has_delivered():
    n = node("a", "b")
    assert n.submit(frame("a", 0.0, (0, 1, 2)), 0.0) is None
    assert n.submit(frame("b", 0.0, (0, 1, 2)), 0.0) is not None
    assert n.submit(frame("a", PERIOD, (0, 1, 2)), PERIOD) is None
    merged = n.submit(frame("b", PERIOD, (0, 1, 2)), PERIOD)
    assert merged is not None and merged.n_users == 1
    assert np.all(merged.weights[0] == 2.0)


def test_empty_pose_invalidates_a_cell_so_the_merge_does_not_wait_for_it():
    n = node("a", "b")
    n.submit(frame("a", 0.0, (0, 1, 2)), 0.0)
    n.submit(frame("b", 0.0), 0.0)
    merged = n.submit(frame("a", PERIOD, (0, 1, 2)), PERIOD)
    assert merged is not None
    assert np.all(merged.weights[0] == 1.0)


def test_deadline_merges_without_the_late_cell():
    n = node("a", "b")
    n.submit(frame("a", 0.0, (0, 1, 2)), 0.0)
    n.submit(frame("b", 0.0, (0, 1, 2)), 0.0)
    assert n.submit(frame("a", PERIOD, (0, 1, 2)), PERIOD) is None
    assert n.poll(0.0 + 1.4 * PERIOD) is None
    merged = n.poll(0.0 + 1.5 * PERIOD)
    assert merged is not None and merged.n_users == 1


def test_a_merge_is_stamped_with_its_data_time_so_a_slow_cells_sighting_does_not_go_back_in_time():
    # Both sensors deliver 3 periods after they look, b half a period later still (a Kinect v1 beside a
    # v2): a merge knows the world only as of its frames' time, whether they show someone or nobody.
    n = node("a", "b")
    lag, slower, merged = 3 * PERIOD, 0.5 * PERIOD, []
    for k in range(4):
        now = k * PERIOD
        n.submit(frame("a", now - lag), now)
        someone = ((0, 1, 2),) if k >= 2 else ()
        merged.append(n.submit(frame("b", now - lag - slower, *someone), now))
    assert [m.n_users for m in merged] == [0, 0, 1, 1]
    stamps = [m.timestamp for m in merged]
    assert stamps == pytest.approx([-lag, PERIOD - lag, 2 * PERIOD - lag - slower, 3 * PERIOD - lag - slower])
    assert np.all(np.diff(stamps) > 0)


def test_a_cell_that_delivers_again_before_the_others_merges_the_overdue_round():
    n = node("a", "b")
    n.submit(frame("a", 0.0, (0, 1, 2)), 0.0)
    n.submit(frame("b", 0.4 * PERIOD, (0, 1, 2)), 0.4 * PERIOD)
    assert n.submit(frame("a", PERIOD, (0, 1, 2)), PERIOD) is None
    # b is late: a's next frame comes before the deadline (1.9 periods), and goes out at once.
    merged = n.submit(frame("a", 2 * PERIOD, (0.1, 1, 2)), 2 * PERIOD)
    assert merged is not None and merged.timestamp == 2 * PERIOD
    # b's late frame then opens the next round, which waits for a again.
    assert n.submit(frame("b", 2.1 * PERIOD, (0.1, 1, 2)), 2.1 * PERIOD) is None
    assert n.submit(frame("a", 3 * PERIOD, (0.1, 1, 2)), 3 * PERIOD) is not None


def test_a_cell_that_sees_nobody_does_not_close_a_round_early():
    n = node("a", "b")
    n.submit(frame("a", 0.0, (0, 1, 2)), 0.0)
    n.submit(frame("b", 0.4 * PERIOD), 0.4 * PERIOD)
    assert n.submit(frame("a", PERIOD, (0, 1, 2)), PERIOD) is not None
    # b sees nobody: its frames bring no news, so they wait for a's next rather than age a's data.
    assert n.submit(frame("b", 1.4 * PERIOD), 1.4 * PERIOD) is None
    assert n.submit(frame("b", 1.9 * PERIOD), 1.9 * PERIOD) is None


def test_a_person_whose_cell_falls_silent_is_predicted_while_one_whose_cell_sees_nobody_goes():
    # Two child nodes (no sensor models): "a" sees one person, "b" another. Then "a" stalls (no frames at
    # all) while "b" reports its person gone (empty frames).
    n = Node("root", {"a": Transform.identity(), "b": Transform.identity()}, RATE, merge.strategy("wamt"),
             identities=IdentityTracker(IdentityParams(confirm_after=1)))
    for k in range(10):
        t = k * PERIOD
        n.submit(frame("a", t, (0.03 * k, 1, 2)), t)
        merged = n.submit(frame("b", t, (3, 1, 2)), t)
    assert merged.n_users == 2
    outputs = []
    for k in range(10, 16):
        t = k * PERIOD
        outputs.append(n.submit(frame("b", t), t))
    # a's person stays, predicted (low confidence) and moving on, while a is silent; b's person is gone.
    late = outputs[-1]
    assert late is not None and late.n_users == 1
    assert late.position_confidence.max() == 0.25 and late.positions[0, 3, 0] > 0.03 * 9
    # Once the prediction runs out (the strategy bridges 0.5 s), the person goes too.
    for k in range(16, 40):
        t = k * PERIOD
        last = n.submit(frame("b", t), t)
    assert last.n_users == 0


def test_data_older_than_two_periods_is_invalid():
    n = node("a", "b")
    n.submit(frame("b", 0.0, (5, 1, 2)), 0.0)
    n.poll(1.5 * PERIOD)
    later = 2.5 * PERIOD
    merged = n.submit(frame("a", later, (0, 1, 2)), later)
    assert merged is not None
    assert n.alive_cells(later) == ["a"]
    seen = np.flatnonzero(merged.position_confidence.max(axis=1) == 1.0)
    assert seen.size == 1 and merged.positions[seen[0], 3, 0] == pytest.approx(0.0)
    assert np.all(merged.weights[seen[0]] == 1.0)
    # The person only the stale cell saw is at most the strategy's brief prediction, never its data.
    others = np.delete(np.arange(merged.n_users), seen)
    assert np.all(merged.position_confidence[others] <= 0.25)


def test_a_person_out_of_sight_for_a_moment_is_predicted_while_in_view_and_then_dropped():
    def watched(name: str) -> Node:
        # A sensor at the origin looking along +Z: it covers 2 m ahead, not 2.5 m aside at 0.3 m depth.
        return Node("root", {"a": Transform.identity()}, RATE,
                    merge.strategy(name), sensors={"a": sensor_model("kinect-v2")},
                    identities=IdentityTracker(IdentityParams(confirm_after=1)))

    n = watched("wamt")
    for k in range(10):
        merged = n.submit(frame("a", k * PERIOD, (0.03 * k, 1, 2)), k * PERIOD)
    assert merged.n_users == 1
    gap = n.submit(frame("a", 10 * PERIOD), 10 * PERIOD)
    assert gap.n_users == 1 and gap.position_confidence.max() == 0.25
    assert gap.positions[0, 3, 0] > 0.03 * 9
    for k in range(11, 30):
        later = n.submit(frame("a", k * PERIOD), k * PERIOD)
    assert later.is_empty
    # A strategy that cannot predict leaves the person out at once.
    paper = watched("paper")
    for k in range(10):
        paper.submit(frame("a", k * PERIOD, (0.03 * k, 1, 2)), k * PERIOD)
    assert paper.submit(frame("a", 10 * PERIOD), 10 * PERIOD).is_empty
    # So does wamt for a person whose predicted place no sensor covers: they walked out of view.
    aside = watched("wamt")
    for k in range(10):
        aside.submit(frame("a", k * PERIOD, (2.5, 1, 0.3)), k * PERIOD)
    assert aside.submit(frame("a", 10 * PERIOD), 10 * PERIOD).is_empty

def test_cells_are_brought_into_the_world_frame_with_their_calibration():
    n = node("a", "b", b=np.array([2.0, 0.0, 0.0]))
    n.submit(frame("a", 0.0, (1, 1, 2)), 0.0)
    merged = n.submit(frame("b", 0.0, (-1, 1, 2)), 0.0)
    assert merged.n_users == 1
    np.testing.assert_allclose(merged.positions[0, 3], [1.0, 1.0, 2.0])
    assert np.all(merged.weights[0] == 2.0)


def test_two_people_seen_by_two_cells_get_two_ids_and_merge_separately():
    n = node("a", "b")
    n.submit(frame("a", 0.0, (0, 1, 2), (3, 1, 2)), 0.0)
    merged = n.submit(frame("b", 0.0, (3.02, 1, 2), (0.02, 1, 2)), 0.0)
    assert merged.n_users == 2
    waists = merged.positions[:, 3, 0]
    np.testing.assert_allclose(sorted(waists), [0.01, 3.01])
    assert np.all(merged.weights == 2.0)


def test_identity_is_kept_from_frame_to_frame():
    n = node("a")
    first = n.submit(frame("a", 0.0, (0, 1, 2), (3, 1, 2)), 0.0)
    second = n.submit(frame("a", PERIOD, (0.05, 1, 2), (3.05, 1, 2)), PERIOD)
    assert first.user_ids.tolist() == second.user_ids.tolist()
    by_id = dict(zip(second.user_ids.tolist(), second.positions[:, 3, 0]))
    first_by_id = dict(zip(first.user_ids.tolist(), first.positions[:, 3, 0]))
    for uid in by_id:
        assert abs(by_id[uid] - first_by_id[uid]) < 0.1


def test_nobody_seen_gives_empty_frames_not_errors():
    n = node("a", "b")
    n.submit(frame("a", 0.0), 0.0)
    merged = n.submit(frame("b", 0.0), 0.0)
    assert merged is not None and merged.is_empty
    assert merged.cell == "root"


def test_frame_from_unknown_cell_is_rejected_by_name():
    n = node("a")
    with pytest.raises(FrameError, match="'zz'"):
        n.submit(frame("zz", 0.0, (0, 1, 2)), 0.0)


def test_the_strategy_sees_each_sensor_where_the_calibration_in_force_puts_it():
    views, recording = recording_paper()
    n = Node("root", {"a": Transform.identity()}, RATE, strategy=recording,
             sensors={"a": sensor_model("kinect-v2")}, identities=IdentityTracker(IdentityParams(confirm_after=1)))
    n.submit(frame("a", 0.0, (0, 1, 2)), 0.0)
    # As a node does when its parent sends a new calibration.
    n.world_from_cell = {"a": Transform.from_position_orientation((1.0, 0.0, 0.0), (90.0, 0.0, 0.0))}
    n.submit(frame("a", PERIOD, (0, 1, 2)), PERIOD)
    np.testing.assert_allclose(views[0].sensor_positions, [[0.0, 0.0, 0.0]])
    np.testing.assert_allclose(views[0].sensor_axes, [[0.0, 0.0, 1.0]], atol=1e-12)
    np.testing.assert_allclose(views[1].sensor_positions, [[1.0, 0.0, 0.0]])
    np.testing.assert_allclose(views[1].sensor_axes, [[1.0, 0.0, 0.0]], atol=1e-12)
    assert views[1].noise_m[0] == sensor_model("kinect-v2").noise_m


def test_someone_not_yet_confirmed_is_merged_but_left_out_of_the_output():
    # The strategy follows them from their first sighting, so its filters and mirror decisions have that
    # history behind them at the first frame shown.
    views, recording = recording_paper()
    n = Node("root", {"a": Transform.identity()}, RATE, strategy=recording,
             identities=IdentityTracker(IdentityParams(confirm_after=2)))
    # Mostly inferred joints: no body a tracker shows clearly, so not confirmed at once.
    inferred = Frame.from_arrays("a", 0.0, 1, np.array([1]), rest_pose((0, 1, 2))[None],
                                 np.tile(quaternion.IDENTITY, (1, N_JOINTS, 1)), np.full((1, N_JOINTS), 0.5))
    first = n.submit(inferred, 0.0)
    second = n.submit(frame("a", PERIOD, (0, 1, 2), seq=2), PERIOD)
    assert first is not None and first.n_users == 0
    assert second.n_users == 1 and [v.person_ids.tolist() for v in views] == [second.user_ids.tolist()] * 2


def test_learned_profiles_are_handed_to_the_nodes_below_under_their_own_ids():
    fusion = WamtFusion(FusionSettings(profile_seconds=0.2))
    n = Node("root", {"pc-a": Transform.identity(), "pc-b": Transform.identity()}, RATE, fusion,
             identities=IdentityTracker(IdentityParams(confirm_after=1)))
    for k in range(15):
        t = k * PERIOD
        a = frame("pc-a", t, (0, 1, 2), seq=k + 1)
        b = frame("pc-b", t, (0, 1, 2), seq=k + 1)
        b = Frame(b.cell, b.timestamp, b.sequence, np.array([42]), b.positions, b.rotations,
                  b.position_confidence, b.rotation_confidence, b.weights)
        n.submit(a, t)
        n.submit(b, t)
    handed = n.profiles_for({"pc-b"})
    assert list(handed) == ["pc-b"] and list(handed["pc-b"]) == [42]
    (person,) = fusion.skeleton_profiles()
    np.testing.assert_array_equal(handed["pc-b"][42], fusion.skeleton_profiles()[person])
    assert n.adopt_profiles({person: handed["pc-b"][42]}) == 1
    assert Node("x", {"a": Transform.identity()}, RATE, merge.strategy("paper")).profiles_for({"a"}) == {}


def users_frame(t: float, users: dict[int, tuple[float, float, float]], seq: int) -> Frame:
    """Cell "a"'s frame at time t: one user per local id, waist at the given point."""
    ids = np.array(sorted(users))
    return Frame.from_arrays(
        "a", t, seq, ids, np.stack([rest_pose(users[u]) for u in ids]),
        np.tile(quaternion.IDENTITY, (len(ids), N_JOINTS, 1)), np.ones((len(ids), N_JOINTS)),
    )


@pytest.mark.parametrize("front_x", [0.0, -1.5])
def test_someone_hidden_behind_another_is_predicted_for_half_a_second_and_keeps_their_id(front_x):
    """B stands 1 m behind A (front_x 0) or clear of them (front_x -1.5) when the sensor loses B for 1 s."""
    n = Node("root", {"a": Transform.identity()}, RATE, WamtFusion(FusionSettings()),
             sensors={"a": sensor_model("kinect-v2")}, identities=IdentityTracker(IdentityParams(confirm_after=1)))
    a, b = (front_x, 1.0, 2.0), (0.05, 1.0, 3.0)
    script = [{1: a, 2: b}] * 15 + [{1: a}] * 30 + [{1: a, 3: b}] * 5
    outputs = [n.submit(users_frame(k * PERIOD, users, k + 1), k * PERIOD) for k, users in enumerate(script)]
    b_id = outputs[14].user_ids[np.argmax(outputs[14].positions[:, 0, 2])]
    held = [b_id in out.user_ids for out in outputs[15:45]]
    # Predicted in the output for half a second, as anyone unseen (a pose predicted longer is mostly wrong).
    assert all(held[:14]) and not any(held[16:])
    predicted = outputs[25].position_confidence[list(outputs[25].user_ids).index(b_id)]
    assert (predicted == 0.25).all()
    # Kept while hidden, or lost and found again where last seen: B when seen again.
    assert b_id in outputs[-1].user_ids and outputs[-1].n_users == 2


def two_views() -> Node:
    """Sensors a and b at the origin, a looking along +Z, b turned 80 degrees towards +X: between 35 and 45
    degrees from +Z neither sees anyone."""
    turned = Transform(quaternion.from_axis_angle(np.array([0.0, 1.0, 0.0]), np.radians(80.0)), np.zeros(3))
    return Node("root", {"a": Transform.identity(), "b": turned}, RATE, WamtFusion(FusionSettings()),
                sensors={"a": sensor_model("kinect-v2"), "b": sensor_model("kinect-v2")},
                identities=IdentityTracker(IdentityParams(confirm_after=1)))


def test_someone_who_left_every_view_does_not_come_back_by_being_predicted_into_one():
    """A walker leaves a's view at 2.4 m/s towards b's; b shows nobody where they are predicted."""
    n = two_views()
    outputs = []
    for k in range(40):
        x = 0.45 + 0.08 * k
        seen = (x, 1.0, 3.0) if x <= 2.05 else None
        n.submit(frame("b", k * PERIOD, seq=k + 1), k * PERIOD)
        outputs.append(n.submit(frame("a", k * PERIOD, *([seen] if seen else []), seq=k + 1), k * PERIOD))
    present = [out.n_users == 1 for out in outputs]
    gone = present.index(False)
    assert 20 <= gone <= 24
    # Predicted on, they would enter b's view (beyond 2.9 m) 0.35 s after a lost them: within the bridge.
    assert not any(present[gone:])


@pytest.mark.parametrize(("degrees", "held"), [(35.5, True), (40.0, False)])
def test_someone_dropped_just_outside_a_view_as_calibrated_is_bridged(degrees, held):
    """A bystander 3 m away at this angle from a's axis (its view ends at 35 degrees, but a calibration a
    degree off would move that edge), whom a's tracker reports and then loses for five frames."""
    n = two_views()
    at = (3.0 * np.tan(np.radians(degrees)), 1.0, 3.0)
    outputs = []
    for k in range(30):
        n.submit(frame("b", k * PERIOD, seq=k + 1), k * PERIOD)
        seen = not 15 <= k < 20
        outputs.append(n.submit(frame("a", k * PERIOD, *([at] if seen else []), seq=k + 1), k * PERIOD))
    kept = [out.n_users == 1 for out in outputs[15:20]]
    assert all(kept) if held else not any(kept)
    assert outputs[-1].n_users == 1


@pytest.mark.parametrize("torso_confidence", [1.0, 0.5])
def test_someone_lost_with_their_torso_inferred_at_a_view_s_edge_is_kept_for_a_moment_only(torso_confidence):
    """A person 3 degrees inside the edge of a's view, where its tracker infers what it cannot quite see,
    whom a loses: with their torso seen clearly, a tracker's dropout, bridged; inferred, they were walking
    out of the view, and their prediction inside it is soon given up."""
    n = Node("root", {"a": Transform.identity()}, RATE, merge.strategy("wamt"),
             sensors={"a": sensor_model("kinect-v2")}, identities=IdentityTracker(IdentityParams(confirm_after=1)))
    waist = (2.0 * np.tan(np.radians(32.0)), 1.0, 2.0)
    confidence = np.ones((1, N_JOINTS))
    confidence[0, joint_index("torso")] = torso_confidence
    for k in range(30):
        seen = Frame.from_arrays("a", k * PERIOD, k + 1, np.array([1]), rest_pose(waist)[None],
                                 np.tile(quaternion.IDENTITY, (1, N_JOINTS, 1)), confidence)
        assert n.submit(seen, k * PERIOD).n_users == 1
    kept = [n.submit(frame("a", k * PERIOD, seq=k + 1), k * PERIOD).n_users == 1 for k in range(30, 45)]
    if torso_confidence == 1.0:
        assert all(kept[:14])
    else:
        assert all(kept[:2]) and not any(kept[4:])


def test_someone_lost_close_to_a_sensor_whose_torso_its_view_still_holds_is_kept():
    # A person 1 m in front of a Kinect v1, standing: its 43 degree vertical field holds their torso (0.35 m
    # below the sensor's axis) but not the centre of their body (0.45 m below it), the mean of torso, waist,
    # neck and hips. Its tracker drops them, as trackers do that close: they are still there.
    n = Node("root", {"a": Transform.identity()}, RATE, merge.strategy("wamt"),
             sensors={"a": sensor_model("kinect-v1")}, identities=IdentityTracker(IdentityParams(confirm_after=1)))
    waist = (0.0, -0.55, 1.0)
    for k in range(30):
        assert n.submit(frame("a", k * PERIOD, waist, seq=k + 1), k * PERIOD).n_users == 1
    kept = [n.submit(frame("a", k * PERIOD, seq=k + 1), k * PERIOD).n_users == 1 for k in range(30, 45)]
    assert all(kept[:14]), kept
