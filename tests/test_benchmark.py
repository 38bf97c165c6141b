"""``wamt bench merge`` on tiny sizes and budgets: the structure of its cases and that the paper's per-joint
reference agrees with the vectorised strategy. No timing is asserted; the figures depend on the machine."""

from __future__ import annotations

import json

import numpy as np
import pytest

from wamt import benchmark
from wamt.benchmark import (
    AGREEMENT_TOLERANCE,
    FusedFrameTimer,
    cases_document,
    format_cases,
    max_difference,
    reference_paper,
    run_merge_benchmark,
)
from wamt.cli import bench as bench_cli
from wamt.cli import main
from wamt.merge import STRATEGIES, Views, strategy

KEYS = {"name", "cells", "people", "joints", "strategy", "median_ms", "p90_ms", "min_ms",
        "speedup_over_reference"}
TINY = {"size": (2, 2), "cell_counts": (1, 2), "people_counts": (1, 2)}


def random_views(rng: np.random.Generator, people: int, views: int, joints: int) -> Views:
    """Confidences from few levels (ties everywhere, some joints unseen by every view), NaN values where
    the confidence is 0, weights of 1 to 3 sensors where tracked."""
    shape = (people, views, joints)
    pconf = rng.choice([0.0, 0.5, 1.0], size=shape, p=[0.3, 0.3, 0.4])
    rconf = rng.choice([0.0, 0.3, 1.0], size=shape, p=[0.3, 0.3, 0.4])
    pconf[:, :, 0] = 0.0
    positions = rng.normal(size=(*shape, 3))
    rotations = rng.normal(size=(*shape, 4))
    rotations /= np.linalg.norm(rotations, axis=-1, keepdims=True)
    positions[pconf == 0] = np.nan
    rotations[rconf == 0] = np.nan
    weights = np.where((pconf > 0) | (rconf > 0), rng.integers(1, 4, size=shape), 0).astype(float)
    return Views.of_poses(positions, rotations, pconf, rconf, weights)


@pytest.mark.parametrize("seed", range(5))
def test_reference_agrees_with_the_vectorised_paper_on_random_inputs(seed):
    views = random_views(np.random.default_rng(seed), people=3, views=6, joints=24)
    vectorised, reference = strategy("paper")(views), reference_paper(views)
    assert max_difference(vectorised, reference) < AGREEMENT_TOLERANCE
    assert np.all(np.isnan(reference.positions[:, 0])) and np.all(reference.position_confidence[:, 0] == 0)


def test_reference_blends_by_weight_ratio_and_keeps_only_the_best_confidence():
    positions = np.array([0.0, 9.0, 3.0])[None, :, None, None] * np.array([1.0, 0.0, 0.0])
    rotations = np.tile([0.0, 0.0, 0.0, 1.0], (1, 3, 1, 1))
    conf = np.array([1.0, 0.5, 1.0])[None, :, None]
    weights = np.array([1.0, 5.0, 2.0])[None, :, None]
    merged = reference_paper(Views.of_poses(positions, rotations, conf, conf, weights))
    # 0 pulled towards 3 by 2 / (1 + 2); the 0.5-confidence view takes no part.
    assert merged.positions[0, 0, 0] == pytest.approx(2.0)
    assert merged.weights[0, 0] == 3.0
    assert merged.position_confidence[0, 0] == 1.0


def test_max_difference_counts_nan_in_one_result_only_as_infinite():
    views = random_views(np.random.default_rng(9), 2, 3, 24)
    a = reference_paper(views)
    b = reference_paper(views)
    b.positions[np.isnan(b.positions)] = 0.0
    assert max_difference(a, a) == 0.0
    assert max_difference(a, b) == np.inf


@pytest.mark.parametrize("name", sorted(STRATEGIES))
def test_fused_frame_times_strategy_association_and_node_merge_over_its_turns(name):
    timer = FusedFrameTimer(name, cells=2, people=3)
    timer.run(0.001)
    first = timer.cases()
    timer.run(0.001)
    cases = timer.cases()
    assert [c.name for c in cases] == ["strategy", "association", "node-merge"]
    for case, after_one in zip(cases, first):
        assert (case.cells, case.people, case.joints, case.strategy) == (2, 3, 24, name)
        assert 0 < case.min_ms <= case.median_ms <= case.p90_ms
        assert after_one.repetitions >= 3
        assert case.repetitions >= 2 * 3


def test_merge_benchmark_covers_every_strategy_and_size_and_writes_the_documented_json():
    cases = run_merge_benchmark(0.001, **TINY)
    document = json.loads(json.dumps(cases_document(cases)))
    assert all(set(c) == KEYS for c in document["cases"])
    sizes = {(c["cells"], c["people"]) for c in document["cases"]}
    assert sizes == {(2, 2), (1, 2), (2, 1)}
    for name in STRATEGIES:
        assert {(c["cells"], c["people"]) for c in document["cases"]
                if c["strategy"] == name and c["name"] == "node-merge"} == sizes
    speedups = [c for c in document["cases"] if c["speedup_over_reference"] is not None]
    assert [c["name"] for c in speedups] == ["paper-vectorised"] and speedups[0]["speedup_over_reference"] > 0
    table = format_cases(cases, size=(2, 2))
    for heading in ("Fused frame", "per-joint reference", "against cells", "against people", "Targets"):
        assert heading in table


def test_bench_merge_verb_prints_the_table_and_writes_json(tmp_path, monkeypatch, capsys):
    # The real sizes take a minute; the verb's wiring is the same on tiny ones. Pinning would hold the
    # whole test process to one core.
    monkeypatch.setattr(bench_cli, "run_merge_benchmark",
                        lambda budget_s, progress: run_merge_benchmark(budget_s, progress=progress, **TINY))
    monkeypatch.setattr(bench_cli, "format_cases", lambda cases: format_cases(cases, size=(2, 2)))
    monkeypatch.setattr(bench_cli, "pin_to_one_core", lambda: None)
    out = tmp_path / "bench.json"
    assert main(["bench", "merge", "--seconds", "0.001", "--json", str(out)]) == 0
    assert "Fused frame, 2 cells x 2 people" in capsys.readouterr().out
    assert {c["name"] for c in json.loads(out.read_text())["cases"]} >= {"strategy", "node-merge"}


def test_bench_merge_rejects_a_budget_that_is_not_positive():
    assert main(["bench", "merge", "--seconds", "0"]) == 2


def test_node_that_does_not_merge_is_an_error(monkeypatch):
    monkeypatch.setattr(benchmark.Node, "submit", lambda self, frame, now: None)
    with pytest.raises(benchmark.BenchmarkError, match="did not merge"):
        FusedFrameTimer("paper", cells=1, people=1)
