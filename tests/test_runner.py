"""The main loop on a virtual clock: the node and cells of ``serve``, as fast as possible."""

from __future__ import annotations

import asyncio
import time

import numpy as np
from simtools import single_view_median_error_m, unmirrored

from wamt.clock import VirtualClock
from wamt.errors import WamtError
from wamt.node import Node
from wamt.pose import Frame
from wamt.rig import builtin_rig
from wamt.runner import Runner, Status
from wamt.simulation import build_simulation


def run_rig(name: str, duration_s: float, sinks=(), on_status=None) -> tuple[list[Frame], Runner]:
    rig = builtin_rig(name)
    clock = VirtualClock()
    sim = build_simulation(rig, epoch_s=clock.now())
    frames: list[Frame] = []
    node = Node("root", rig.world_from_cell(), rig.rate_hz)
    runner = Runner(node, sim.cells, [frames.append, *sinks], clock, on_status=on_status)
    asyncio.run(runner.run(duration_s))
    return frames, runner, sim


def errors_m(frames: list[Frame], sim) -> np.ndarray:
    """Distances of every fully confident fused joint from the ground truth, metres, over the frames
    in which no sensor sees the walker from behind (mirrored views are scored by ``wamt eval``)."""
    tracked = [f for f in frames if not f.is_empty]
    clean = unmirrored(sim, np.array([f.timestamp for f in tracked]))
    out = []
    for f in (f for f, ok in zip(tracked, clean) if ok):
        truth, _ = sim.world.ground_truth(f.timestamp)
        seen = f.position_confidence[0] == 1.0
        out.append(np.linalg.norm(f.positions[0] - truth[0], axis=-1)[seen])
    return np.concatenate(out)


def test_virtual_clock_runs_a_minute_of_the_default_rig_faster_than_real_time():
    started = time.perf_counter()
    frames, _, sim = run_rig("three-side-by-side", 60.0)
    elapsed = time.perf_counter() - started
    assert elapsed < 30.0
    assert 0.95 * 30 * 60 <= len(frames) <= 30 * 60 + 2
    tracked = [f for f in frames if not f.is_empty]
    assert len(tracked) >= 0.95 * len(frames)
    assert all(f.n_users == 1 for f in tracked)
    # The walker is 2.8 m from the sensors' line; overlaps average two views, so the fused median
    # error lies at most a little above one view's and well above zero (noise is really applied).
    limit = single_view_median_error_m("kinect-v1", 2.8)
    assert 0.5 * limit < np.median(errors_m(frames, sim)) < 1.1 * limit


def test_one_walker_keeps_one_global_id_from_view_to_view():
    frames, _, _ = run_rig("three-side-by-side", 20.0)
    ids = {int(uid) for f in frames for uid in f.user_ids}
    assert len(ids) == 1


def test_walker_between_two_rooms_is_tracked_and_calibrated():
    frames, _, sim = run_rig("two-rooms", 20.0)
    tracked = [f for f in frames if not f.is_empty]
    assert len(tracked) >= 0.9 * len(frames)
    assert np.median(errors_m(frames, sim)) < 1.1 * single_view_median_error_m("kinect-v1", 3.4)


def test_status_reports_rate_cells_and_users_each_second():
    statuses: list[Status] = []
    run_rig("three-side-by-side", 5.0, on_status=statuses.append)
    assert len(statuses) == 5
    assert all(28.0 <= s.frames_per_s <= 32.0 for s in statuses[1:])
    assert all(s.cells_total == 3 and s.users == 1 for s in statuses)
    assert "frames/s" in statuses[-1].line()


def test_a_failing_output_neither_stops_fusion_nor_the_other_outputs():
    def broken(frame: Frame) -> None:
        raise RuntimeError("receiver exploded")

    got: list[Frame] = []
    frames, runner, _ = run_rig("three-side-by-side", 2.0, sinks=[broken, got.append])
    assert len(got) == len(frames) > 50
    assert runner.sink_errors == len(frames)


class Vanishing:
    """A cell whose sensor is unplugged after ``frames`` reads."""

    def __init__(self, inner, frames: int) -> None:
        self.inner, self.left = inner, frames
        self.name = inner.name

    @property
    def rate_hz(self) -> float:
        return self.inner.rate_hz

    def read(self, now: float):
        self.left -= 1
        if self.left < 0:
            raise WamtError(f"{self.name}: device disconnected")
        return self.inner.read(now)


class Pushed:
    """A push cell fed by an asyncio queue, like a link to a node below."""

    def __init__(self, name: str, frames: list[Frame]) -> None:
        self.name, self.frames = name, frames

    async def stream(self, submit) -> None:
        for frame in self.frames:
            await asyncio.sleep(0)
            submit(frame)
        await asyncio.Event().wait()


def test_a_vanishing_sensor_is_logged_and_the_others_keep_going(caplog):
    rig = builtin_rig("three-side-by-side")
    clock = VirtualClock()
    sim = build_simulation(rig, epoch_s=clock.now())
    cells = [Vanishing(sim.cells[0], 30), *sim.cells[1:]]
    frames: list[Frame] = []
    runner = Runner(Node("root", rig.world_from_cell(), rig.rate_hz), cells, [frames.append], clock)
    asyncio.run(runner.run(5.0))
    assert runner.cell_errors == (5 * 30 + 1) - 30  # reads at 0, 1/30, ..., 5 s inclusive
    assert len(frames) >= 0.9 * 5 * 30
    assert "device disconnected" in caplog.text


def test_push_cells_and_taps_see_every_frame():
    rig = builtin_rig("three-side-by-side")
    clock = VirtualClock()
    sim = build_simulation(rig, epoch_s=clock.now())
    pushed = [sim.cells[2].read(clock.now() + i / 30) for i in range(5)]
    tapped: list[Frame] = []
    node = Node("root", rig.world_from_cell(), rig.rate_hz)
    runner = Runner(node, sim.cells[:2], [], clock, push_cells=[Pushed("right", pushed)], taps=[tapped.append])
    asyncio.run(runner.run(1.0))
    assert sum(f.cell == "right" for f in tapped) == 5
    assert sum(f.cell == "left" for f in tapped) == 31
