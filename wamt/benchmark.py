"""How fast a node fuses a frame: the merge strategies, the whole node merge, and the vectorised paper
against a plain per-joint reference, with how the cost grows with cells and people.

Every measurement runs a simulated hall: ``cells`` sensors on a circle look inwards at ``people``
walkers on a grid, each walking in place and drifting a little, so identity association and stateful
strategies see a realistic stream. Each repetition submits one frame per cell to a :class:`~wamt.node.Node`;
the last submit triggers the merge, which is what is timed (with the strategy call and the association
inside it timed on their own).
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any, TypeVar

import numpy as np

from . import quaternion as quat
from .calibration import Transform
from .errors import WamtError
from .gait import Gait
from .identity import Assignment, IdentityTracker, Sensors
from .joints import N_JOINTS
from .merge import STRATEGIES, Merged, Strategy, Views, strategy
from .node import Node
from .pose import Frame, Sightings
from .sensor import sensor_model

__all__ = [
    "BenchmarkError",
    "Case",
    "Scene",
    "TimedStrategy",
    "TimedIdentityTracker",
    "reference_paper",
    "max_difference",
    "FusedFrameTimer",
    "ReferenceTimer",
    "run_merge_benchmark",
    "format_cases",
    "cases_document",
    "pin_to_one_core",
    "SIZE",
    "CELL_COUNTS",
    "PEOPLE_COUNTS",
    "AGREEMENT_TOLERANCE",
    "TARGET_FRAME_MS",
    "TARGET_SPEEDUP",
]

#: The fused frame of the targets: 16 cells x 8 people.
SIZE = (16, 8)
#: The cost against cells is measured at SIZE's people, the cost against people at SIZE's cells.
CELL_COUNTS = (1, 2, 4, 8, 16, 32)
PEOPLE_COUNTS = (1, 2, 4, 8, 16)
AGREEMENT_TOLERANCE = 1e-9
TARGET_FRAME_MS = 1.0
TARGET_SPEEDUP = 20.0

RATE_HZ = 30.0
_START_S = 1000.0
# Rounds run before timing: the first merges create the people and fill the strategies' filters.
_WARMUP_ROUNDS = 5
# At least this many timed repetitions, however small the budget, so that a median exists.
_MIN_REPETITIONS = 3
_MAX_REPETITIONS = 2000
# Captured node inputs the paper and its reference are compared and timed on.
_REFERENCE_ROUNDS = 4
# Turns every case of the merge benchmark takes at the clock.
_TURNS = 4

T = TypeVar("T")


class BenchmarkError(WamtError):
    """A benchmark cannot measure what it claims: strategies disagree, or the node did not merge."""


@dataclass(frozen=True)
class Case:
    """One measured case; times in milliseconds over ``repetitions`` timed runs."""

    name: str
    cells: int
    people: int
    joints: int
    strategy: str
    median_ms: float
    p90_ms: float
    min_ms: float
    repetitions: int
    speedup_over_reference: float | None = None

    @classmethod
    def of_samples(
        cls, name: str, cells: int, people: int, strategy: str, samples_s: Sequence[float],
        speedup_over_reference: float | None = None,
    ) -> Case:
        ms = np.asarray(samples_s, dtype=np.float64) * 1e3
        return cls(name, cells, people, N_JOINTS, strategy, float(np.median(ms)),
                   float(np.percentile(ms, 90)), float(ms.min()), int(ms.size), speedup_over_reference)

    def to_json(self) -> dict[str, Any]:
        return {
            "name": self.name, "cells": self.cells, "people": self.people, "joints": self.joints,
            "strategy": self.strategy, "median_ms": self.median_ms, "p90_ms": self.p90_ms,
            "min_ms": self.min_ms, "speedup_over_reference": self.speedup_over_reference,
        }


# --- the simulated hall -----------------------------------------------------------------------------

@dataclass
class Scene:
    """``cells`` Kinect v2 cells on a circle around ``people`` walkers; noise drawn from ``seed``."""

    cells: int
    people: int
    seed: int = 0
    spacing_m: float = 1.5
    drift_m: float = 0.2
    world_from_cell: dict[str, Transform] = field(init=False)
    _rng: np.random.Generator = field(init=False, repr=False)
    _homes: np.ndarray = field(init=False, repr=False)
    _headings: np.ndarray = field(init=False, repr=False)
    _phases: np.ndarray = field(init=False, repr=False)
    _local_ids: list[np.ndarray] = field(init=False, repr=False)
    _gait: Gait = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self._rng = np.random.default_rng(self.seed)
        columns = math.ceil(math.sqrt(self.people))
        grid = np.stack(np.divmod(np.arange(self.people), columns), axis=-1)[:, ::-1].astype(float)
        self._homes = (grid - grid.mean(axis=0)) * self.spacing_m
        self._headings = self._rng.uniform(0.0, 2.0 * math.pi, self.people)
        self._phases = self._rng.uniform(0.0, 1.0, self.people)
        self._gait = Gait(0.6)
        # Far enough out that every sensor sees the whole group inside its skeleton range.
        radius = 2.0 + float(np.abs(self._homes).max(initial=0.0))
        self.world_from_cell = {
            f"cell{c}": _inward_sensor(radius, 2.0 * math.pi * c / self.cells) for c in range(self.cells)
        }
        # A tracker numbers its users in its own order and keeps the numbers while it tracks them.
        self._local_ids = [self._rng.permutation(self.people) + 1 for _ in range(self.cells)]

    def time(self, round_: int) -> float:
        return _START_S + round_ / RATE_HZ

    def node(self, merge: Strategy, identities: IdentityTracker | None = None) -> Node:
        model = sensor_model("kinect-v2")
        return Node("bench", self.world_from_cell, RATE_HZ, merge,
                    sensors={c: model for c in self.world_from_cell},
                    identities=identities if identities is not None else IdentityTracker())

    def frames(self, round_: int) -> list[Frame]:
        """Every cell's frame of round ``round_``, in the cell's own coordinates, with sensor noise."""
        now = self.time(round_)
        positions, rotations = self._world_poses(now)
        return [self._observe(cell, index, now, round_, positions, rotations)
                for index, cell in enumerate(self.world_from_cell)]

    def _world_poses(self, now: float) -> tuple[np.ndarray, np.ndarray]:
        positions, rotations = self._gait.pose(self._gait.phase_at(now) + self._phases)
        yaw = quat.from_axis_angle(np.array([0.0, 1.0, 0.0]), self._headings)[:, None, :]
        angle = 0.5 * now + self._headings
        centre = self._homes + self.drift_m * np.stack((np.cos(angle), np.sin(angle)), axis=-1)
        offset = np.stack((centre[:, 0], np.zeros(self.people), centre[:, 1]), axis=-1)[:, None, :]
        return quat.rotate(yaw, positions) + offset, quat.multiply(yaw, rotations)

    def _observe(self, cell: str, index: int, now: float, round_: int,
                 positions: np.ndarray, rotations: np.ndarray) -> Frame:
        model = sensor_model("kinect-v2")
        cell_from_world = self.world_from_cell[cell].inverse()
        local = cell_from_world.apply_points(positions)
        sigma = model.noise_m + model.noise_per_m2 * local[..., 2:3] ** 2
        local = local + self._rng.normal(size=local.shape) * sigma
        turn = quat.from_axis_angle(
            _unit_vectors(self._rng, rotations.shape[:-1]),
            np.radians(model.rotation_noise_deg) * self._rng.normal(size=rotations.shape[:-1]),
        )
        local_rot = quat.multiply(turn, cell_from_world.apply_rotations(rotations))
        # Mostly seen, some inferred at the edges, a few lost: what NiTE-like trackers report.
        confidence = self._rng.choice([1.0, 0.5, 0.0], size=local.shape[:-1], p=[0.87, 0.1, 0.03])
        return Frame.from_arrays(cell, now, round_, self._local_ids[index], local, local_rot, confidence)


def _inward_sensor(radius_m: float, angle_rad: float) -> Transform:
    """A sensor 1 m high on a circle around the origin, looking at the centre, tilted slightly down."""
    x, z = radius_m * math.cos(angle_rad), radius_m * math.sin(angle_rad)
    yaw = math.degrees(math.atan2(-x, -z))
    return Transform.from_position_orientation((x, 1.0, z), (yaw, 5.0, 0.0))


def _unit_vectors(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    v = rng.normal(size=(*shape, 3))
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


# --- timing wrappers --------------------------------------------------------------------------------

class TimedStrategy:
    """A strategy that remembers how long its last call took and what it was given."""

    def __init__(self, inner: Strategy):
        self.inner = inner
        self.last_s = math.nan
        self.last_views: Views | None = None

    def __call__(self, views: Views) -> Merged:
        started = time.perf_counter()
        merged = self.inner(views)
        self.last_s = time.perf_counter() - started
        self.last_views = views
        return merged


class TimedIdentityTracker(IdentityTracker):
    """The node's identity association, timing each call, to tell its share of a merge."""

    last_s: float = math.nan

    def assign(self, sightings: Sightings, now: float, sensors: Sensors | None = None) -> Assignment:
        started = time.perf_counter()
        answer = super().assign(sightings, now, sensors)
        self.last_s = time.perf_counter() - started
        return answer


