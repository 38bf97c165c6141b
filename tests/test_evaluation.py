"""How the evaluation pairs output people with the true people."""

from __future__ import annotations

import numpy as np

from wamt import quaternion
from wamt.evaluation import _match
from wamt.joints import N_JOINTS, PARENTS, REST_OFFSETS_M
from wamt.pose import Frame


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
