"""``wamt bench eval`` on a small hall for half a simulated second: the variants it builds and the structure
of its cases. No timing is asserted; the figures depend on the machine."""

from __future__ import annotations

import json
from dataclasses import replace

import pytest

from wamt.benchmark_eval import (
    EvalBenchmarkError,
    eval_cases_document,
    format_eval_cases,
    run_eval_benchmark,
    variant,
)
from wamt.cli import bench as bench_cli
from wamt.cli import main
from wamt.scenario import load_scenario

KEYS = {"name", "cells", "people", "simulated_s", "wall_s", "realtime_factor"}
TINY_S = 0.5


@pytest.fixture(scope="module")
def hall():
    return load_scenario("hall")


@pytest.fixture(scope="module")
def small_hall(hall):
    return variant(hall, cells=2, people=2, duration_s=TINY_S)


def tiny_benchmark(small_hall, progress=None):
    return run_eval_benchmark(TINY_S, headline_s=TINY_S, cell_counts=(1, 2), people_counts=(1,),
                              scenario=small_hall, progress=progress)


def test_variant_keeps_the_first_cells_and_people_and_the_master(hall):
    small = variant(hall, cells=2, people=3, duration_s=5.0)
    assert [c.name for c in small.rig.cells] == [c.name for c in hall.rig.cells[:2]]
    assert [p.name for p in small.rig.people] == [p.name for p in hall.rig.people[:3]]
    assert small.rig.master == hall.rig.master == small.rig.cells[0].name
    assert small.duration_s == 5.0 and hall.duration_s == 60.0
    assert set(small.rig.world_from_cell()) == {c.name for c in small.rig.cells}


@pytest.mark.parametrize("cells, people", [(0, 1), (9, 1), (1, 0), (1, 5)])
def test_variant_rejects_counts_the_scenario_does_not_have(hall, cells, people):
    with pytest.raises(EvalBenchmarkError, match="cannot keep the first"):
        variant(hall, cells, people, 1.0)


def test_variant_that_drops_the_master_is_an_error(hall):
    master_last = replace(hall, rig=replace(hall.rig, cells=(*hall.rig.cells[1:], hall.rig.cells[0])))
    with pytest.raises(EvalBenchmarkError, match="leave out 'south'"):
        variant(master_last, 2, 1, 1.0)


def test_eval_benchmark_times_the_headline_its_parts_and_every_size(small_hall):
    labels = []
    cases = tiny_benchmark(small_hall, progress=lambda label, done, total: labels.append((done, total)))
    document = json.loads(json.dumps(eval_cases_document(cases)))
    assert all(set(c) == KEYS for c in document["cases"])
    names = [c["name"] for c in document["cases"]]
    assert names == ["evaluate", "first-run", "replay", "baseline", "score", "scaling", "scaling", "scaling"]
    assert {(c["cells"], c["people"]) for c in document["cases"] if c["name"] == "scaling"} == {
        (1, 2), (2, 2), (2, 1)}
    for case in document["cases"]:
        assert case["simulated_s"] == TINY_S
        assert case["realtime_factor"] == pytest.approx(case["simulated_s"] / case["wall_s"])
        assert case["wall_s"] > 0
    # The parts are spans of the one evaluation: they add up to it, whatever the machine's noise.
    parts = {c["name"]: c["wall_s"] for c in document["cases"][:4]}
    assert parts["first-run"] + parts["replay"] + parts["baseline"] == pytest.approx(parts["evaluate"])
    assert labels[0] == (0, 4) and labels[-1] == (4, 4)
    table = format_eval_cases(cases)
    for heading in ("Evaluation, 2 cells x 2 people", "Against cells, 2 people", "Against people, 2 cells",
                    "Target"):
        assert heading in table


def test_bench_eval_verb_prints_the_table_and_writes_json(small_hall, tmp_path, monkeypatch, capsys):
    # The real run takes about a minute; the verb's wiring is the same on a tiny one. Pinning would hold
    # the whole test process to one core.
    monkeypatch.setattr(bench_cli, "run_eval_benchmark",
                        lambda seconds, progress: tiny_benchmark(small_hall, progress))
    monkeypatch.setattr(bench_cli, "pin_to_one_core", lambda: None)
    out = tmp_path / "bench.json"
    assert main(["bench", "eval", "--seconds", str(TINY_S), "--json", str(out)]) == 0
    assert "Against cells" in capsys.readouterr().out
    assert {c["name"] for c in json.loads(out.read_text())["cases"]} >= {"evaluate", "scaling"}


def test_bench_eval_rejects_a_duration_that_is_not_positive():
    assert main(["bench", "eval", "--seconds", "-1"]) == 2
