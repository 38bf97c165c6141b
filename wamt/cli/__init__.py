"""The ``wamt`` command line: one module per verb, each with ``add_parser`` and ``run``."""

from __future__ import annotations

import argparse
import importlib
import logging
import sys
from collections.abc import Sequence

from ..errors import WamtError

__all__ = ["main"]

# Exit codes: 0 done, 1 failed, 2 usage or configuration error (argparse uses 2 as well), 130 interrupted
# (128 + SIGINT, as shells report it).
EXIT_USAGE = 2
EXIT_INTERRUPTED = 130

# The verb modules of this package, in the order ``wamt --help`` lists them.
VERB_MODULES = (
    "serve",
    "node",
    "keys",
    "adapters",
    "eval",
    "record",
    "import_",
    "replay",
    "export",
    "bench",
)

log = logging.getLogger("wamt")


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="wamt",
        description="Wide Area Motion Tracking: fuse the skeletons of many depth sensors and stream them.",
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="log debug messages")
    verbs = parser.add_subparsers(dest="verb", required=True, metavar="VERB")
    for name in VERB_MODULES:
        verb = importlib.import_module(f"{__name__}.{name}")
        verb.add_parser(verbs).set_defaults(run=verb.run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run one verb; returns the exit code (0 done, 1 failed, 2 usage or configuration error, 130
    interrupted)."""
    args = _parser().parse_args(argv)
    logging.basicConfig(
        stream=sys.stderr,
        level=logging.DEBUG if args.verbose else logging.INFO,
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
        datefmt="%H:%M:%S",
    )
    try:
        return args.run(args)
    except WamtError as err:
        log.error("%s", err)
        return EXIT_USAGE
    except KeyboardInterrupt:
        # Ctrl-C before a verb handles it itself (serve, once serving, stops cleanly): during start-up,
        # compiling the kernels on a first run, or in the middle of an eval.
        log.info("interrupted")
        return EXIT_INTERRUPTED
