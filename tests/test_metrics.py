"""Metrics on hand-made traces whose answers are known."""

from __future__ import annotations

import math

import numpy as np
import pytest

from wamt.evaluation import EvalTrace
from wamt.joints import MIRROR, N_JOINTS, PARENTS, REST_OFFSETS_M, joint_index
from wamt.kinematics import forward_kinematics
from wamt.metrics import GROUPS, TraceError, error_per_frame_mm, format_table, score

RATE_HZ = 30.0


def _rest_pose_m() -> np.ndarray:
    """(J, 3) metres: the T-pose with the waist 1 m above the floor at the origin."""
    identity = np.tile([0.0, 0.0, 0.0, 1.0], (N_JOINTS, 1))
    positions, _ = forward_kinematics(PARENTS, REST_OFFSETS_M, identity, np.array([0.0, 1.0, 0.0]))
    return positions


def _walking_truth_m(n_frames: int, n_people: int = 1) -> np.ndarray:
    """(F, P, J, 3) metres: people in T-pose walking along +Z at 1 m/s, 2 m apart in x."""
    times = np.arange(n_frames) / RATE_HZ
    offsets = np.zeros((n_frames, n_people, 1, 3))
    offsets[..., 0, 2] = times[:, None]
    offsets[..., 0, 0] = 2.0 * np.arange(n_people)
    return _rest_pose_m()[None, None] + offsets


def _trace(
    positions: np.ndarray,
    truth: np.ndarray,
    *,
    confidence: np.ndarray | None = None,
    output_ids: np.ndarray | None = None,
    views: np.ndarray | None = None,
    times_s: np.ndarray | None = None,
    emitted_s: np.ndarray | None = None,
    tracked: np.ndarray | None = None,
) -> EvalTrace:
    n_frames, n_people = truth.shape[:2]
    times = np.arange(n_frames) / RATE_HZ if times_s is None else times_s
    return EvalTrace(
        strategy="test",
        times_s=times,
        emitted_s=times + 0.01 if emitted_s is None else emitted_s,
        positions=positions,
        confidence=np.ones(truth.shape[:3]) if confidence is None else confidence,
        output_ids=np.tile(np.arange(1, n_people + 1), (n_frames, 1)) if output_ids is None else output_ids,
        truth=truth,
        views=np.ones((n_frames, n_people), dtype=np.int64) if views is None else views,
        nearest_sensor_m=np.full((n_frames, n_people), 2.0),
        tracked=tracked,
    )


def test_perfect_output_scores_zero_error_and_full_coverage():
    truth = _walking_truth_m(20, n_people=2)
    result = score(_trace(truth.copy(), truth))
    assert result["mpjpe_mm"] == 0.0
    assert result["pck50"] == 1.0
    assert result["pck100"] == 1.0
    assert result["completeness"] == 1.0
    assert result["jitter_mm_s2"] == pytest.approx(0.0, abs=1e-6)
    assert result["lr_swap_rate"] == 0.0
    assert result["bone_length_cv"] == pytest.approx(0.0, abs=1e-9)
    assert result["id_switches"] == 0.0
    assert all(v == 0.0 for v in result["mpjpe_mm_by_group"].values())


def test_constant_30_mm_offset_is_30_mm_everywhere_and_never_jitters():
    truth = _walking_truth_m(20)
    offset = np.array([0.018, 0.0, 0.024])  # 30 mm long
    result = score(_trace(truth + offset, truth))
    assert result["mpjpe_mm"] == pytest.approx(30.0)
    assert result["mpjpe_mm_multiview"] is not None and math.isnan(result["mpjpe_mm_multiview"])
    assert result["pck50"] == 1.0
    assert result["pck100"] == 1.0
    assert result["jitter_mm_s2"] == pytest.approx(0.0, abs=1e-6)
    assert result["mpjpe_mm_by_group"] == pytest.approx({name: 30.0 for name in GROUPS})


def test_errors_between_the_thresholds_split_pck50_and_pck100():
    truth = _walking_truth_m(10)
    positions = truth.copy()
    positions[:, :, :12, 0] += 0.075  # half the joints 75 mm off
    result = score(_trace(positions, truth))
    assert result["pck50"] == pytest.approx(0.5)
    assert result["pck100"] == 1.0
    assert result["mpjpe_mm"] == pytest.approx(37.5)


def test_group_errors_come_from_their_own_joints():
    truth = _walking_truth_m(5)
    positions = truth.copy()
    positions[:, :, joint_index("left_foot"), 1] += 0.1
    groups = score(_trace(positions, truth))["mpjpe_mm_by_group"]
    assert groups["feet"] == pytest.approx(50.0)
    assert all(groups[name] == 0.0 for name in GROUPS if name != "feet")


def test_joint_missing_in_half_the_frames_lowers_completeness_and_counts_as_pck_miss():
    truth = _walking_truth_m(10)
    confidence = np.ones(truth.shape[:3])
    confidence[::2, :, joint_index("right_hand")] = 0.0
    positions = truth.copy()
    positions[::2, :, joint_index("right_hand")] = np.nan
    result = score(_trace(positions, truth, confidence=confidence))
    expected = 1.0 - 0.5 / N_JOINTS
    assert result["completeness"] == pytest.approx(expected)
    assert result["pck50"] == pytest.approx(expected)
    assert result["mpjpe_mm"] == 0.0