def _merge_round(scene: Scene, node: Node, round_: int) -> float:
    """Submit every cell's frame of the round; seconds spent in the last submit, which merges."""
    frames, now = scene.frames(round_), scene.time(round_)
    for frame in frames[:-1]:
        node.submit(frame, now)
    started = time.perf_counter()
    merged = node.submit(frames[-1], now)
    elapsed = time.perf_counter() - started
    if merged is None:
        raise BenchmarkError(f"round {round_}: the node did not merge when the last of {scene.cells} cells "
                             "delivered")
    return elapsed


def _repeat(step: Callable[[int], T], budget_s: float) -> list[T]:
    """step(0), step(1), ... until budget_s of wall time has passed (at least a few times)."""
    results: list[T] = []
    deadline = time.perf_counter() + budget_s
    while len(results) < _MAX_REPETITIONS and (
        len(results) < _MIN_REPETITIONS or time.perf_counter() < deadline
    ):
        results.append(step(len(results)))
    return results


# --- measurements -----------------------------------------------------------------------------------

class FusedFrameTimer:
    """Strategy ``name`` in a node merging cells x people, timed in as many turns as :meth:`run` is
    called: cases "strategy" (the call alone), "association" (identity association alone) and
    "node-merge" (association + gather + strategy)."""

    def __init__(self, name: str, cells: int, people: int, seed: int = 0) -> None:
        self.name, self.cells, self.people = name, cells, people
        self._scene = Scene(cells, people, seed)
        self._strategy = TimedStrategy(strategy(name))
        self._identities = TimedIdentityTracker()
        self._node = self._scene.node(self._strategy, self._identities)
        self._rounds = 0
        for _ in range(_WARMUP_ROUNDS):
            self._merge()
        self._samples: list[tuple[float, float, float]] = []

    def _merge(self) -> float:
        merge_s = _merge_round(self._scene, self._node, self._rounds)
        self._rounds += 1
        return merge_s

    def run(self, budget_s: float) -> None:
        """One turn of ``budget_s``."""

        def step(_: int) -> tuple[float, float, float]:
            merge_s = self._merge()
            return self._strategy.last_s, self._identities.last_s, merge_s

        self._samples += _repeat(step, budget_s)

    def cases(self) -> list[Case]:
        strategy_s, association_s, merge_s = zip(*self._samples)
        return [
            Case.of_samples("strategy", self.cells, self.people, self.name, strategy_s),
            Case.of_samples("association", self.cells, self.people, self.name, association_s),
            Case.of_samples("node-merge", self.cells, self.people, self.name, merge_s),
        ]


