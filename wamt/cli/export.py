"""``wamt export``: re-fuse a recording and write each person as BVH, or everything as CSV."""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

from tqdm import tqdm

from ..export import fuse_recording, person_tracks, write_bvh, write_csv
from ..recording import read_header, scan
from ..rig import resolve_rig

log = logging.getLogger("wamt")


def add_parser(verbs: argparse._SubParsersAction) -> argparse.ArgumentParser:
    export = verbs.add_parser(
        "export",
        help="export a recording's fused skeletons as BVH or CSV",
        description="Re-fuse a recording as fast as possible and write the result. --bvh OUT writes "
        "one file per person, OUT with '-person<ID>' before the suffix; --csv OUT writes one table.",
        epilog="example: wamt export walk.wamtrec --bvh walk.bvh",
    )
    export.add_argument("file", metavar="FILE", help="a recording made by 'wamt record' or 'wamt import'")
    target = export.add_mutually_exclusive_group(required=True)
    target.add_argument("--bvh", metavar="OUT", type=Path, help="BVH files, one per person")
    target.add_argument("--csv", metavar="OUT", type=Path, help="a CSV table of every fused joint")
    export.add_argument("--config", metavar="RIG", help="fuse with this rig's calibration instead")
    return export


def bvh_path(out: Path, person: int) -> Path:
    """Where the BVH file of ``person`` goes."""
    return out.with_name(f"{out.stem}-person{person}{out.suffix or '.bvh'}")


def run(args: argparse.Namespace) -> int:
    world = resolve_rig(args.config).world_from_cell() if args.config else None
    span = scan(args.file)
    with tqdm(total=span.bytes, unit="B", unit_scale=True, desc="fusing", disable=None) as bar:
        frames = fuse_recording(args.file, world, progress=bar.update)
    if args.csv is not None:
        rows = write_csv(frames, args.csv)
        log.info("wrote %d rows to %s", rows, args.csv)
        return 0
    tracks = person_tracks(frames)
    frame_time = 1.0 / read_header(args.file).rate_hz
    for track in tqdm(tracks, desc="writing BVH", unit="person", disable=None):
        path = bvh_path(args.bvh, track.person)
        write_bvh(track, path, frame_time)
        log.info("person %d: %d frames -> %s", track.person, len(track.times), path)
    if not tracks:
        log.warning("nobody was tracked in %s: no BVH written", args.file)
    return 0