def test_completeness_and_error_ignore_frames_no_sensor_sees():
    truth = _walking_truth_m(10)
    views = np.ones((10, 1), dtype=np.int64)
    views[5:] = 0
    positions = truth.copy()
    positions[5:] += 1.0  # wild output where no sensor sees the person does not count
    confidence = np.ones(truth.shape[:3])
    confidence[5:] = 0.0
    result = score(_trace(positions, truth, views=views, confidence=confidence))
    assert result["completeness"] == 1.0
    assert result["mpjpe_mm"] == 0.0


def test_tracked_completeness_leaves_out_frames_no_tracker_reported_the_person():
    truth = _walking_truth_m(10)
    confidence = np.ones(truth.shape[:3])
    confidence[:4] = 0.0  # too close for any tracker: in view, but nobody reported
    confidence[8, :, :6] = 0.0  # reported, but the fusion lost six joints
    tracked = np.ones((10, 1), dtype=bool)
    tracked[:4] = False
    result = score(_trace(truth.copy(), truth, confidence=confidence, tracked=tracked))
    assert result["completeness"] == pytest.approx(1.0 - (4 * 24 + 6) / (10 * 24))
    assert result["completeness_tracked"] == pytest.approx(1.0 - 6 / (6 * 24))
    assert math.isnan(score(_trace(truth.copy(), truth))["completeness_tracked"])


def test_multiview_error_uses_only_frames_with_two_views():
    truth = _walking_truth_m(10)
    positions = truth.copy()
    positions[:4, :, :, 1] += 0.01  # 10 mm where one sensor sees
    positions[4:, :, :, 1] += 0.04  # 40 mm where two do
    views = np.where(np.arange(10) < 4, 1, 2)[:, None]
    result = score(_trace(positions, truth, views=views))
    assert result["mpjpe_mm_multiview"] == pytest.approx(40.0)
    assert result["mpjpe_mm"] == pytest.approx((4 * 10 + 6 * 40) / 10)


def test_mirrored_person_is_swapped_and_noisy_one_is_not():
    truth = _walking_truth_m(30, n_people=2)
    rng = np.random.default_rng(3)
    positions = truth + rng.normal(0.0, 0.03, truth.shape)  # 3 cm noise, far above real trackers' jitter
    positions[:, 0] = positions[:, 0][:, MIRROR]
    result = score(_trace(positions, truth))
    assert result["lr_swap_rate"] == pytest.approx(0.5)
    only_noisy = score(_trace(positions[:, 1:], truth[:, 1:]))
    assert only_noisy["lr_swap_rate"] == 0.0
    only_swapped = score(_trace(positions[:, :1], truth[:, :1]))
    assert only_swapped["lr_swap_rate"] == 1.0


def test_a_body_displaced_sideways_keeps_its_labels():
    truth = _walking_truth_m(4)
    across = truth[:, :, joint_index("left_hip")] - truth[:, :, joint_index("right_hip")]
    # Twice the hip width to the left: each right joint lands beyond where its left twin should be.
    displaced = truth + 2.0 * across[:, :, None]
    assert score(_trace(displaced, truth))["lr_swap_rate"] == 0.0
    assert score(_trace(displaced[:, :, MIRROR], truth))["lr_swap_rate"] == 1.0


def test_swapped_legs_alone_count_as_a_swap():
    truth = _walking_truth_m(4)
    positions = truth.copy()
    legs = [joint_index(f"{s}_{j}") for s in ("left", "right") for j in ("hip", "knee", "ankle", "foot")]
    positions[:, :, legs] = truth[:, :, MIRROR[legs]]
    assert score(_trace(positions, truth))["lr_swap_rate"] == 1.0


def test_id_change_is_one_switch_and_gaps_are_not():
    truth = _walking_truth_m(8)
    ids = np.array([[4], [4], [-1], [4], [-1], [-1], [9], [9]])
    confidence = np.where(ids[:, :, None] >= 0, 1.0, 0.0) * np.ones(truth.shape[:3])
    result = score(_trace(truth.copy(), truth, output_ids=ids, confidence=confidence))
    assert result["id_switches"] == 1.0


def test_an_id_another_person_had_before_is_a_swap_and_a_fresh_id_is_not():
    """Two people lost together come back with each other's ids; later the first gets a fresh one."""
    truth = _walking_truth_m(6, n_people=2)
    ids = np.array([[4, 7], [4, 7], [-1, -1], [7, 4], [7, 4], [9, 4]])
    confidence = np.where(ids[:, :, None] >= 0, 1.0, 0.0) * np.ones(truth.shape[:3])
    result = score(_trace(truth.copy(), truth, output_ids=ids, confidence=confidence))
    assert (result["id_switches"], result["id_swaps"]) == (3.0, 2.0)