class ReferenceTimer:
    """The vectorised paper strategy and :func:`reference_paper` on the same node inputs, checked to agree
    first, each timed for the budget of every turn :meth:`run` takes: cases "paper-vectorised" (with its
    speed-up) and "paper-reference"."""

    def __init__(self, cells: int, people: int, seed: int = 0) -> None:
        self.cells, self.people = cells, people
        self._inputs = _node_views(Scene(cells, people, seed), _REFERENCE_ROUNDS)
        self._paper = strategy("paper")
        worst = max(max_difference(self._paper(v), reference_paper(v)) for v in self._inputs)
        if not worst < AGREEMENT_TOLERANCE:
            raise BenchmarkError(f"the paper strategy and its per-joint reference differ by {worst:.3g} "
                                 f"(> {AGREEMENT_TOLERANCE:g}) on {cells} cells x {people} people")
        self._vectorised_s: list[float] = []
        self._reference_s: list[float] = []

    def run(self, budget_s: float) -> None:
        """One turn: each side for ``budget_s``, one after the other (each runs warm, as in a service)."""
        inputs = self._inputs
        self._vectorised_s += _repeat(lambda i: _time_call(self._paper, inputs[i % len(inputs)]), budget_s)
        self._reference_s += _repeat(lambda i: _time_call(reference_paper, inputs[i % len(inputs)]), budget_s)

    def cases(self) -> list[Case]:
        speedup = float(np.median(self._reference_s) / np.median(self._vectorised_s))
        return [
            Case.of_samples("paper-vectorised", self.cells, self.people, "paper", self._vectorised_s, speedup),
            Case.of_samples("paper-reference", self.cells, self.people, "reference", self._reference_s),
        ]


