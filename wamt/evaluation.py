"""Running a scenario against ground truth: what each merge strategy produced, aligned with the truth."""

from __future__ import annotations

import asyncio
import math
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

from . import merge, quaternion
from . import node as node_module
from .calibration import transform_frame
from .clock import VirtualClock
from .identity import Assignment, IdentityTracker, Sensors
from .joints import N_JOINTS, joint_index
from .node import Node
from .pose import Frame, Sightings
from .runner import Runner
from .scenario import Scenario
from .simulation import Simulation, build_simulation, observe

__all__ = ["EvalTrace", "SensorView", "ScenarioMap", "evaluate", "scenario_map", "BASELINES"]

#: Always scored: the paper's merge, and the oracle that picks the best single view.
BASELINES = ("paper", "best-single")


@dataclass(frozen=True, eq=False)
class EvalTrace:
    """One strategy's output over a scenario, arranged per ground-truth person.

    F output frames, P ground-truth people, J = 24 joints. Output people are matched to the true people
    frame by frame; a true person with no matching output has NaN positions, confidence 0 and id -1.

    times_s: (F,) the output frames' timestamps, seconds since the scenario's start.
    emitted_s: (F,) when each output frame left the node, seconds since the start.
    positions: (F, P, J, 3) metres, world; confidence: (F, P, J) position confidence.
    output_ids: (F, P) int64 global id of the output person matched to each true person, -1 if none.
    truth: (F, P, J, 3) metres, the true joint positions at ``times_s``.
    views: (F, P) int64 number of sensors whose view holds the true person's torso (in FOV and range).
    nearest_sensor_m: (F, P) distance from the true torso to the nearest sensor, metres.
    tracked: (F, P) bool, whether a cell's tracker reported the true person then (a cell frame still valid
    at the output's emission held a user within the match gate), or None where not known.
    """

    strategy: str
    times_s: np.ndarray
    emitted_s: np.ndarray
    positions: np.ndarray
    confidence: np.ndarray
    output_ids: np.ndarray
    truth: np.ndarray
    views: np.ndarray
    nearest_sensor_m: np.ndarray
    tracked: np.ndarray | None = None


@dataclass(frozen=True)
class SensorView:
    """Where a sensor is and what it covers, for drawing: world position (3,), yaw of its view
    direction about +Y in degrees (0 = looking along +Z, 90 = along +X), horizontal FOV, range."""

    name: str
    position_m: tuple[float, float, float]
    yaw_deg: float
    fov_h_deg: float
    range_min_m: float
    range_max_m: float


@dataclass(frozen=True)
class ScenarioMap:
    """The top-down layout of a scenario: sensors and rooms (axis-aligned floor rectangles, x/z)."""

    name: str
    sensors: tuple[SensorView, ...]
    rooms: tuple[tuple[str, tuple[float, float], tuple[float, float]], ...]
    """Each room: (name, (x, z) of one corner, (x, z) of the opposite corner), metres."""


@dataclass(frozen=True, eq=False)
class _Run:
    """What one simulated run produced: output frames with their emission times, cell frames with
    their arrival times (both Unix seconds of the virtual clock), and the node's identity decisions."""

    outputs: list[tuple[float, Frame]]
    arrivals: list[tuple[float, Frame]]
    identities: list[Assignment]


class _RecordedIdentities(IdentityTracker):
    """Identity association that remembers its answers, so that a replay need not work them out again."""

    def __init__(self) -> None:
        super().__init__()
        self.answers: list[Assignment] = []

    def assign(self, sightings: Sightings, now: float, sensors: Sensors | None = None) -> Assignment:
        answer = super().assign(sightings, now, sensors)
        self.answers.append(answer)
        return answer


class _ReplayedIdentities(IdentityTracker):
    """The answers of a recorded association, in order: identities depend on the cell frames alone,
    which a replay feeds in exactly as before."""

    def __init__(self, answers: list[Assignment]) -> None:
        super().__init__()
        self._answers = iter(answers)

    def assign(self, sightings: Sightings, now: float, sensors: Sensors | None = None) -> Assignment:
        return next(self._answers)


EPOCH_S = 1_700_000_000.0
_TORSO = joint_index("torso")
_MATCH_GATE_M = 1.0
_KEEP_BONUS_M = 0.1


