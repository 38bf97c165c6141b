"""Benchmarks of the node tree: latency across three levels, bytes per pose, sustained load of a root.

Run: ``python benchmarks/tree.py [--seconds 10]``. Latency: 16 cells at 60 Hz on 4 leaf nodes under
2 middle nodes under the root, one process per node, linked over loopback TCP; a cell's frame
carries its read time, and the root's sink measures how long after the newest contributing cell
frame each merged frame with news reaches it. Measured side by side, the floor: the same processes
and links with nodes that pass each frame on at once instead of merging, which is what the machine,
the links and the wire format cost before any merge. Load: the root's cost per merge round (decode
every child's message, submit, merge) for cells x people, on one core, giving the highest rate it
sustains.
"""

from __future__ import annotations

import argparse
import asyncio
import multiprocessing as mp
import socket
import time
from collections.abc import Callable
from dataclasses import replace

import numpy as np
import zmq.asyncio

from wamt.calibration import Transform
from wamt.clock import VirtualClock, WallClock
from wamt.joints import N_JOINTS
from wamt.link import Downlink, Uplink
from wamt.node import Node
from wamt.pose import Frame
from wamt.runner import Runner
from wamt.wire import HEADER_BYTES, USER_BYTES, decode_frame, encode_frame

RATE_HZ = 60.0


def person_frame(cell: str, now: float, sequence: int, people: int = 1) -> Frame:
    """``people`` fully tracked standing people, 1 m apart, as a cell sees them."""
    positions = np.zeros((people, N_JOINTS, 3))
    positions[..., 0] = np.arange(people)[:, None] * 1.0
    positions[..., 1] = np.linspace(0.1, 1.7, N_JOINTS)
    rotations = np.tile([0.0, 0.0, 0.0, 1.0], (people, N_JOINTS, 1))
    conf = np.ones((people, N_JOINTS))
    ids = np.arange(1, people + 1)
    return Frame(cell, now, sequence, ids, positions, rotations, conf, conf.copy(), conf.copy())


class SyntheticCell:
    """A cell that sees one person and stamps its frames with the read time."""

    def __init__(self, name: str):
        self.name, self.rate_hz, self._sequence = name, RATE_HZ, 0

    def read(self, now: float) -> Frame:
        self._sequence += 1
        return person_frame(self.name, time.time(), self._sequence)


class FirstArrival:
    """The root's sink: how long after its newest cell frame each merged frame with news arrives. A merge
    that repeats what an earlier one showed (no child had anything new) brings no cell frame to the output."""

    def __init__(self, latencies: list[float]):
        self.latencies, self._newest = latencies, -float("inf")

    def __call__(self, frame: Frame) -> None:
        if frame.n_users and frame.timestamp > self._newest:
            self.latencies.append(time.time() - frame.timestamp)
            self._newest = frame.timestamp


def run_node(name: str, cells: list[str], children: list[str], listen: int | None, parent: int | None,
             seconds: float, results: mp.Queue | None) -> None:
    async def main() -> None:
        context = zmq.asyncio.Context()
        node = Node(name, {c: Transform.identity() for c in [*cells, *children]}, RATE_HZ)
        latencies: list[float] = []
        sinks = []
        uplink = downlink = None
        if parent is not None:
            uplink = Uplink(context, name, ("127.0.0.1", parent), None)
            sinks.append(uplink.send)
        else:
            sinks.append(FirstArrival(latencies))
        if listen is not None:
            downlink = Downlink(context, name, ("127.0.0.1", listen), tuple(children), None)
            downlink.open()
        runner = Runner(node, [SyntheticCell(c) for c in cells], sinks, WallClock(),
                        push_cells=[downlink] if downlink else [])
        side = asyncio.ensure_future(uplink.run(lambda _: None)) if uplink else None
        await runner.run(seconds)
        if side:
            side.cancel()
        if results is not None:
            results.put(latencies)

    asyncio.run(main())