def _node_views(scene: Scene, rounds: int) -> list[Views]:
    """The Views a node gathers in ``rounds`` rounds after warming up."""
    timed = TimedStrategy(strategy("paper"))
    node = scene.node(timed)
    captured = []
    for round_ in range(_WARMUP_ROUNDS + rounds):
        _merge_round(scene, node, round_)
        if round_ >= _WARMUP_ROUNDS and timed.last_views is not None:
            captured.append(timed.last_views)
    return captured


def _time_call(merge: Strategy, views: Views) -> float:
    started = time.perf_counter()
    merge(views)
    return time.perf_counter() - started


def run_merge_benchmark(
    budget_s: float = 1.0,
    size: tuple[int, int] = SIZE,
    cell_counts: Iterable[int] = CELL_COUNTS,
    people_counts: Iterable[int] = PEOPLE_COUNTS,
    progress: Callable[[str, int, int], None] | None = None,
) -> list[Case]:
    """Every case of ``wamt bench merge`` for every registered strategy; progress(label, done, total)."""
    cells, people = size
    configurations = list(dict.fromkeys(
        [size, *((c, people) for c in cell_counts), *((cells, p) for p in people_counts)]
    ))
    timers: list[tuple[str, FusedFrameTimer | ReferenceTimer]] = [
        (f"paper against reference, {cells} x {people}", ReferenceTimer(cells, people)),
        *((f"{name}, {c} cells x {p} people", FusedFrameTimer(name, c, p))
          for c, p in configurations for name in STRATEGIES),
    ]
    # Every case takes its budget in turns spread over the whole run, so that a burst of load on the
    # machine (it comes and goes over seconds) weighs on every case alike, and on none of them wholly.
    turns = [(label, lambda timer=timer, last=turn == _TURNS - 1: _turn(timer, budget_s / _TURNS, last))
             for turn in range(_TURNS) for label, timer in timers]
    return run_jobs(turns, progress)


def _turn(timer: FusedFrameTimer | ReferenceTimer, budget_s: float, last: bool) -> list[Case]:
    """One turn of the timer; its cases after the last."""
    timer.run(budget_s)
    return timer.cases() if last else []


def run_jobs(
    jobs: Sequence[tuple[str, Callable[[], list[Any]]]], progress: Callable[[str, int, int], None] | None
) -> list[Any]:
    """Run labelled benchmark jobs in order, telling ``progress(label, done, total)``; their cases."""
    cases: list[Any] = []
    for done, (label, job) in enumerate(jobs):
        if progress is not None:
            progress(label, done, len(jobs))
        cases.extend(job())
    if progress is not None:
        progress("done", len(jobs), len(jobs))
    return cases


