"""The evaluation report: a Markdown file with the score tables and PNG plots beside it.

matplotlib is an optional dependency (``pip install wamt[report]``), imported only when a report is
written, so the tracker itself never needs it. Figures are built with matplotlib's object API, not
pyplot, so writing a report changes no global plotting state of the caller.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from wamt.errors import WamtError
from wamt.evaluation import EvalTrace, ScenarioMap
from wamt.joints import ROOT
from wamt.metrics import GROUPS, error_per_frame_mm, format_table

__all__ = [
    "ReportError",
    "write_report",
    "format_group_table",
    "ERROR_OVER_TIME_PNG",
    "ERROR_BY_DISTANCE_PNG",
    "MAP_PNG",
]

ERROR_OVER_TIME_PNG = "error_over_time.png"
ERROR_BY_DISTANCE_PNG = "error_by_distance.png"
MAP_PNG = "map.png"

_DPI = 120
_DISTANCE_BINS = 10
# Frames whose error exceeds this multiple of the first strategy's median are marked on the map.
_LARGE_ERROR_FACTOR = 2.0


class ReportError(WamtError):
    """A report cannot be written: matplotlib is missing or there is nothing to report."""


def _figure_class() -> Any:
    """matplotlib's Figure, or ReportError saying how to install it."""
    try:
        from matplotlib.figure import Figure
    except ImportError as err:
        raise ReportError("writing a report needs matplotlib: pip install wamt[report]") from err
    return Figure


def _mean_over_people(error_mm: np.ndarray) -> np.ndarray:
    """(F, P) -> (F,) mean of the finite errors per frame, NaN where there are none."""
    finite = np.isfinite(error_mm)
    count = finite.sum(axis=1)
    total = np.where(finite, error_mm, 0.0).sum(axis=1)
    return np.divide(total, count, out=np.full(count.shape, np.nan), where=count > 0)


def _plot_error_over_time(figure_class: Any, traces: Sequence[EvalTrace], path: Path) -> None:
    fig = figure_class(figsize=(8.0, 4.0), layout="constrained")
    ax = fig.add_subplot()
    for trace in traces:
        ax.plot(trace.times_s, _mean_over_people(error_per_frame_mm(trace)), label=trace.strategy, lw=1.2)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("mean joint error (mm)")
    ax.set_ylim(bottom=0.0)
    ax.grid(alpha=0.3)
    ax.legend()
    fig.savefig(path, dpi=_DPI)


def _distance_edges_m(traces: Sequence[EvalTrace]) -> np.ndarray:
    """(bins + 1,) metres: common bin edges spanning every finite nearest-sensor distance."""
    distances = np.concatenate([np.ravel(t.nearest_sensor_m) for t in traces])
    distances = distances[np.isfinite(distances)]
    if distances.size == 0:
        return np.array([0.0, 1.0])
    low, high = float(distances.min()), float(distances.max())
    return np.linspace(low, max(high, low + 1e-3), _DISTANCE_BINS + 1)


