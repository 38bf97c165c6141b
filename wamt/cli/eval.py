"""``wamt eval``: score merge strategies on a simulated scenario against its ground truth."""

from __future__ import annotations

import argparse
import json
import logging
import math
import sys
from pathlib import Path
from typing import Any

from tqdm import tqdm

from ..evaluation import BASELINES, evaluate
from ..merge import STRATEGIES
from ..metrics import format_table, score
from ..scenario import builtin_scenario_names, load_scenario

log = logging.getLogger("wamt")


def add_parser(verbs: argparse._SubParsersAction) -> argparse.ArgumentParser:
    parser = verbs.add_parser(
        "eval",
        help="score merge strategies on a simulated scenario against ground truth",
        description="Run a scenario deterministically, faster than real time, through the node code of "
        "'wamt serve', once per strategy, and score each against the simulator's ground truth. The "
        f"baselines {' and '.join(BASELINES)} are always scored.",
        epilog=f"built-in scenarios: {', '.join(builtin_scenario_names())}",
    )
    parser.add_argument("scenario", metavar="SCENARIO", help="scenario TOML file or built-in scenario name")
    parser.add_argument(
        "--strategy", action="append", default=[], metavar="NAME", choices=sorted(STRATEGIES),
        help=f"a merge strategy to score, repeatable (default: all of {', '.join(sorted(STRATEGIES))})",
    )
    parser.add_argument("--json", type=Path, metavar="OUT", help="write the scores as JSON to OUT")
    parser.add_argument("--report", type=Path, metavar="DIR", help="write a Markdown report with plots to DIR")
    parser.add_argument(
        "--motion-dir", type=Path, action="append", default=[], metavar="DIR",
        help="a folder to look for the scenario's BVH files in, repeatable",
    )
    return parser


def run(args: argparse.Namespace) -> int:
    scenario = load_scenario(args.scenario, tuple(args.motion_dir))
    requested = args.strategy or sorted(STRATEGIES)
    strategies = ["paper", *[s for s in requested if s != "paper"]]
    log.info("evaluating %r (%s): %.0f s, strategies %s", scenario.name, scenario.description,
             scenario.duration_s, ", ".join(strategies))
    with tqdm(total=len(strategies), unit="strategy", file=sys.stderr, leave=False, disable=None,
              bar_format="{l_bar}{bar}| {n:.2f}/{total} strategies [{elapsed}<{remaining}]") as bar:
        done: dict[str, float] = {}

        def progress(name: str, share: float) -> None:
            done[name] = min(share, 1.0)
            bar.n = sum(done.values())
            bar.set_description(name)
            bar.refresh()

        traces, layout = evaluate(scenario, strategies, progress)
    results = {trace.strategy: score(trace) for trace in traces}
    print(format_table(results))
    if args.json is not None:
        document = {"scenario": scenario.name, "strategies": _json_safe(results)}
        args.json.write_text(json.dumps(document, indent=2) + "\n", encoding="utf-8")
        log.info("wrote %s", args.json)
    if args.report is not None:
        from ..report import write_report

        path = write_report(args.report, layout, traces, results)
        log.info("wrote %s", path)
    return 0


def _json_safe(value: Any) -> Any:
    """The scores with NaN as null (JSON has no NaN) and numpy numbers as plain ones."""
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    number = float(value)
    return None if math.isnan(number) else number