# --- the reference: the paper's rule written joint by joint ------------------------------------------

def reference_paper(views: Views) -> Merged:
    """Schönauer and Kaufmann's merge, one person, joint and view at a time, in plain Python.

    Per joint: keep only the values of the highest confidence present (none if it is 0); the first kept
    value is the result, and each further one pulls the result towards itself by its weight over the
    weights so far including its own (lerp for positions, slerp for rotations); the weights add up.
    """
    n_people, n_views, n_joints = views.weights.shape
    # Python lists: indexing a numpy array per element would time numpy's scalar boxing, not the rule.
    positions, rotations = views.positions.tolist(), views.rotations.tolist()
    pconf, rconf = views.position_confidence.tolist(), views.rotation_confidence.tolist()
    weights = views.weights.tolist()
    out_pos = np.full((n_people, n_joints, 3), np.nan)
    out_rot = np.full((n_people, n_joints, 4), np.nan)
    out_pconf, out_rconf, out_weights = (np.zeros((n_people, n_joints)) for _ in range(3))
    for p in range(n_people):
        for j in range(n_joints):
            w = [weights[p][v][j] for v in range(n_views)]
            pos, out_pconf[p, j], out_weights[p, j] = _reference_joint(
                [positions[p][v][j] for v in range(n_views)], [pconf[p][v][j] for v in range(n_views)],
                w, _reference_lerp)
            rot, out_rconf[p, j], _ = _reference_joint(
                [rotations[p][v][j] for v in range(n_views)], [rconf[p][v][j] for v in range(n_views)],
                w, _reference_slerp)
            if pos is not None:
                out_pos[p, j] = pos
            if rot is not None:
                out_rot[p, j] = rot
    return Merged(out_pos, out_rot, out_pconf, out_rconf, out_weights)


Blend = Callable[[list[float], list[float], float], list[float]]


def _reference_joint(
    values: list[list[float]], confidences: list[float], weights: list[float], blend: Blend
) -> tuple[list[float] | None, float, float]:
    """(value or None, confidence, total weight) of one joint over its views."""
    best = max([0.0, *confidences])
    if best == 0.0:
        return None, 0.0, 0.0
    result: list[float] | None = None
    total = 0.0
    for value, confidence, weight in zip(values, confidences, weights):
        if confidence != best:
            continue
        if result is None:
            result = value
        else:
            ratio = weight / (total + weight) if total + weight > 0.0 else 0.0
            result = blend(result, value, ratio)
        total += weight
    return result, best, total


def _reference_lerp(a: list[float], b: list[float], t: float) -> list[float]:
    return [x + (y - x) * t for x, y in zip(a, b)]


def _reference_slerp(a: list[float], b: list[float], t: float) -> list[float]:
    """Along the shorter arc from unit quaternion a (t = 0) to b (t = 1)."""
    dot = sum(x * y for x, y in zip(a, b))
    if dot < 0.0:
        b, dot = [-y for y in b], -dot
    theta = math.acos(min(dot, 1.0))
    if math.sin(theta) < 1e-9:
        # Parallel: the arc is a point; lerp avoids 0 / 0 and is exact to rounding.
        q = [x + (y - x) * t for x, y in zip(a, b)]
        norm = math.sqrt(sum(x * x for x in q))
        return [x / norm for x in q]
    wa = math.sin((1.0 - t) * theta) / math.sin(theta)
    wb = math.sin(t * theta) / math.sin(theta)
    return [wa * x + wb * y for x, y in zip(a, b)]


def max_difference(a: Merged, b: Merged) -> float:
    """Largest absolute difference over every output array; inf where only one of them is NaN."""
    worst = 0.0
    for x, y in ((a.positions, b.positions), (a.rotations, b.rotations),
                 (a.position_confidence, b.position_confidence),
                 (a.rotation_confidence, b.rotation_confidence), (a.weights, b.weights)):
        if x.shape != y.shape or np.any(np.isnan(x) != np.isnan(y)):
            return math.inf
        both = ~np.isnan(x)
        worst = max(worst, float(np.abs(x[both] - y[both]).max(initial=0.0)))
    return worst


