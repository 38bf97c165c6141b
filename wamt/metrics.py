"""Scores of one merge strategy's output against ground truth, vectorised over an ``EvalTrace``.

F frames, P true people, J = 24 joints. An output joint is *present* where its confidence is > 0 and its
position is finite; a true person is *seen* in a frame where at least one sensor holds its torso
(``views >= 1``) and its true position is finite. Shares are in [0, 1]; a metric with nothing to
average over is NaN.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from types import MappingProxyType

import numpy as np

from wamt.errors import WamtError
from wamt.evaluation import EvalTrace
from wamt.joints import JOINT_NAMES, MIRROR, N_JOINTS, PARENTS, joint_index

__all__ = [
    "TraceError",
    "GROUPS",
    "score",
    "validate_trace",
    "error_per_frame_mm",
    "format_table",
]


class TraceError(WamtError):
    """An ``EvalTrace`` has inconsistent shapes or timestamps; the message names the field."""


#: Joint groups of ``mpjpe_mm_by_group``, in report order; every joint is in exactly one.
GROUPS: Mapping[str, tuple[str, ...]] = MappingProxyType(
    {
        "head": ("head", "neck"),
        "torso": ("torso", "waist", "left_collar", "right_collar", "left_hip", "right_hip"),
        "arms": ("left_shoulder", "right_shoulder", "left_elbow", "right_elbow"),
        "hands": tuple(f"{s}_{j}" for s in ("left", "right") for j in ("wrist", "hand", "fingertip")),
        "legs": tuple(f"{s}_{j}" for s in ("left", "right") for j in ("knee", "ankle")),
        "feet": ("left_foot", "right_foot"),
    }
)

# (J,) group number of each joint (position in GROUPS), for one bincount per group sum.
_GROUP_OF_JOINT = np.array(
    [next(g for g, names in enumerate(GROUPS.values()) if name in names) for name in JOINT_NAMES], dtype=np.intp
)

# Left-side joints of the limbs tested for a left/right swap; their mirrors are the right side.
_LEFT_ARM = np.array([joint_index(f"left_{j}") for j in ("shoulder", "elbow", "wrist", "hand", "fingertip")])
_LEFT_LEG = np.array([joint_index(f"left_{j}") for j in ("hip", "knee", "ankle", "foot")])

# Where a body is, for the swap test: its hips and shoulders.
_CORE = np.array([joint_index(f"{s}_{j}") for s in ("left", "right") for j in ("hip", "shoulder")])

# (B,) child and parent joint of every bone (each joint but the root).
_BONE_CHILD = np.flatnonzero(PARENTS >= 0)
_BONE_PARENT = PARENTS[_BONE_CHILD]

# Table columns: result key, header, format of the value (completeness and swaps to the digits their
# targets, 0.99 and 0.001, need to be told apart from a miss).
_COLUMNS: tuple[tuple[str, str, str], ...] = (
    ("mpjpe_mm", "MPJPE mm", "{:.1f}"),
    ("mpjpe_mm_multiview", "MPJPE ≥2 views mm", "{:.1f}"),
    ("pck50", "PCK@50 mm", "{:.3f}"),
    ("pck100", "PCK@100 mm", "{:.3f}"),
    ("completeness", "complete", "{:.4f}"),
    ("completeness_tracked", "complete (tracked)", "{:.4f}"),
    ("jitter_mm_s2", "jitter mm/s²", "{:.0f}"),
    ("lr_swap_rate", "L/R swaps", "{:.5f}"),
    ("bone_length_cv", "bone CV", "{:.3f}"),
    ("id_switches", "ID switches", "{:.0f}"),
    ("id_swaps", "ID swaps", "{:.0f}"),
    ("latency_ms_p50", "latency p50 ms", "{:.1f}"),
    ("latency_ms_p99", "latency p99 ms", "{:.1f}"),
)


def validate_trace(trace: EvalTrace) -> None:
    """Raise TraceError unless every array has the shape its docstring promises and times increase."""
    if np.ndim(trace.output_ids) != 2:
        raise TraceError(
            f"trace {trace.strategy!r}: output_ids has shape {np.shape(trace.output_ids)}, "
            "expected (frames, people)"
        )
    n_frames, n_people = np.shape(trace.output_ids)
    expected = {
        "times_s": (n_frames,),
        "emitted_s": (n_frames,),
        "positions": (n_frames, n_people, N_JOINTS, 3),
        "confidence": (n_frames, n_people, N_JOINTS),
        "truth": (n_frames, n_people, N_JOINTS, 3),
        "views": (n_frames, n_people),
        "nearest_sensor_m": (n_frames, n_people),
    }
    if trace.tracked is not None:
        expected["tracked"] = (n_frames, n_people)
    for name, shape in expected.items():
        actual = np.shape(getattr(trace, name))
        if actual != shape:
            raise TraceError(
                f"trace {trace.strategy!r}: {name} has shape {actual}, expected {shape} "
                f"(frames, people from output_ids {np.shape(trace.output_ids)}, {N_JOINTS} joints)"
            )
    if n_frames > 1 and not np.all(np.diff(trace.times_s) > 0):
        raise TraceError(f"trace {trace.strategy!r}: times_s must increase strictly from frame to frame")


def _present(trace: EvalTrace) -> np.ndarray:
    """(F, P, J) bool: the output holds this joint."""
    return (trace.confidence > 0) & np.isfinite(trace.positions).all(axis=-1)


def _comparable(trace: EvalTrace) -> np.ndarray:
    """(F, P, J) bool: the output holds this joint and its truth exists, so an error is defined."""
    return _present(trace) & np.isfinite(trace.truth).all(axis=-1)


def _seen(trace: EvalTrace, min_views: int = 1) -> np.ndarray:
    """(F, P, J) bool: the true joint exists and its person is seen by at least ``min_views`` sensors."""
    return (trace.views >= min_views)[:, :, None] & np.isfinite(trace.truth).all(axis=-1)


def _error_mm(trace: EvalTrace) -> np.ndarray:
    """(F, P, J) float64, mm: distance of each output joint from the truth, NaN where either is missing."""
    return np.linalg.norm(trace.positions - trace.truth, axis=-1) * 1000.0


def _masked_mean(values: np.ndarray, mask: np.ndarray, axis: int | tuple[int, ...] | None = None) -> np.ndarray:
    """Mean of ``values`` where ``mask``, NaN where nothing is selected (without numpy's warning)."""
    total = np.where(mask, values, 0.0).sum(axis=axis)
    count = mask.sum(axis=axis)
    return np.divide(total, count, out=np.full(np.shape(total), np.nan), where=count > 0)


def mpjpe_mm(trace: EvalTrace, min_views: int = 1) -> float:
    """Mean error, mm, of present joints in frames whose person at least ``min_views`` sensors see."""
    mask = _present(trace) & _seen(trace, min_views)
    return float(_masked_mean(_error_mm(trace), mask))


def mpjpe_mm_by_group(trace: EvalTrace) -> dict[str, float]:
    """``mpjpe_mm`` per joint group of GROUPS (views >= 1)."""
    mask = _present(trace) & _seen(trace)
    per_joint_sum = np.where(mask, _error_mm(trace), 0.0).sum(axis=(0, 1))
    sums = np.bincount(_GROUP_OF_JOINT, weights=per_joint_sum, minlength=len(GROUPS))
    counts = np.bincount(_GROUP_OF_JOINT, weights=mask.sum(axis=(0, 1)), minlength=len(GROUPS))
    means = np.divide(sums, counts, out=np.full(len(GROUPS), np.nan), where=counts > 0)
    return {name: float(m) for name, m in zip(GROUPS, means)}


def pck(trace: EvalTrace, threshold_mm: float) -> float:
    """Share of true joints (views >= 1) whose output is present and within ``threshold_mm``."""
    seen = _seen(trace)
    hit = _present(trace) & (_error_mm(trace) <= threshold_mm)
    return float(_masked_mean(hit.astype(np.float64), seen))


def completeness(trace: EvalTrace) -> float:
    """Share of true joints present in the output, over frames where >= 1 sensor sees the torso."""
    return float(_masked_mean(_present(trace).astype(np.float64), _seen(trace)))


def completeness_tracked(trace: EvalTrace) -> float:
    """Share of true joints present in the output, over frames where a cell's tracker reported the person:
    what the fusion dropped of what it was given. Unlike ``completeness`` it leaves out the rig's blind spots
    (a torso in view, too close for the tracker to fit a body) and takes in a tracker's glimpses of someone
    whose torso is just beyond its view's edge; NaN where the trace does not know."""
    if trace.tracked is None:
        return math.nan
    given = trace.tracked[:, :, None] & np.isfinite(trace.truth).all(axis=-1)
    return float(_masked_mean(_present(trace).astype(np.float64), given))


def jitter_mm_s2(trace: EvalTrace) -> float:
    """Mean norm, mm/s², of the second time derivative of the error vector (output - truth).

    Uses the three-point formula for non-uniform spacing, over every three consecutive frames in which
    the joint is present; differentiating the error rather than the output removes the true motion.
    """
    times = np.asarray(trace.times_s, dtype=np.float64)
    if times.size < 3:
        return math.nan
    error = (trace.positions - trace.truth) * 1000.0  # (F, P, J, 3) mm
    valid = _comparable(trace)
    dt = np.diff(times)[:, None, None, None]  # (F-1, 1, 1, 1) s
    velocity = np.diff(error, axis=0) / dt  # (F-1, P, J, 3) mm/s, between frames
    accel = 2.0 * np.diff(velocity, axis=0) / (dt[1:] + dt[:-1])  # (F-2, P, J, 3) mm/s², at frames 1..F-2
    run = valid[:-2] & valid[1:-1] & valid[2:]
    return float(_masked_mean(np.linalg.norm(np.where(run[..., None], accel, 0.0), axis=-1), run))


def _body_offset_m(trace: EvalTrace, comparable: np.ndarray) -> np.ndarray:
    """(F, P, 3) where the output body is against the truth's: the mean offset of the hips and shoulders
    present in both, zero where none is."""
    core = comparable[:, :, _CORE, None]
    count = np.maximum(core.sum(axis=2), 1)
    return (np.where(core, trace.positions[:, :, _CORE], 0.0).sum(axis=2)
            - np.where(core, trace.truth[:, :, _CORE], 0.0).sum(axis=2)) / count


def _limb_cost_m(
    trace: EvalTrace, left: np.ndarray, comparable: np.ndarray, offset_m: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(F, P) summed distance to the truth of one limb's joints with labels as given and mirrored,
    over the left/right pairs present on both sides, the output taken back by its body's offset_m (F, P,
    3), and (F, P) whether any such pair exists."""
    joints = np.concatenate([left, MIRROR[left]])  # (2L,) both sides
    pair = comparable[:, :, left] & comparable[:, :, MIRROR[left]]  # (F, P, L)
    pair2 = np.concatenate([pair, pair], axis=-1)  # (F, P, 2L) one flag per joint of the pair
    truth = trace.truth[:, :, joints] + offset_m[:, :, None]
    as_given = np.linalg.norm(trace.positions[:, :, joints] - truth, axis=-1)
    mirrored = np.linalg.norm(trace.positions[:, :, MIRROR[joints]] - truth, axis=-1)
    cost = np.where(pair2, as_given, 0.0).sum(axis=-1)
    cost_mirrored = np.where(pair2, mirrored, 0.0).sum(axis=-1)
    return cost, cost_mirrored, pair.any(axis=-1)


def lr_swap_rate(trace: EvalTrace) -> float:
    """Share of frames with the person present in the output whose arms or legs are labelled mirrored.

    A limb counts as swapped when the summed distance of all its joints to the truth is smaller with left
    and right exchanged (MIRROR) than as labelled, each pose relative to its hips and shoulders, so that
    only labels count, not where the body is. Summing over the whole limb keeps joint noise, which is
    small against the shoulder or hip width, from flipping the test the way one noisy joint near the
    midline would in a per-joint comparison.
    """
    swapped = np.zeros(np.shape(trace.output_ids), dtype=bool)
    comparable = _comparable(trace)
    # A body displaced sideways by more than half its width has its labels right all the same: the
    # displacement is MPJPE's to count, not a swap.
    offset_m = _body_offset_m(trace, comparable)
    for left in (_LEFT_ARM, _LEFT_LEG):
        cost, cost_mirrored, defined = _limb_cost_m(trace, left, comparable, offset_m)
        swapped |= defined & (cost_mirrored < cost)
    person_present = _present(trace).any(axis=-1)
    return float(_masked_mean(swapped.astype(np.float64), person_present))


def bone_length_cv(trace: EvalTrace) -> float:
    """Coefficient of variation (population std / mean) of each output bone's length over the frames
    in which both its ends are present, averaged over bones and people with at least two such frames."""
    present = _present(trace)
    both = present[:, :, _BONE_CHILD] & present[:, :, _BONE_PARENT]  # (F, P, B)
    length = np.linalg.norm(trace.positions[:, :, _BONE_CHILD] - trace.positions[:, :, _BONE_PARENT], axis=-1)
    mean = _masked_mean(length, both, axis=0)  # (P, B) m
    variance = _masked_mean((length - mean) ** 2, both, axis=0)
    defined = (both.sum(axis=0) >= 2) & (mean > 0)
    cv = np.sqrt(variance, where=defined, out=np.zeros_like(variance)) / np.where(defined, mean, 1.0)
    return float(_masked_mean(cv, defined))


def id_switches(trace: EvalTrace) -> int:
    """Changes of the output id matched to each true person between consecutive valid ids, summed."""
    return int(_switches(trace.output_ids)[0].size)


def id_swaps(trace: EvalTrace) -> int:
    """Switches to an id that was matched to another true person before: an identity passed from one person
    to another, which an application shows as one person becoming someone else."""
    ids = np.asarray(trace.output_ids)
    frames, people = _switches(ids)
    return sum(bool(np.any(np.delete(ids[:f], p, axis=1) == ids[f, p])) for f, p in zip(frames, people))


def _switches(output_ids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The frames and true people (k,) where the output id matched to the person differs from the one
    matched to them last (gaps with no id do not count)."""
    ids = np.asarray(output_ids)
    n_frames = ids.shape[0]
    if n_frames < 2:
        return np.zeros(0, dtype=np.intp), np.zeros(0, dtype=np.intp)
    valid = ids >= 0
    # Frame of the latest valid id at or before each frame (-1 before the first), carried forward.
    frame = np.arange(n_frames)[:, None]
    latest = np.maximum.accumulate(np.where(valid, frame, -1), axis=0)
    previous = latest[:-1]  # (F-1, P) latest valid frame before frames 1..F-1
    previous_id = np.take_along_axis(ids, np.maximum(previous, 0), axis=0)
    switch = valid[1:] & (previous >= 0) & (ids[1:] != previous_id)
    frames, people = np.nonzero(switch)
    return frames + 1, people


def latency_ms(trace: EvalTrace, percentile: float) -> float:
    """Percentile of (emitted - frame time), ms, over the output frames."""
    delay_ms = (np.asarray(trace.emitted_s) - np.asarray(trace.times_s)) * 1000.0
    return float(np.percentile(delay_ms, percentile)) if delay_ms.size else math.nan


def score(trace: EvalTrace) -> dict[str, float | dict[str, float]]:
    """Every metric of one trace, keyed as in the report; NaN where a metric is undefined."""
    validate_trace(trace)
    return {
        "mpjpe_mm": mpjpe_mm(trace),
        "mpjpe_mm_multiview": mpjpe_mm(trace, min_views=2),
        "mpjpe_mm_by_group": mpjpe_mm_by_group(trace),
        "pck50": pck(trace, 50.0),
        "pck100": pck(trace, 100.0),
        "completeness": completeness(trace),
        "completeness_tracked": completeness_tracked(trace),
        "jitter_mm_s2": jitter_mm_s2(trace),
        "lr_swap_rate": lr_swap_rate(trace),
        "bone_length_cv": bone_length_cv(trace),
        "id_switches": float(id_switches(trace)),
        "id_swaps": float(id_swaps(trace)),
        "latency_ms_p50": latency_ms(trace, 50.0),
        "latency_ms_p99": latency_ms(trace, 99.0),
    }


def error_per_frame_mm(trace: EvalTrace) -> np.ndarray:
    """(F, P) float64, mm: mean error of the present joints of each person and frame, NaN where none."""
    return _masked_mean(_error_mm(trace), _comparable(trace), axis=-1)


def _cell(value: object, fmt: str) -> str:
    """One table cell; None and NaN (undefined metrics) show as a dash."""
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "–"
    return fmt.format(value)


def format_table(results: Mapping[str, Mapping[str, object]]) -> str:
    """Markdown table of the main metrics, one row per strategy (in the mapping's order)."""
    header = "| strategy | " + " | ".join(label for _, label, _ in _COLUMNS) + " |"
    rule = "|---|" + "---:|" * len(_COLUMNS)
    rows = [
        f"| {strategy} | " + " | ".join(_cell(metrics.get(key), fmt) for key, _, fmt in _COLUMNS) + " |"
        for strategy, metrics in results.items()
    ]
    return "\n".join([header, rule, *rows])