def test_alternating_error_has_the_known_second_derivative():
    truth = _walking_truth_m(12)
    sign = np.where(np.arange(12) % 2 == 0, 1.0, -1.0)
    positions = truth.copy()
    positions[..., 0] += 0.002 * sign[:, None, None]  # +-2 mm
    result = score(_trace(positions, truth))
    # (e[i+1] - 2 e[i] + e[i-1]) / dt² = 4 * 2 mm / dt²
    assert result["jitter_mm_s2"] == pytest.approx(8.0 * RATE_HZ**2)


def test_jitter_uses_the_frame_times_not_a_fixed_rate():
    times = np.array([0.0, 0.1, 0.3])
    truth = np.zeros((3, 1, N_JOINTS, 3))
    positions = truth.copy()
    positions[:, :, :, 0] = np.array([0.0, 0.0, 0.002])[:, None, None]  # 2 mm jump after a 0.2 s gap
    result = score(_trace(positions, truth, times_s=times))
    # slopes 0 and 10 mm/s, 0.15 s apart
    assert result["jitter_mm_s2"] == pytest.approx(10.0 / 0.15)


def test_jitter_skips_windows_with_a_missing_joint():
    truth = _walking_truth_m(3)
    positions = truth.copy()
    positions[1, :, 0, 0] += 1.0  # a 1 m spike on the head, but the head is missing in the last frame
    confidence = np.ones(truth.shape[:3])
    confidence[2, :, 0] = 0.0
    assert score(_trace(positions, truth, confidence=confidence))["jitter_mm_s2"] == pytest.approx(0.0, abs=1e-6)


def test_bone_length_cv_of_a_stretching_forearm():
    truth = _walking_truth_m(2)
    positions = truth.copy()
    # The forearm is 0.25 m; frame 1 stretches it to 0.35 m by moving the wrist and all beyond it
    # (wrist, hand, fingertip are consecutive), so no other bone changes.
    positions[1, :, joint_index("left_wrist") : joint_index("left_fingertip") + 1, 0] += 0.10
    lengths = np.array([0.25, 0.35])
    expected = lengths.std() / lengths.mean() / len(PARENTS[PARENTS >= 0])
    assert score(_trace(positions, truth))["bone_length_cv"] == pytest.approx(expected)


def test_latency_percentiles_over_output_frames():
    truth = _walking_truth_m(101)
    times = np.arange(101) / RATE_HZ
    emitted = times + np.arange(101) / 1000.0  # 0 .. 100 ms
    result = score(_trace(truth.copy(), truth, emitted_s=emitted))
    assert result["latency_ms_p50"] == pytest.approx(50.0)
    assert result["latency_ms_p99"] == pytest.approx(99.0)


def test_missing_output_is_nan_in_error_per_frame():
    truth = _walking_truth_m(4, n_people=2)
    positions = truth + np.array([0.0, 0.02, 0.0])
    positions[1:3, 1] = np.nan
    confidence = np.ones(truth.shape[:3])
    confidence[1:3, 1] = 0.0
    errors = error_per_frame_mm(_trace(positions, truth, confidence=confidence))
    assert errors.shape == (4, 2)
    np.testing.assert_allclose(errors[:, 0], 20.0)
    assert np.isnan(errors[1:3, 1]).all()


def test_empty_output_leaves_error_metrics_undefined():
    truth = _walking_truth_m(5)
    result = score(_trace(np.full(truth.shape, np.nan), truth, confidence=np.zeros(truth.shape[:3])))
    assert math.isnan(result["mpjpe_mm"])
    assert math.isnan(result["jitter_mm_s2"])
    assert math.isnan(result["lr_swap_rate"])
    assert result["completeness"] == 0.0
    assert result["pck100"] == 0.0


def test_trace_with_a_wrong_shape_names_the_field():
    truth = _walking_truth_m(5)
    with pytest.raises(TraceError, match="confidence has shape"):
        score(_trace(truth.copy(), truth, confidence=np.ones((5, 1, 20))))


def test_trace_with_repeated_times_is_refused():
    truth = _walking_truth_m(3)
    with pytest.raises(TraceError, match="times_s must increase"):
        score(_trace(truth.copy(), truth, times_s=np.array([0.0, 0.1, 0.1])))


def test_table_has_a_row_per_strategy_and_dashes_for_undefined():
    truth = _walking_truth_m(5)
    perfect = score(_trace(truth.copy(), truth))
    table = format_table({"paper": perfect, "broken": {**perfect, "mpjpe_mm_multiview": None}})
    lines = table.splitlines()
    assert len(lines) == 4
    assert lines[0].startswith("| strategy | MPJPE mm |")
    assert lines[2].startswith("| paper | 0.0 | – | 1.000 |")
    assert lines[3].startswith("| broken | 0.0 | – |")


def test_table_tells_a_miss_of_the_completeness_and_swap_targets_from_a_pass():
    # 0.9895 (under the 0.99 target) and 0.00137 (over 0.001) must not round to the targets themselves.
    table = format_table({"wamt": {"completeness": 0.9895, "lr_swap_rate": 0.00137}})
    header, _, row = table.splitlines()
    cells = dict(zip(header.split(" | "), row.split(" | ")))
    assert cells["complete"] == "0.9895"
    assert cells["L/R swaps"] == "0.00137"