# --- output -----------------------------------------------------------------------------------------

def cases_document(cases: Sequence[Case]) -> dict[str, Any]:
    """The JSON document of ``--json``."""
    return {"cases": [c.to_json() for c in cases]}


def format_cases(cases: Sequence[Case], size: tuple[int, int] = SIZE) -> str:
    """The readable tables: the fused frame, paper against reference, cost against cells and people,
    and the targets."""
    cells, people = size
    at_size = [c for c in cases if (c.cells, c.people) == size]
    sections = [
        _detail_table(f"Fused frame, {cells} cells x {people} people x {N_JOINTS} joints",
                      [c for c in at_size if c.name in ("strategy", "association", "node-merge")]),
        _detail_table("Vectorised paper against the per-joint reference (same node inputs)",
                      [c for c in at_size if c.name.startswith("paper-")]),
        _scaling_table(f"Median ms against cells, {people} people",
                       [c for c in cases if c.people == people], "cells"),
        _scaling_table(f"Median ms against people, {cells} cells",
                       [c for c in cases if c.cells == cells], "people"),
        _targets(at_size),
    ]
    return "\n\n".join(s for s in sections if s) + "\n"


def _detail_table(title: str, cases: Sequence[Case]) -> str:
    if not cases:
        return ""
    rows = [[c.strategy, c.name, f"{c.min_ms:.3f}", f"{c.median_ms:.3f}", f"{c.p90_ms:.3f}",
             str(c.repetitions),
             "" if c.speedup_over_reference is None else f"{c.speedup_over_reference:.1f}x"]
            for c in cases]
    header = ["strategy", "case", "min ms", "median ms", "p90 ms", "runs", "speed-up"]
    return f"{title}\n{_grid(header, rows)}"


def _scaling_table(title: str, cases: Sequence[Case], axis: str) -> str:
    columns = list(dict.fromkeys((c.strategy, c.name) for c in cases if c.name in ("strategy", "node-merge")))
    if not columns:
        return ""
    median = {(getattr(c, axis), c.strategy, c.name): c.median_ms for c in cases}
    counts = sorted({getattr(c, axis) for c in cases if (c.strategy, c.name) in columns})
    rows = [[str(n), *(f"{median[(n, s, k)]:.3f}" if (n, s, k) in median else "" for s, k in columns)]
            for n in counts]
    return f"{title}\n{_grid([axis, *(f'{s} {k}' for s, k in columns)], rows)}"


def _targets(cases: Sequence[Case]) -> str:
    lines = ["Targets"]
    for c in cases:
        if c.name in ("strategy", "node-merge"):
            verdict = "met" if c.median_ms <= TARGET_FRAME_MS else "MISSED"
            lines.append(f"  fused frame <= {TARGET_FRAME_MS:g} ms median, {c.strategy} {c.name}: "
                         f"{c.median_ms:.3f} ms, {verdict}")
    for c in cases:
        if c.speedup_over_reference is not None:
            verdict = "met" if c.speedup_over_reference >= TARGET_SPEEDUP else "MISSED"
            lines.append(f"  vectorised paper >= {TARGET_SPEEDUP:g}x the reference: "
                         f"{c.speedup_over_reference:.1f}x, {verdict}")
    return "\n".join(lines) if len(lines) > 1 else ""


def _grid(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    widths = [max(len(r[i]) for r in [header, *rows]) for i in range(len(header))]
    lines = [header, ["-" * w for w in widths], *rows]
    return "\n".join("  ".join(cell.rjust(w) for cell, w in zip(line, widths)).rstrip() for line in lines)


def pin_to_one_core() -> int | None:
    """Restrict this process to one of its CPUs, so the figures are one core's; None where the system
    cannot (not Linux)."""
    if not hasattr(os, "sched_setaffinity"):
        return None
    core = min(os.sched_getaffinity(0))
    os.sched_setaffinity(0, {core})
    return core
