"""``wamt serve``: run the root node on a rig and stream fused frames to the adapters."""

from __future__ import annotations

import argparse
import asyncio
import logging
import math

from ..adapter import Adapter, create_adapter, parse_adapter_spec
from ..cells import real_cells
from ..clock import WallClock
from ..node import Node
from ..rig import Rig, builtin_rig_names, resolve_rig
from ..runner import Runner, Status
from ..simulation import build_simulation
from ..tree import Tree, resolve_tree
from ..warmup import warm_up
from .node import TreeNode, run_until_stopped

log = logging.getLogger("wamt")


def positive_number(text: str) -> float:
    """argparse type: a finite number > 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not (value > 0 and math.isfinite(value)):
        raise argparse.ArgumentTypeError(f"expected a number > 0, got {text!r}")
    return value


def add_parser(verbs: argparse._SubParsersAction) -> argparse.ArgumentParser:
    serve = verbs.add_parser(
        "serve",
        help="run the root node on a rig and stream fused skeletons to adapters",
        description="Run the root node: read every cell of the rig, merge, and send each fused frame to "
        "the adapters. Stops cleanly (exit 0) on Ctrl-C or after --duration.",
        epilog="example: wamt serve --adapter osc --adapter udp-json:port=7000",
    )
    serve.add_argument(
        "--config",
        metavar="RIG",
        help="rig TOML file, or the name of a built-in rig "
        f"({', '.join(builtin_rig_names())}); default: three-side-by-side",
    )
    serve.add_argument(
        "--adapter",
        action="append",
        default=[],
        metavar="NAME[:KEY=VALUE,...]",
        help="an output adapter with its options, repeatable (see 'wamt adapters')",
    )
    serve.add_argument("--duration", type=positive_number, metavar="S", help="stop after S seconds")
    serve.add_argument(
        "--rate", type=positive_number, metavar="HZ", help="merge rate, overriding the rig's rate_hz"
    )
    return serve


def run(args: argparse.Namespace) -> int:
    rig = resolve_rig(args.config)
    # Before the clock starts: a first run compiles the kernels for seconds.
    warm_up()
    tree = resolve_tree(args.config)
    rate_hz = args.rate or rig.rate_hz
    adapters: list[Adapter] = [create_adapter(parse_adapter_spec(s)) for s in args.adapter]
    if tree is None:
        run_for = _local_runner(rig, rate_hz, adapters).run
    else:
        run_for = _tree_root(tree, rate_hz, adapters).run
    log.info(
        "serving rig %r (%s): %d cells, %d people, %.0f Hz, adapters: %s",
        rig.name, rig.source, len(rig.cells), len(rig.people), rate_hz, ", ".join(args.adapter) or "none",
    )
    asyncio.run(run_until_stopped(run_for, adapters, args.duration))
    log.info("stopped")
    return 0


def _local_runner(rig: Rig, rate_hz: float, adapters: list[Adapter]) -> Runner:
    """The root node alone, with the rig's simulated cells run in this process and its real ones opened."""
    clock = WallClock()
    epoch_s = clock.now()
    simulated = build_simulation(rig, epoch_s=epoch_s, rate_hz=rate_hz).cells
    log.info("simulation time 0 is %.6f (Unix time)", epoch_s)
    polled, pushed = real_cells(rig, rate_hz)
    node = Node("root", rig.world_from_cell(), rate_hz, strategy=rig.make_strategy(), sensors=rig.sensor_models())
    return Runner(node, [*simulated, *polled], [a.send for a in adapters], clock, on_status=log_status,
                  push_cells=pushed)


def _tree_root(tree: Tree, rate_hz: float, adapters: list[Adapter]) -> TreeNode:
    """The root of the rig's node tree: its own cells plus the nodes below it."""
    log.info("node tree: %s", ", ".join(f"{n.name} <- {n.parent}" if n.parent else n.name for n in tree.nodes))
    return TreeNode(tree, tree.root.name, sinks=[a.send for a in adapters], rate_hz=rate_hz)


def log_status(status: Status) -> None:
    log.info("%s", status.line())
