"""``wamt import``: another system's recording (NTU RGB+D, Azure Kinect) as a wamt recording."""

from __future__ import annotations

import argparse
import logging
import time
from pathlib import Path

from ..sources.azure import import_azure
from ..sources.ntu import import_ntu

log = logging.getLogger("wamt")


def add_parser(verbs: argparse._SubParsersAction) -> argparse.ArgumentParser:
    imports = verbs.add_parser(
        "import",
        help="turn NTU RGB+D or Azure Kinect skeleton files into a recording (docs/sources.md)",
        description="Read the skeletons of another system's recording, one cell per camera, and write "
        "them as a wamt recording that 'wamt replay' and 'wamt export' read. The files do not say where "
        "the cameras stood, so every cell is placed at the world origin: to fuse several cameras, "
        "replay or export with --config RIG, a rig whose cells are named like the cameras.",
        epilog="example: wamt import S001P001R001A001.wamtrec --ntu S001C00?P001R001A001.skeleton",
    )
    imports.add_argument("out", metavar="OUT", type=Path, help="the recording file to create (must not exist)")
    source = imports.add_mutually_exclusive_group(required=True)
    source.add_argument("--ntu", nargs="+", type=Path, metavar="FILE",
                        help="the .skeleton files of one performance, one per camera (cells C001, ...)")
    source.add_argument("--azure", nargs="+", type=Path, metavar="FILE",
                        help="offline processor JSON files, one per device (cells named after the files)")
    return imports


def run(args: argparse.Namespace) -> int:
    started = time.perf_counter()
    imported = import_ntu(args.ntu) if args.ntu else import_azure(args.azure)
    writer = imported.save(args.out)
    counts = ", ".join(f"{cell} {len(frames)}" for cell, frames in imported.frames.items())
    log.info("%s: %d frames (%s) at %.2f Hz, %d bytes, in %.2f s", args.out, writer.frames, counts,
             imported.rate_hz, writer.bytes, time.perf_counter() - started)
    if len(imported.frames) > 1:
        log.warning("the %d cells are all placed at the world origin; fuse them with --config RIG, a rig "
                    "with cells %s", len(imported.frames), ", ".join(imported.frames))
    return 0