def _binned_mean(values: np.ndarray, keys: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """(bins,) mean of the finite ``values`` whose ``keys`` fall in each bin, NaN for empty bins."""
    ok = np.isfinite(values) & np.isfinite(keys)
    total, _ = np.histogram(keys[ok], bins=edges, weights=values[ok])
    count, _ = np.histogram(keys[ok], bins=edges)
    return np.divide(total, count, out=np.full(total.shape, np.nan), where=count > 0)


def _plot_error_by_distance(figure_class: Any, traces: Sequence[EvalTrace], path: Path) -> None:
    edges = _distance_edges_m(traces)
    centres = 0.5 * (edges[1:] + edges[:-1])
    fig = figure_class(figsize=(8.0, 4.0), layout="constrained")
    ax = fig.add_subplot()
    for trace in traces:
        means = _binned_mean(np.ravel(error_per_frame_mm(trace)), np.ravel(trace.nearest_sensor_m), edges)
        ax.plot(centres, means, marker="o", label=trace.strategy)
    ax.set_xlabel("distance from the torso to the nearest sensor (m)")
    ax.set_ylabel("mean joint error (mm)")
    ax.set_ylim(bottom=0.0)
    ax.grid(alpha=0.3)
    ax.legend()
    fig.savefig(path, dpi=_DPI)


def _draw_layout(ax: Any, scenario: ScenarioMap) -> None:
    """Rooms as outlined rectangles and each sensor's field of view as a wedge from its near to far range."""
    from matplotlib import colormaps
    from matplotlib.patches import Rectangle, Wedge

    for name, corner_a, corner_b in scenario.rooms:
        (x0, x1), (z0, z1) = sorted((corner_a[0], corner_b[0])), sorted((corner_a[1], corner_b[1]))
        ax.add_patch(Rectangle((x0, z0), x1 - x0, z1 - z0, fill=False, ec="0.3", lw=1.5))
        ax.annotate(name, (x0, z0), xytext=(4, 4), textcoords="offset points", color="0.3", fontsize=8)
    palette = colormaps["tab10"]
    for number, sensor in enumerate(scenario.sensors):
        x, _, z = sensor.position_m
        # Yaw 0 looks along +Z (angle 90 degrees from +X in the x/z plane), yaw 90 along +X (angle 0).
        centre_deg = 90.0 - sensor.yaw_deg
        colour = palette(number % palette.N)
        wedge = Wedge(
            (x, z),
            sensor.range_max_m,
            centre_deg - sensor.fov_h_deg / 2.0,
            centre_deg + sensor.fov_h_deg / 2.0,
            width=sensor.range_max_m - sensor.range_min_m,
            fc=colour,
            ec=colour,
            alpha=0.2,
        )
        ax.add_patch(wedge)
        ax.plot([x], [z], marker="s", color=colour, ms=6)
        ax.annotate(sensor.name, (x, z), xytext=(4, -10), textcoords="offset points", fontsize=8)


def _plot_map(figure_class: Any, scenario: ScenarioMap, first: EvalTrace, path: Path) -> None:
    fig = figure_class(figsize=(7.0, 7.0), layout="constrained")
    ax = fig.add_subplot()
    _draw_layout(ax, scenario)
    waist = np.asarray(first.truth)[:, :, ROOT, :]  # (F, P, 3) metres
    for person in range(waist.shape[1]):
        ax.plot(
            waist[:, person, 0],
            waist[:, person, 2],
            color="k",
            lw=1.0,
            label="true paths" if person == 0 else None,
        )
    error = error_per_frame_mm(first)
    finite = error[np.isfinite(error)]
    if finite.size:
        large = np.isfinite(error) & (error > _LARGE_ERROR_FACTOR * float(np.median(finite)))
        ax.scatter(
            waist[..., 0][large],
            waist[..., 2][large],
            marker="x",
            color="crimson",
            s=18,
            label=f"{first.strategy}: error > {_LARGE_ERROR_FACTOR:g}x median",
        )
    ax.set_aspect("equal", adjustable="datalim")
    # Seen from above in the right-handed, Y-up world frame, +Z points down the page when +X points right.
    ax.invert_yaxis()
    ax.set_xlabel("x (m)")
    ax.set_ylabel("z (m)")
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    fig.savefig(path, dpi=_DPI)


def _format_mm(value: object) -> str:
    return "–" if value is None or (isinstance(value, float) and math.isnan(value)) else f"{value:.1f}"


def format_group_table(results: Mapping[str, Mapping[str, Any]]) -> str:
    """Markdown table of ``mpjpe_mm_by_group``, mm, one row per strategy."""
    header = "| strategy | " + " | ".join(GROUPS) + " |"
    rule = "|---|" + "---:|" * len(GROUPS)
    rows = [
        f"| {strategy} | "
        + " | ".join(_format_mm((metrics.get("mpjpe_mm_by_group") or {}).get(g)) for g in GROUPS)
        + " |"
        for strategy, metrics in results.items()
    ]
    return "\n".join([header, rule, *rows])


_DEFINITIONS = """\
- Joints count as present in the output when their confidence is above 0. Errors are Euclidean distances
  to the true joint, over frames in which at least one sensor sees the person's torso (two for
  *MPJPE ≥2 views*).
- *PCK@50/100 mm*: share of true joints whose output is present and within 50 / 100 mm (missing = miss).
  *complete*: share of true joints present. *complete (tracked)*: the same over the frames in which a
  cell's tracker reported the person (in view, or inferred beyond its edge): what the fusion dropped of what
  it was given, apart from what no tracker held.
- *jitter*: mean norm of the second time derivative of the error (output - truth), over runs of frames in
  which the joint is present; the true motion cancels, so this measures noise.
- *L/R swaps*: share of output frames in which the arms or the legs, summed over the whole limb, lie
  closer to the truth with left and right exchanged; summing keeps joint noise from faking a swap.
- *bone CV*: coefficient of variation of each output bone's length over time, averaged over bones and
  people. *ID switches*: changes of the output id matched to a true person, ignoring frames without one.
- *latency*: time from a frame's timestamp to its emission by the node.
"""


def _markdown(scenario: ScenarioMap, traces: Sequence[EvalTrace], results: Mapping[str, Mapping[str, Any]]) -> str:
    first = traces[0]
    n_frames, n_people = np.shape(first.output_ids)
    duration_s = float(first.times_s[-1] - first.times_s[0]) if n_frames else 0.0
    return f"""# Evaluation: {scenario.name}

Strategies: {len(traces)}; frames: {n_frames} ({duration_s:.1f} s); people: {n_people}; \
sensors: {len(scenario.sensors)}; rooms: {len(scenario.rooms)}.

## Scores

{format_table(results)}

## Mean joint error by body part (mm)

{format_group_table(results)}

## Plots

![Mean joint error over time per strategy]({ERROR_OVER_TIME_PNG})

*Mean joint error over time, averaged over people; gaps are frames without output.*

![Mean joint error against distance to the nearest sensor]({ERROR_BY_DISTANCE_PNG})

*Mean joint error against the distance from the torso to the nearest sensor, in {_DISTANCE_BINS} bins.*

![Top-down map of rooms, sensor views and true paths]({MAP_PNG})

*Seen from above (+Z down the page): rooms, sensor views from near to far range, the true waist paths, and \
crosses where {first.strategy}'s error exceeds {_LARGE_ERROR_FACTOR:g}x its median.*

## How the scores are computed

{_DEFINITIONS}"""


def write_report(
    out_dir: Path,
    scenario: ScenarioMap,
    traces: list[EvalTrace],
    results: dict[str, dict],
) -> Path:
    """Write ``report.md`` and its PNG plots into ``out_dir`` (created if needed); return the report's path.

    ``results`` maps each strategy to its ``wamt.metrics.score``; the first trace's errors mark the map.
    """
    if not traces:
        raise ReportError("write_report needs at least one trace: evaluate at least one merge strategy")
    figure_class = _figure_class()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    _plot_error_over_time(figure_class, traces, out_dir / ERROR_OVER_TIME_PNG)
    _plot_error_by_distance(figure_class, traces, out_dir / ERROR_BY_DISTANCE_PNG)
    _plot_map(figure_class, scenario, traces[0], out_dir / MAP_PNG)
    report = out_dir / "report.md"
    report.write_text(_markdown(scenario, traces, results), encoding="utf-8")
    return report