def evaluate(
    scenario: Scenario, strategies: Sequence[str], progress: Callable[[str, float], None] | None = None
) -> tuple[list[EvalTrace], ScenarioMap]:
    """Run the scenario once per strategy through the node code of ``serve`` on a virtual clock.

    The baseline ``best-single`` (per frame, the one cell whose view of a person is closest to the
    truth) comes from the cell frames of the first run. ``progress(strategy, share)`` hears how far
    each run has got.
    """
    sim = _simulation(scenario)
    truth = _Truth(sim)
    traces = []
    first: _Run | None = None
    for name in strategies:
        if first is None:
            run = first = _run(scenario, scenario.rig.make_strategy(name), name, progress)
            cells = _CellViews(scenario, first, truth)
        else:
            run = _replay(scenario, scenario.rig.make_strategy(name), first)
        traces.append(_trace(name, run.outputs, truth, cells))
        if progress is not None:
            progress(name, 1.0)
    if first is not None:
        traces.insert(1, _best_single(first, truth, cells))
    return traces, scenario_map(scenario, sim)


def _simulation(scenario: Scenario) -> Simulation:
    return build_simulation(scenario.rig, EPOCH_S, calibration_error=scenario.calibration_error)


def _run(
    scenario: Scenario, strategy: merge.Strategy, name: str, progress: Callable[[str, float], None] | None
) -> _Run:
    rig, duration_s = scenario.rig, scenario.duration_s
    sim = _simulation(scenario)
    clock = VirtualClock(EPOCH_S)
    outputs: list[tuple[float, Frame]] = []
    arrivals: list[tuple[float, Frame]] = []
    identities = _RecordedIdentities()
    node = Node("root", rig.world_from_cell(), rig.rate_hz, strategy=strategy, sensors=rig.sensor_models(),
                identities=identities)
    runner = Runner(
        node, sim.cells, [lambda f: outputs.append((clock.now(), f))], clock,
        taps=[lambda f: arrivals.append((clock.now(), f))],
        on_status=None if progress is None else lambda _: progress(name, (clock.now() - EPOCH_S) / duration_s),
    )
    asyncio.run(runner.run(duration_s))
    return _Run(_advancing(outputs), arrivals, identities.answers)


def _replay(scenario: Scenario, strategy: merge.Strategy, first: _Run) -> _Run:
    """Feed the cell frames of an earlier run, at their arrival times, to a node with another strategy.

    The simulation is deterministic, so this gives what a run of its own would, for the cost of the
    merges alone.
    """
    rig, arrivals = scenario.rig, first.arrivals
    node = Node("root", rig.world_from_cell(), rig.rate_hz, strategy=strategy, sensors=rig.sensor_models(),
                identities=_ReplayedIdentities(first.identities))
    outputs: list[tuple[float, Frame]] = []
    k = 0
    while k < len(arrivals):
        now = arrivals[k][0]
        deadline = node.next_deadline()
        if deadline is not None and deadline < now:
            # The runner wakes at a merge deadline between two reads; so does the replay.
            merged = node.poll(deadline)
            if merged is not None:
                outputs.append((deadline, merged))
            continue
        while k < len(arrivals) and arrivals[k][0] == now:
            merged = node.submit(arrivals[k][1], now)
            if merged is not None:
                outputs.append((now, merged))
            k += 1
        merged = node.poll(now)
        if merged is not None:
            outputs.append((now, merged))
    return _Run(_advancing(outputs), arrivals, first.identities)


def _advancing(outputs: list[tuple[float, Frame]]) -> list[tuple[float, Frame]]:
    """The outputs whose pose time moves on: a merge at the deadline with no news repeats old data."""
    kept: list[tuple[float, Frame]] = []
    for emitted, frame in outputs:
        if not kept or frame.timestamp > kept[-1][1].timestamp:
            kept.append((emitted, frame))
    return kept


