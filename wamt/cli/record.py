"""``wamt record``: store every cell frame of a rig (before merging) in a recording file."""

from __future__ import annotations

import argparse
import asyncio
import logging
import math
import time

from ..clock import Clock, VirtualClock, WallClock
from ..node import Node
from ..recording import RecordingHeader, RecordingWriter
from ..rig import builtin_rig_names, resolve_rig
from ..runner import Runner
from ..simulation import build_simulation
from .serve import positive_number

log = logging.getLogger("wamt")


def add_parser(verbs: argparse._SubParsersAction) -> argparse.ArgumentParser:
    record = verbs.add_parser(
        "record",
        help="record every cell frame of a rig to a file (docs/sources.md)",
        description="Run the rig's cells and append each raw cell frame, before merging, to OUT. "
        "The file survives a crash up to its last complete frame.",
        epilog="example: wamt record walk.wamtrec --duration 10",
    )
    record.add_argument("out", metavar="OUT", help="the recording file to create (must not exist)")
    record.add_argument(
        "--config", metavar="RIG",
        help=f"rig TOML file or built-in rig ({', '.join(builtin_rig_names())}); default: three-side-by-side",
    )
    record.add_argument("--duration", type=positive_number, metavar="S", help="stop after S seconds")
    record.add_argument("--rate", type=positive_number, metavar="HZ", help="override the rig's rate_hz")
    record.add_argument(
        "--fast", action="store_true", help="simulate on a virtual clock, as fast as possible (needs --duration)"
    )
    return record


def run(args: argparse.Namespace) -> int:
    if args.fast and args.duration is None:
        log.error("--fast needs --duration: a virtual clock never stops by itself")
        return 2
    rig = resolve_rig(args.config)
    rate_hz = args.rate or rig.rate_hz
    clock: Clock = VirtualClock(time.time()) if args.fast else WallClock()
    cells = build_simulation(rig, epoch_s=clock.now(), rate_hz=rate_hz).cells
    world = rig.world_from_cell()
    with RecordingWriter(args.out, RecordingHeader(rig.name, rate_hz, world)) as writer:
        runner = Runner(
            Node("root", world, rate_hz), cells, [], clock,
            taps=[lambda frame: writer.write(frame, clock.now())],
        )
        log.info("recording rig %r (%d cells) to %s", rig.name, len(cells), args.out)
        started = time.perf_counter()
        try:
            asyncio.run(runner.run(math.inf if args.duration is None else args.duration))
        except KeyboardInterrupt:
            log.info("interrupted")
        spent = time.perf_counter() - started
    log.info("%d frames, %d bytes (%.0f bytes/frame) in %.2f s", writer.frames, writer.bytes,
             writer.bytes / max(writer.frames, 1), spent)
    return 0