def run_relay(name: str, cells: list[str], children: list[str], listen: int | None, parent: int | None,
              seconds: float, results: mp.Queue | None) -> None:
    """A node of the floor tree: the same links as :func:`run_node`, but each frame, its own cells'
    newest or a child's, goes on as it comes, unmerged."""
    async def main() -> None:
        context = zmq.asyncio.Context()
        latencies: list[float] = []
        uplink = Uplink(context, name, ("127.0.0.1", parent), None) if parent is not None else None
        sink = FirstArrival(latencies)

        def submit(frame: Frame) -> None:
            if uplink is None:
                sink(frame)
            else:
                uplink.send(replace(frame, cell=name))

        tasks = [asyncio.ensure_future(uplink.run(lambda _: None))] if uplink else []
        if listen is not None:
            downlink = Downlink(context, name, ("127.0.0.1", listen), tuple(children), None)
            downlink.open()
            tasks.append(asyncio.ensure_future(downlink.stream(submit)))
        sources = [SyntheticCell(c) for c in cells]
        loop = asyncio.get_running_loop()
        start = loop.time()
        for tick in range(int(seconds * RATE_HZ)):
            await asyncio.sleep(max(0.0, start + tick / RATE_HZ - loop.time()))
            if sources:
                submit([cell.read(0.0) for cell in sources][-1])
        for task in tasks:
            task.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)
        if results is not None:
            results.put(latencies)

    asyncio.run(main())


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def latency(seconds: float, node: Callable[..., None] = run_node) -> np.ndarray:
    """Latencies (s) at the root of the three-level tree whose processes run ``node``."""
    results: mp.Queue = mp.Queue()
    root_port, mid_ports = free_port(), [free_port(), free_port()]
    mids = ["mid0", "mid1"]
    specs = [("root", [], mids, root_port, None, seconds + 2, results)]
    for m, mid in enumerate(mids):
        leaves = [f"leaf{m}{k}" for k in range(2)]
        specs.append((mid, [], leaves, mid_ports[m], root_port, seconds + 1.5, None))
        for leaf in leaves:
            specs.append((leaf, [f"{leaf}c{i}" for i in range(4)], [], None, mid_ports[m], seconds + 1, None))
    procs = [mp.Process(target=node, args=spec) for spec in specs]
    for p in procs:
        p.start()
    values = np.array(results.get(timeout=seconds + 60))
    for p in procs:
        p.join(timeout=30)
    # The first second includes start-up (imports, connecting).
    return values[int(RATE_HZ):]


def root_round_s(cells: int, people: int, rounds: int = 200) -> float:
    """Mean seconds of one merge round at a root: decode ``cells`` messages of ``people`` each, merge."""
    clock = VirtualClock()
    node = Node("root", {f"c{i}": Transform.identity() for i in range(cells)}, RATE_HZ)
    times = [clock.now() + r / RATE_HZ for r in range(rounds)]
    # What the children sent, made beforehand: only the root's own work is timed.
    messages = [[encode_frame(person_frame(f"c{i}", now, r + 1, people)) for i in range(cells)]
                for r, now in enumerate(times)]
    started = time.perf_counter()
    for now, sent in zip(times, messages):
        for message in sent:
            node.submit(decode_frame(message), now)
    return (time.perf_counter() - started) / rounds


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0)
    args = parser.parse_args()
    one = len(encode_frame(person_frame("hall", 0.0, 1)))
    print(f"bytes per person-pose: {USER_BYTES} (a one-person message from cell 'hall': {one}, "
          f"header {HEADER_BYTES} + name)")
    for what, node in (("merging", run_node), ("floor, unmerged", run_relay)):
        ms = latency(args.seconds, node) * 1000
        print(f"latency cell -> root output, 3 levels, 16 cells, 60 Hz, {what}: n={ms.size} "
              f"p50={np.percentile(ms, 50):.2f} ms p99={np.percentile(ms, 99):.2f} ms max={ms.max():.2f} ms")
    for cells, people in ((16, 1), (16, 4), (32, 4), (64, 4)):
        round_s = root_round_s(cells, people)
        hz = 1.0 / round_s
        print(f"root on one core: {cells} cells x {people} people: {round_s * 1000:.2f} ms per round -> "
              f"{hz:.0f} Hz, {cells * people * hz:.0f} cell-person-poses/s")


if __name__ == "__main__":
    main()