class _Truth:
    """Ground truth of a simulation, as seen by its real (not calibrated) sensors."""

    def __init__(self, sim: Simulation) -> None:
        self.sim = sim
        self.sensor_positions = np.stack([c.world_from_sensor.translation for c in sim.cells])
        self._sensor_from_world = [c.world_from_sensor.inverse() for c in sim.cells]
        self._cache: dict[float, np.ndarray] = {}

    def at(self, t: float) -> np.ndarray:
        """True positions (P, J, 3) at time t."""
        if t not in self._cache:
            self._cache[t] = self.sim.world.ground_truth(t)[0]
        return self._cache[t]

    def views(self, positions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """For true positions (F, P, J, 3): how many sensors see each torso (F, P), and the distance from
        it to the nearest sensor (F, P), metres."""
        torso = positions[..., _TORSO, :]
        views = np.zeros(torso.shape[:-1], dtype=np.int64)
        for cell, sensor_from_world in zip(self.sim.cells, self._sensor_from_world):
            conf, _ = observe(cell.model, sensor_from_world.apply_points(torso))
            views += conf == 1.0
        distance = np.linalg.norm(torso[..., None, :] - self.sensor_positions, axis=-1).min(axis=-1)
        return views, distance


@dataclass(frozen=True)
class _Pairing:
    """The cell frames a node holds at an instant, paired with the truth at the newest one's time (NaN where
    there is none): for each true person some tracker reported, the user nearest them of all the frames, as
    (mean joint error m, frame, user)."""

    timestamp: float
    nearest: dict[int, tuple[float, Frame, int]]


class _CellViews:
    """The cell frames of a run as a node holds them (at an instant, the latest valid frame of each cell that
    shows someone, in world coordinates), paired with the truth once per instant for every trace."""

    def __init__(self, scenario: Scenario, run: _Run, truth: _Truth) -> None:
        self._world_from = scenario.rig.world_from_cell()
        self._valid_s = node_module.VALID_PERIODS / scenario.rig.rate_hz
        self._arrivals = run.arrivals
        self._truth = truth
        self._paired: dict[float, _Pairing] = {}

    def paired(self, instants: Sequence[float]) -> list[_Pairing]:
        """Per instant (Unix seconds, in increasing order), the pairing then."""
        new = [instant for instant in instants if instant not in self._paired]
        for instant, frames in zip(new, self._frames_at(new)):
            self._paired[instant] = _pair(frames, self._truth)
        return [self._paired[instant] for instant in instants]

    def _frames_at(self, instants: Sequence[float]) -> Iterator[list[Frame]]:
        latest: dict[str, tuple[float, Frame]] = {}
        arrivals = iter(self._arrivals)
        pending = next(arrivals, None)
        for instant in instants:
            while pending is not None and pending[0] <= instant:
                arrived, frame = pending
                latest[frame.cell] = (arrived, transform_frame(frame, self._world_from[frame.cell]))
                pending = next(arrivals, None)
            yield [f for t, f in latest.values() if t >= instant - self._valid_s and not f.is_empty]


def _trace(name: str, outputs: list[tuple[float, Frame]], truth: _Truth, cells: _CellViews) -> EvalTrace:
    frames, emitted = [f for _, f in outputs], [e for e, _ in outputs]
    n_frames, n_people = len(frames), len(truth.sim.world.people)
    positions = np.full((n_frames, n_people, N_JOINTS, 3), np.nan)
    confidence = np.zeros((n_frames, n_people, N_JOINTS))
    ids = np.full((n_frames, n_people), -1, dtype=np.int64)
    true_p = np.full((n_frames, n_people, N_JOINTS, 3), np.nan)
    previous = np.full(n_people, -1, dtype=np.int64)
    for k, frame in enumerate(frames):
        true_p[k] = truth.at(frame.timestamp)
        rows, cols = _match(true_p[k], frame, previous)
        positions[k, rows] = frame.positions[cols]
        confidence[k, rows] = frame.position_confidence[cols]
        ids[k, rows] = frame.user_ids[cols]
        previous = np.where(ids[k] >= 0, ids[k], previous)
    views, nearest = truth.views(true_p)
    tracked = np.zeros((n_frames, n_people), dtype=bool)
    for k, pairing in enumerate(cells.paired(emitted)):
        tracked[k, list(pairing.nearest)] = True
    times = np.array([f.timestamp for f in frames]) - EPOCH_S
    emitted_s = np.asarray(emitted) - EPOCH_S
    return EvalTrace(name, times, emitted_s, positions, confidence, ids, true_p, views, nearest, tracked)


def _match(truth_p: np.ndarray, frame: Frame, previous: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rows (true people) and columns (frame users) paired by the mean joint distance of their poses,
    within a gate, each true person keeping the output id it had before (``previous``, -1: none) while
    that is nearly as good: two people passing through the same spot must not look like an id switch."""
    if frame.is_empty or truth_p.shape[0] == 0:
        return np.zeros(0, np.intp), np.zeros(0, np.intp)
    apart = np.linalg.norm(truth_p[:, None] - frame.positions[None], axis=-1)  # (true, users, joints)
    known = np.isfinite(apart)
    cost = np.where(known, apart, 0.0).sum(axis=-1) / np.maximum(known.sum(axis=-1), 1)
    cost = np.where(known.any(axis=-1), cost, 1e6)
    cost = cost - _KEEP_BONUS_M * (previous[:, None] == frame.user_ids[None])
    rows, cols = linear_sum_assignment(cost)
    keep = cost[rows, cols] <= _MATCH_GATE_M - _KEEP_BONUS_M * (previous[rows] == frame.user_ids[cols])
    return rows[keep], cols[keep]


def _best_single(run: _Run, truth: _Truth, cells: _CellViews) -> EvalTrace:
    """The oracle baseline: at each output instant, per person, the single cell view nearest the truth."""
    instants = [emitted for emitted, _ in run.outputs]
    chosen = [(emitted, _closest_views(pairing)) for emitted, pairing in zip(instants, cells.paired(instants))]
    return _trace("best-single", _advancing(chosen), truth, cells)


def _nearest_people(frame: Frame, true_p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(users,) the true person (of true_p: (people, J, 3)) nearest each user of a world frame, and the mean
    distance of their joints, metres, inf where they share no known joint. A view's users are far enough
    apart that the nearest true person is the right one."""
    distance = np.linalg.norm(frame.positions[:, None] - true_p[None], axis=-1)
    seen = np.isfinite(distance)
    error = np.where(seen, distance, 0.0).sum(axis=-1) / np.maximum(seen.sum(axis=-1), 1)
    error = np.where(seen.any(axis=-1), error, np.inf)
    person = np.argmin(error, axis=1)
    return person, error[np.arange(person.size), person]


def _pair(frames: list[Frame], truth: _Truth) -> _Pairing:
    if not frames:
        return _Pairing(math.nan, {})
    timestamp = max(f.timestamp for f in frames)
    true_p = truth.at(timestamp)
    nearest: dict[int, tuple[float, Frame, int]] = {}
    for frame in frames:
        for user, (person, e) in enumerate(zip(*_nearest_people(frame, true_p))):
            if e <= _MATCH_GATE_M and (person not in nearest or e < nearest[person][0]):
                nearest[int(person)] = (float(e), frame, user)
    return _Pairing(timestamp, nearest)


def _closest_views(pairing: _Pairing) -> Frame:
    """One frame holding, for each true person, the view with the lowest mean joint error."""
    if math.isnan(pairing.timestamp):
        return Frame.empty("best-single", EPOCH_S, 0)
    if not pairing.nearest:
        return Frame.empty("best-single", pairing.timestamp, 0)
    people = sorted(pairing.nearest)
    pick = [pairing.nearest[p] for p in people]
    return Frame(
        cell="best-single", timestamp=pairing.timestamp, sequence=0,
        user_ids=np.array(people, dtype=np.int64),
        positions=np.stack([f.positions[u] for _, f, u in pick]),
        rotations=np.stack([f.rotations[u] for _, f, u in pick]),
        position_confidence=np.stack([f.position_confidence[u] for _, f, u in pick]),
        rotation_confidence=np.stack([f.rotation_confidence[u] for _, f, u in pick]),
        weights=np.stack([f.weights[u] for _, f, u in pick]),
    )


def scenario_map(scenario: Scenario, sim: Simulation) -> ScenarioMap:
    """The scenario's layout for the report: true sensor placements and the rooms."""
    sensors = []
    for cell in sim.cells:
        view = quaternion.rotate(cell.world_from_sensor.rotation, np.array([0.0, 0.0, 1.0]))
        sensors.append(SensorView(
            cell.name, tuple(float(v) for v in cell.world_from_sensor.translation),
            float(np.degrees(np.arctan2(view[0], view[2]))), cell.model.fov_h_deg,
            cell.model.range_min_m, cell.model.range_max_m,
        ))
    rooms = tuple((r.name, r.min_xz_m, r.max_xz_m) for r in scenario.rooms)
    return ScenarioMap(scenario.name, tuple(sensors), rooms)
