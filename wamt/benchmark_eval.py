"""How fast ``wamt eval`` runs: the built-in hall scenario against real time, which part costs what, and
how the wall time grows with sensors and people.

The headline case is what ``wamt eval hall`` spends in :func:`~wamt.evaluation.evaluate` with the default
strategies ("paper" and "wamt"; the "best-single" baseline comes with them). Its parts are timed within
that same call, from when ``evaluate`` reports each strategy done: the simulation with the first run, the
replay of the second strategy, and the baseline; the scoring of every trace comes after. The scaling
cases keep the first cells or the first people of the hall for a shorter simulated duration; each is
timed once, since one run already lasts seconds.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, replace
from typing import Any

from .benchmark import run_jobs
from .errors import WamtError
from .evaluation import EvalTrace, evaluate
from .metrics import score
from .scenario import Scenario, load_scenario

__all__ = [
    "EvalBenchmarkError",
    "EvalCase",
    "variant",
    "time_evaluation",
    "measure_headline",
    "measure_scaling",
    "run_eval_benchmark",
    "format_eval_cases",
    "eval_cases_document",
    "SCENARIO",
    "STRATEGIES",
    "HEADLINE_S",
    "SCALING_S",
    "CELL_COUNTS",
    "PEOPLE_COUNTS",
    "TARGET_WALL_S",
]

SCENARIO = "hall"
#: The default strategies of the headline; evaluate adds the best-single baseline.
STRATEGIES = ("paper", "wamt")
HEADLINE_S = 60.0
#: Simulated seconds of each scaling case (``--seconds``).
SCALING_S = 20.0
#: The cost against cells is measured with all people, the cost against people with all cells.
CELL_COUNTS = (1, 2, 4, 8)
PEOPLE_COUNTS = (1, 2, 4)
#: The headline's wall-time target: three times faster than real time.
TARGET_WALL_S = 20.0

Progress = Callable[[str, int, int], None]


class EvalBenchmarkError(WamtError):
    """A scenario variant cannot be built: more cells or people than it has, or a cell loses its reference."""


@dataclass(frozen=True)
class EvalCase:
    """One timed case: ``wall_s`` of wall time for ``simulated_s`` simulated seconds."""

    name: str
    cells: int
    people: int
    simulated_s: float
    wall_s: float

    @property
    def realtime_factor(self) -> float:
        """How many times faster than real time: simulated over wall seconds."""
        return self.simulated_s / self.wall_s

    @property
    def seconds_per_simulated_s(self) -> float:
        return self.wall_s / self.simulated_s

    def to_json(self) -> dict[str, Any]:
        return {"name": self.name, "cells": self.cells, "people": self.people,
                "simulated_s": self.simulated_s, "wall_s": self.wall_s,
                "realtime_factor": self.realtime_factor}


# --- variants ---------------------------------------------------------------------------------------

def variant(scenario: Scenario, cells: int, people: int, duration_s: float) -> Scenario:
    """The scenario with its first ``cells`` cells and first ``people`` people, run for ``duration_s``."""
    rig = scenario.rig
    _check_count("cells", cells, len(rig.cells), scenario.name)
    _check_count("people", people, len(rig.people), scenario.name)
    kept = rig.cells[:cells]
    names = {c.name for c in kept}
    # Every placement chains to the master; a dropped reference would leave a cell nowhere.
    for cell in kept:
        reference = rig.master if cell.name == rig.master else cell.relative_to
        if reference not in names:
            raise EvalBenchmarkError(
                f"scenario {scenario.name!r}: the first {cells} cells leave out {reference!r}, which cell "
                f"{cell.name!r} is placed relative to (the master is {rig.master!r}); order the cells so "
                "that each comes after its reference"
            )
    return replace(scenario, rig=replace(rig, cells=kept, people=rig.people[:people]), duration_s=duration_s)


def _check_count(what: str, count: int, available: int, name: str) -> None:
    if not 1 <= count <= available:
        raise EvalBenchmarkError(f"scenario {name!r} has {available} {what}; cannot keep the first {count}")


# --- measurements -----------------------------------------------------------------------------------

def time_evaluation(scenario: Scenario, strategies: Sequence[str]) -> tuple[float, list[EvalTrace]]:
    """Wall seconds of one ``evaluate`` of the scenario, and its traces."""
    started = time.perf_counter()
    traces, _ = evaluate(scenario, list(strategies))
    return time.perf_counter() - started, traces


def measure_headline(scenario: Scenario, strategies: Sequence[str] = STRATEGIES) -> list[EvalCase]:
    """Cases "evaluate" (all strategies) and its parts, timed in the same call: "first-run" (the simulation
    and the first strategy), "replay" (the others), "baseline" (best-single); then "score" (every trace)."""
    cells, people, simulated_s = len(scenario.rig.cells), len(scenario.rig.people), scenario.duration_s
    # evaluate says when each strategy's trace is done (share 1.0 last); the baseline comes after them all.
    done: dict[str, float] = {}

    def mark(name: str, share: float) -> None:
        if share >= 1.0:
            done[name] = time.perf_counter()

    started = time.perf_counter()
    traces, _ = evaluate(scenario, list(strategies), progress=mark)
    ended = time.perf_counter()
    first, last = done[strategies[0]], done[strategies[-1]]
    started_score = time.perf_counter()
    for trace in traces:
        score(trace)
    score_s = time.perf_counter() - started_score
    return [EvalCase(name, cells, people, simulated_s, wall_s) for name, wall_s in (
        ("evaluate", ended - started), ("first-run", first - started), ("replay", last - first),
        ("baseline", ended - last), ("score", score_s),
    )]


def measure_scaling(scenario: Scenario, cells: int, people: int, duration_s: float,
                    strategies: Sequence[str] = STRATEGIES) -> EvalCase:
    """Case "scaling": the full evaluation of the variant with the first cells and people."""
    wall_s, _ = time_evaluation(variant(scenario, cells, people, duration_s), strategies)
    return EvalCase("scaling", cells, people, duration_s, wall_s)


def run_eval_benchmark(
    scaling_s: float = SCALING_S,
    headline_s: float = HEADLINE_S,
    cell_counts: Iterable[int] = CELL_COUNTS,
    people_counts: Iterable[int] = PEOPLE_COUNTS,
    scenario: Scenario | None = None,
    progress: Progress | None = None,
) -> list[EvalCase]:
    """Every case of ``wamt bench eval`` on ``scenario`` (default: the built-in hall);
    progress(label, done, total) hears before each job."""
    base = load_scenario(SCENARIO) if scenario is None else scenario
    cells, people = len(base.rig.cells), len(base.rig.people)
    # The full-size variant belongs to both axes; it runs once.
    sizes = list(dict.fromkeys([*((c, people) for c in cell_counts), *((cells, p) for p in people_counts)]))
    jobs: list[tuple[str, Callable[[], list[EvalCase]]]] = [
        (f"{base.name}, {headline_s:g} s", lambda: measure_headline(variant(base, cells, people, headline_s))),
    ]
    for c, p in sizes:
        jobs.append((f"{c} cells x {p} people, {scaling_s:g} s",
                     lambda c=c, p=p: [measure_scaling(base, c, p, scaling_s)]))
    return run_jobs(jobs, progress)


# --- output -----------------------------------------------------------------------------------------

def eval_cases_document(cases: Sequence[EvalCase]) -> dict[str, Any]:
    """The JSON document of ``--json``."""
    return {"cases": [c.to_json() for c in cases]}


_PARTS = {
    "evaluate": f"evaluate {', '.join(STRATEGIES)} (+ best-single)",
    "first-run": f"  simulation + {STRATEGIES[0]} run",
    "replay": f"  replay of {', '.join(STRATEGIES[1:])}",
    "baseline": "  best-single baseline",
    "score": "score every trace (not in evaluate)",
}


def format_eval_cases(cases: Sequence[EvalCase]) -> str:
    """The readable tables: the headline with its parts, the cost against cells and people, the target."""
    headline = [c for c in cases if c.name in _PARTS]
    scaling = [c for c in cases if c.name == "scaling"]
    sections = [_headline_table(headline)]
    if scaling:
        cells = max(c.cells for c in scaling)
        people = max(c.people for c in scaling)
        sections += [
            _scaling_table(f"Against cells, {people} people", [c for c in scaling if c.people == people],
                           "cells"),
            _scaling_table(f"Against people, {cells} cells", [c for c in scaling if c.cells == cells],
                           "people"),
        ]
    sections.append(_target(headline))
    return "\n\n".join(s for s in sections if s) + "\n"


def _headline_table(cases: Sequence[EvalCase]) -> str:
    if not cases:
        return ""
    first = cases[0]
    rows = [[_PARTS[c.name], f"{c.wall_s:.2f}", f"{c.seconds_per_simulated_s:.3f}",
             f"{c.realtime_factor:.2f}x"] for c in cases]
    title = f"Evaluation, {first.cells} cells x {first.people} people, {first.simulated_s:g} s simulated"
    return f"{title}\n{_grid(['part', 'wall s', 's per sim s', 'real time'], rows)}"


def _scaling_table(title: str, cases: Sequence[EvalCase], axis: str) -> str:
    rows = [[str(getattr(c, axis)), f"{c.simulated_s:g}", f"{c.wall_s:.2f}",
             f"{c.seconds_per_simulated_s:.3f}", f"{c.realtime_factor:.2f}x"]
            for c in sorted(cases, key=lambda c: getattr(c, axis))]
    return f"{title}\n{_grid([axis, 'sim s', 'wall s', 's per sim s', 'real time'], rows)}"


def _target(cases: Sequence[EvalCase]) -> str:
    whole = [c for c in cases if c.name == "evaluate"]
    if not whole:
        return ""
    case = whole[0]
    # The target is stated for the full run; a shorter one is judged by the same real-time factor.
    limit_s = TARGET_WALL_S * case.simulated_s / HEADLINE_S
    verdict = "met" if case.wall_s <= limit_s else "MISSED"
    return (f"Target\n  evaluate {case.simulated_s:g} s in <= {limit_s:.3g} s wall "
            f"(>= {HEADLINE_S / TARGET_WALL_S:g}x real time): {case.wall_s:.2f} s, "
            f"{case.realtime_factor:.2f}x, {verdict}")


def _grid(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    """Columns of numbers right-aligned; the first, the labels (indented for the parts), left-aligned."""
    widths = [max(len(r[i]) for r in [header, *rows]) for i in range(len(header))]
    lines = [header, ["-" * w for w in widths], *rows]
    return "\n".join(
        "  ".join([line[0].ljust(widths[0]), *(c.rjust(w) for c, w in zip(line[1:], widths[1:]))]).rstrip()
        for line in lines
    )
