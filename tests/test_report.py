"""The evaluation report written for a small synthetic scenario."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from wamt.evaluation import EvalTrace, ScenarioMap, SensorView
from wamt.joints import N_JOINTS, REST_OFFSETS_M, ROOT
from wamt.metrics import score
from wamt.report import ERROR_BY_DISTANCE_PNG, ERROR_OVER_TIME_PNG, MAP_PNG, ReportError, write_report

N_FRAMES = 120
RATE_HZ = 30.0


def _scenario() -> ScenarioMap:
    sensors = (
        SensorView("left", (-1.5, 1.0, 0.0), 20.0, 57.0, 0.8, 4.0),
        SensorView("right", (1.5, 1.0, 0.0), -20.0, 57.0, 0.8, 4.0),
    )
    return ScenarioMap("synthetic", sensors, (("hall", (-3.0, -0.5), (3.0, 5.0)),))


def _truth_m() -> np.ndarray:
    """(F, 1, J, 3) metres: one stiff figure walking from left to right at z = 2.5 m."""
    times = np.arange(N_FRAMES) / RATE_HZ
    waist = np.stack([-2.0 + times, np.ones_like(times), np.full_like(times, 2.5)], axis=-1)
    # Offsets from the waist, not a true skeleton; enough for paths and errors.
    return waist[:, None, None, :] + REST_OFFSETS_M.cumsum(axis=0)[None, None]


def _trace(strategy: str, noise_m: float, seed: int) -> EvalTrace:
    truth = _truth_m()
    rng = np.random.default_rng(seed)
    positions = truth + rng.normal(0.0, noise_m, truth.shape)
    positions[50:55] += 0.2  # a burst of large error for the map's markers
    times = np.arange(N_FRAMES) / RATE_HZ
    waist_xz = truth[:, 0, ROOT, [0, 2]]
    nearest = np.min(
        [np.hypot(*(waist_xz - (x, z)).T) for x, _, z in (s.position_m for s in _scenario().sensors)], 0
    )
    return EvalTrace(
        strategy=strategy,
        times_s=times,
        emitted_s=times + 0.02,
        positions=positions,
        confidence=np.ones((N_FRAMES, 1, N_JOINTS)),
        output_ids=np.ones((N_FRAMES, 1), dtype=np.int64),
        truth=truth,
        views=np.full((N_FRAMES, 1), 2, dtype=np.int64),
        nearest_sensor_m=nearest[:, None],
    )


@pytest.fixture
def report(tmp_path: Path) -> Path:
    traces = [_trace("paper", 0.02, 1), _trace("mean", 0.04, 2)]
    results = {t.strategy: score(t) for t in traces}
    return write_report(tmp_path / "out", _scenario(), traces, results)


@pytest.mark.parametrize("name", [ERROR_OVER_TIME_PNG, ERROR_BY_DISTANCE_PNG, MAP_PNG])
def test_plots_are_real_pictures(report: Path, name: str):
    path = report.parent / name
    assert path.stat().st_size > 10_000
    with Image.open(path) as image:
        assert image.format == "PNG"
        assert min(image.size) > 300
        colours = image.convert("RGB").getcolors(maxcolors=1 << 20)
        assert colours is not None and len(colours) > 16


def test_report_holds_the_table_and_links_every_plot(report: Path):
    assert report.name == "report.md"
    text = report.read_text(encoding="utf-8")
    assert text.startswith("# Evaluation: synthetic")
    assert "| strategy | MPJPE mm |" in text
    assert "| paper |" in text and "| mean |" in text
    assert "| strategy | head | torso | arms | hands | legs | feet |" in text
    for name in (ERROR_OVER_TIME_PNG, ERROR_BY_DISTANCE_PNG, MAP_PNG):
        assert f"]({name})" in text


def test_missing_matplotlib_says_how_to_install_it(tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    monkeypatch.setitem(sys.modules, "matplotlib.figure", None)  # makes the import fail
    trace = _trace("paper", 0.02, 1)
    with pytest.raises(ReportError, match=r"pip install wamt\[report\]"):
        write_report(tmp_path, _scenario(), [trace], {"paper": score(trace)})


def test_no_traces_is_refused(tmp_path: Path):
    with pytest.raises(ReportError, match="at least one"):
        write_report(tmp_path, _scenario(), [], {})
