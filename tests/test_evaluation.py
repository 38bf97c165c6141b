"""How the evaluation pairs output people with the true people, and tells what no tracker reported."""

from __future__ import annotations

import dataclasses

import numpy as np

from wamt import quaternion
from wamt.evaluation import _match, evaluate
from wamt.joints import N_JOINTS, PARENTS, REST_OFFSETS_M
from wamt.metrics import score
from wamt.pose import Frame
from wamt.scenario import load_scenario


def rest_pose(x: float) -> np.ndarray:
    def place(j: int) -> np.ndarray:
        return (np.array([x, 1.0, 2.0]) if PARENTS[j] < 0 else place(PARENTS[j])) + REST_OFFSETS_M[j]

    return np.stack([place(j) for j in range(N_JOINTS)])


def output(ids: list[int], xs: list[float]) -> Frame:
    return Frame.from_arrays("root", 0.0, 1, np.array(ids), np.stack([rest_pose(x) for x in xs]),
                             np.tile(quaternion.IDENTITY, (len(ids), N_JOINTS, 1)), np.ones((len(ids), N_JOINTS)))


def test_people_passing_through_one_spot_keep_their_output_ids():
    truth = np.stack([rest_pose(0.00), rest_pose(0.03)])
    # The outputs sit a little the other way round, as noise has it when two people overlap.
    frame = output([7, 9], [0.04, 0.0])
    rows, cols = _match(truth, frame, np.array([7, 9]))
    assert frame.user_ids[cols[np.argsort(rows)]].tolist() == [7, 9]
    rows, cols = _match(truth, frame, np.array([-1, -1]))
    assert frame.user_ids[cols[np.argsort(rows)]].tolist() == [9, 7]


def test_an_output_that_follows_someone_else_is_paired_with_them_once_they_are_apart():
    truth = np.stack([rest_pose(0.0), rest_pose(1.0)])
    frame = output([7, 9], [1.0, 0.0])
    rows, cols = _match(truth, frame, np.array([7, 9]))
    assert frame.user_ids[cols[np.argsort(rows)]].tolist() == [9, 7]


def test_nobody_near_is_not_paired():
    rows, cols = _match(np.stack([rest_pose(0.0)]), output([3], [2.5]), np.array([3]))
    assert rows.size == 0 and cols.size == 0


def test_frames_no_tracker_reported_are_told_apart_from_what_the_fusion_lost(motion_dir):
    # In its first seconds the tram shed's usher walks past the bar's sensor too close for its tracker to fit
    # a body, though the torso is in view: those frames count against completeness but not the tracked one.
    scenario = dataclasses.replace(load_scenario("holdout-tramshed", (motion_dir,)), duration_s=8.0)
    traces, _ = evaluate(scenario, ["wamt"])
    wamt, best = traces
    assert best.strategy == "best-single"
    blind = (wamt.views > 0) & ~wamt.tracked
    assert blind.sum() >= 10
    # What wamt shows of someone no tracker holds is its prediction over a short gap, said to be one.
    assert wamt.confidence[blind].max() <= 0.25
    # The oracle holds a person exactly where some tracker reported them.
    assert np.array_equal((best.confidence > 0).any(axis=-1), best.tracked)
    result = score(wamt)
    assert result["completeness"] < 0.99 < result["completeness_tracked"]
