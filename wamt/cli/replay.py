"""``wamt replay``: feed a recording back as cells through a node and the adapters, like serve."""

from __future__ import annotations

import argparse
import asyncio
import logging

from ..adapter import Adapter, create_adapter, parse_adapter_spec
from ..clock import Clock, VirtualClock, WallClock
from ..node import Node
from ..rig import resolve_rig
from ..runner import Runner
from ..sources.replay import Replay
from .node import run_until_stopped
from .serve import log_status, positive_number

log = logging.getLogger("wamt")


def add_parser(verbs: argparse._SubParsersAction) -> argparse.ArgumentParser:
    replay = verbs.add_parser(
        "replay",
        help="replay a recording through a node and adapters",
        description="Feed the recorded cell frames back, in recorded time (default) or as fast as "
        "possible, re-fusing them with the recording's calibration or another rig's.",
        epilog="example: wamt replay walk.wamtrec --adapter osc",
    )
    replay.add_argument("file", metavar="FILE", help="a recording made by 'wamt record' or 'wamt import'")
    replay.add_argument("--config", metavar="RIG", help="fuse with this rig's calibration instead")
    replay.add_argument("--adapter", action="append", default=[], metavar="NAME[:KEY=VALUE,...]",
                        help="an output adapter with its options, repeatable (see 'wamt adapters')")
    replay.add_argument("--rate", type=positive_number, metavar="HZ", help="merge rate (default: recorded)")
    replay.add_argument("--fast", action="store_true", help="as fast as possible instead of in recorded time")
    return replay


def run(args: argparse.Namespace) -> int:
    clock: Clock = VirtualClock() if args.fast else WallClock()
    replay = Replay(args.file, clock.now())
    world = resolve_rig(args.config).world_from_cell() if args.config else replay.header.world_from_cell
    rate_hz = args.rate or replay.header.rate_hz
    adapters: list[Adapter] = [create_adapter(parse_adapter_spec(s)) for s in args.adapter]
    cells = replay.cells()
    runner = Runner(Node("root", world, rate_hz), cells, [a.send for a in adapters], clock,
                    on_status=None if args.fast else log_status)
    log.info("replaying %s: %d cells, %d frames over %.1f s", args.file, len(cells), replay.span.records,
             replay.span.duration_s)
    asyncio.run(run_until_stopped(runner.run, adapters, replay.span.duration_s + 2.0 / rate_hz))
    log.info("replayed; %d frames superseded before they were read", replay.skipped)
    return 0
