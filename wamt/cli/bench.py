"""``wamt bench``: measure how fast wamt works; ``wamt bench merge`` times the fused frame, ``wamt bench
eval`` the evaluation of a scenario."""

from __future__ import annotations

import argparse
import json
import logging
import sys
from collections.abc import Callable
from pathlib import Path

from tqdm import tqdm

from .. import benchmark_eval as ev
from ..benchmark import (
    CELL_COUNTS,
    PEOPLE_COUNTS,
    SIZE,
    cases_document,
    format_cases,
    pin_to_one_core,
    run_merge_benchmark,
)
from ..benchmark_eval import eval_cases_document, format_eval_cases, run_eval_benchmark
from ..errors import ConfigError

log = logging.getLogger("wamt")


def add_parser(verbs: argparse._SubParsersAction) -> argparse.ArgumentParser:
    parser = verbs.add_parser(
        "bench",
        help="measure how fast wamt works",
        description="Benchmarks of wamt, one per sub-command, each on one core.",
    )
    benchmarks = parser.add_subparsers(dest="benchmark", required=True, metavar="BENCHMARK")
    merge = benchmarks.add_parser(
        "merge",
        help="time the fused frame: every merge strategy, the whole node merge, the paper against its "
        "per-joint reference",
        description=f"Time one fused frame of {SIZE[0]} cells x {SIZE[1]} people per registered strategy "
        "(the strategy call alone, the identity association alone, and the whole node merge), the "
        "vectorised paper strategy against a per-joint reference after checking they agree, and the "
        f"cost against cells ({', '.join(map(str, CELL_COUNTS))} at {SIZE[1]} people) and people "
        f"({', '.join(map(str, PEOPLE_COUNTS))} at {SIZE[0]} cells).",
    )
    merge.add_argument("--json", type=Path, metavar="OUT", help="write the cases as JSON to OUT")
    merge.add_argument("--seconds", type=float, default=1.0, metavar="S",
                       help="time budget of each case, seconds (default: 1)")
    evaluation = benchmarks.add_parser(
        "eval",
        help=f"time 'wamt eval {ev.SCENARIO}' against real time, its parts, its cost against cells and people",
        description=f"Time the evaluation of the built-in {ev.SCENARIO!r} scenario for {ev.HEADLINE_S:g} "
        f"simulated seconds with the strategies {', '.join(ev.STRATEGIES)} (target: at most "
        f"{ev.TARGET_WALL_S:g} s), split into the first run, the replay of the other strategies, the "
        f"best-single baseline and the scoring, and the seconds per simulated second of its first "
        f"{', '.join(map(str, ev.CELL_COUNTS))} cells (all people) and first "
        f"{', '.join(map(str, ev.PEOPLE_COUNTS))} people (all cells).",
    )
    evaluation.add_argument("--json", type=Path, metavar="OUT", help="write the cases as JSON to OUT")
    evaluation.add_argument("--seconds", type=float, default=ev.SCALING_S, metavar="S",
                            help=f"simulated seconds of each scaling case (default: {ev.SCALING_S:g}); the "
                            f"headline always runs {ev.HEADLINE_S:g} s")
    return parser


def run(args: argparse.Namespace) -> int:
    return _BENCHMARKS[args.benchmark](args)


def _merge(args: argparse.Namespace) -> int:
    if not args.seconds > 0:
        raise ConfigError(f"--seconds must be a number > 0, got {args.seconds}")
    core = pin_to_one_core()
    log.info("benchmarking the merge on %s, %g s per case", "one core" if core is None else f"core {core}",
             args.seconds)
    with tqdm(file=sys.stderr, leave=False, disable=None, unit="case") as bar:
        cases = run_merge_benchmark(args.seconds, progress=_progress(bar))
    print(format_cases(cases), end="")
    if args.json is not None:
        args.json.write_text(json.dumps(cases_document(cases), indent=2) + "\n", encoding="utf-8")
        log.info("wrote %s", args.json)
    return 0


def _eval(args: argparse.Namespace) -> int:
    if not args.seconds > 0:
        raise ConfigError(f"--seconds must be a number > 0, got {args.seconds}")
    core = pin_to_one_core()
    log.info("benchmarking the evaluation on %s, %g simulated s per scaling case",
             "one core" if core is None else f"core {core}", args.seconds)
    with tqdm(file=sys.stderr, leave=False, disable=None, unit="job") as bar:
        cases = run_eval_benchmark(args.seconds, progress=_progress(bar))
    print(format_eval_cases(cases), end="")
    if args.json is not None:
        args.json.write_text(json.dumps(eval_cases_document(cases), indent=2) + "\n", encoding="utf-8")
        log.info("wrote %s", args.json)
    return 0


def _progress(bar: tqdm) -> Callable[[str, int, int], None]:
    """A benchmark's progress(label, done, total), shown on the bar."""

    def progress(label: str, done: int, total: int) -> None:
        bar.total = total
        bar.n = done
        bar.set_description(label)
        bar.refresh()

    return progress


_BENCHMARKS = {"merge": _merge, "eval": _eval}
