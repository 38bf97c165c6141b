"""``wamt node``: run one node of a node tree; also the service that ``wamt serve`` runs at the root."""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import logging
import math
import signal
from collections.abc import Awaitable, Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import zmq.asyncio

from ..adapter import Adapter
from ..calibration import Transform
from ..clock import WallClock
from ..errors import ConfigError, WamtError
from ..link import Downlink, Keys, Uplink
from ..node import Node
from ..pose import Frame
from ..runner import Runner, Sink, Status
from ..simulation import SimulatedCell, build_simulation
from ..tree import Tree, TreeState, default_state_file, profiles_from_bytes, profiles_to_bytes, resolve_tree
from ..warmup import warm_up

__all__ = ["TreeNode", "run_until_stopped"]

log = logging.getLogger("wamt")


def add_parser(verbs: argparse._SubParsersAction) -> argparse.ArgumentParser:
    node = verbs.add_parser(
        "node",
        help="run one node of the node tree described in a rig file",
        description="Run one (non-root) node of a rig's node tree: merge its cells, send the result to "
        "its parent, and keep the calibration the root hands down. 'wamt serve' runs the root.",
        epilog="example: wamt node --config config/fig1c-cell-per-node.toml --name pc-left",
    )
    node.add_argument("--config", metavar="RIG", required=True, help="rig TOML file with [[node]] tables")
    node.add_argument("--name", required=True, help="the [[node]] to run")
    node.add_argument("--state", metavar="FILE", type=Path,
                      help="where to keep the state the root sends (default: node.state_file or the "
                      "user's state directory)")
    node.add_argument("--duration", type=float, metavar="S", help="stop after S seconds")
    return node


def run(args: argparse.Namespace) -> int:
    tree = resolve_tree(args.config)
    if tree is None:
        raise ConfigError(f"{args.config}: no [[node]] tables; 'wamt node' runs a node of a node tree")
    node = tree.node(args.name)
    if node.parent is None:
        raise ConfigError(f"{args.config}: node {args.name!r} is the root; run it with 'wamt serve'")
    # Before the node joins the tree: a first run compiles the kernels for seconds.
    warm_up()
    service = TreeNode(tree, args.name, state_file=args.state or default_state_file(tree, args.name))
    asyncio.run(run_until_stopped(service.run, [], args.duration))
    log.info("node %s stopped", args.name)
    return 0


async def run_until_stopped(
    run_for: Callable[[float], Awaitable[None]], adapters: Sequence[Adapter], duration_s: float | None
) -> None:
    """Open the adapters in the loop, run until ``duration_s`` or SIGINT/SIGTERM, then close them."""
    opened: list[Adapter] = []
    try:
        for adapter in adapters:
            adapter.open()  # inside the event loop, so that servers among them can use it
            opened.append(adapter)
        task = asyncio.ensure_future(run_for(math.inf if duration_s is None else duration_s))
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, task.cancel)
        with contextlib.suppress(asyncio.CancelledError):
            await task
    finally:
        for adapter in reversed(opened):
            adapter.close()


@dataclass
class _DeferredCell:
    """A simulated cell that reads nothing until the root's state (its epoch) is known."""

    name: str
    rate_hz: float
    current: SimulatedCell | None = None

    def read(self, now: float) -> Frame | None:
        return None if self.current is None else self.current.read(now)


#: How often a node hands the skeleton profiles it learned down to its children, seconds.
HAND_DOWN_PERIOD_S = 1.0


@dataclass
class TreeNode:
    """One node of ``tree``: local cells, children through a Downlink, the parent through an Uplink.

    The root makes the state (calibration, heights, epoch) from the rig; every other node takes it
    from its parent, stores it in ``state_file`` and starts from that file when restarted.
    """

    tree: Tree
    name: str
    sinks: Sequence[Sink] = ()
    state_file: Path | None = None
    rate_hz: float | None = None
    clock: WallClock = field(default_factory=WallClock)

    async def run(self, duration_s: float = math.inf) -> None:
        """Run the node until ``duration_s`` passed or cancelled."""
        context = zmq.asyncio.Context()
        config = self.tree.node(self.name)
        children = self.tree.children(self.name)
        own = self.tree.cells_of(self.name)
        rate_hz = self.rate_hz or self.tree.rig.rate_hz
        cells = [_DeferredCell(c.name, rate_hz) for c in own]
        # The rig's [merge] table and its sensors' noise models hold for every node, not only the root.
        models = self.tree.rig.sensor_models()
        node = Node(self.name, {c: Transform.identity() for c in children}, rate_hz,
                    strategy=self.tree.rig.make_strategy(), sensors={c.name: models[c.name] for c in own})
        downlink = uplink = None
        try:
            if children:
                downlink = Downlink(context, self.name, _listen(config.listen), children,
                                    self._keys(config.keys_dir, children))
                downlink.open()
            if config.parent is not None:
                uplink = Uplink(context, self.name, self.tree.parent_address(self.name),
                                self._keys(config.keys_dir, (config.parent,)))
            apply = _StateApplier(self.tree, self.name, node, cells, downlink, self.state_file, rate_hz)
            if config.parent is None:
                apply.take(TreeState.of_rig(self.tree.rig, self.clock.now()).to_bytes(), save=False)
                log.info("simulation time 0 is %.6f (Unix time)", apply.state.epoch_s)
            elif self.state_file is not None and (saved := TreeState.load(self.state_file)) is not None:
                log.info("node %s: starting from the saved state in %s", self.name, self.state_file)
                apply.take(saved.to_bytes(), save=False)
            sinks = [*self.sinks, *([uplink.send] if uplink else [])]
            runner = Runner(node, cells, sinks, self.clock, on_status=self._log_status,
                            push_cells=[downlink] if downlink else [])
            log.info("node %s: %d cells, children %s, parent %s", self.name, len(cells),
                     ", ".join(children) or "none", config.parent or "none (root)")
            helpers = [
                *([uplink.run(apply.take, _Adopter(self.name, node).take)] if uplink else []),
                *([_hand_down(node, downlink, children)] if downlink else []),
            ]
            await _together(runner.run(duration_s), helpers)
        finally:
            for link in (uplink, downlink):
                if link is not None:
                    link.close()
            context.term()

    def _keys(self, keys_dir: Path | None, peers: tuple[str, ...]) -> Keys | None:
        return None if keys_dir is None else Keys.from_dir(keys_dir, self.name, peers)

    def _log_status(self, status: Status) -> None:
        log.info("%s: %s", self.name, status.line())


def _listen(address: tuple[str, int] | None) -> tuple[str, int]:
    if address is None:
        raise ConfigError("a node with children needs node.listen")
    return address


async def _together(main: Awaitable[None], helpers: list[Awaitable[None]]) -> None:
    """Run ``main`` to its end with ``helpers`` beside it, then stop the helpers."""
    sides = [asyncio.ensure_future(h) for h in helpers]
    try:
        await main
    finally:
        for side in sides:
            side.cancel()
        await asyncio.gather(*sides, return_exceptions=True)


async def _hand_down(node: Node, downlink: Downlink, children: tuple[str, ...]) -> None:
    """Once a second, give each child the skeleton profiles learned here of the people it sees."""
    while True:
        await asyncio.sleep(HAND_DOWN_PERIOD_S)
        for child, profiles in node.profiles_for(children).items():
            downlink.send_profiles(child, profiles_to_bytes(profiles))


@dataclass
class _Adopter:
    """Takes skeleton profiles from the parent and says so when the people they hold change."""

    name: str
    node: Node
    _held: frozenset[int] = frozenset()

    def take(self, data: bytes) -> None:
        profiles = profiles_from_bytes(data, f"node {self.name}: skeleton profiles from the parent")
        tracked = self.node.adopt_profiles(profiles)
        if frozenset(profiles) != self._held:
            self._held = frozenset(profiles)
            log.info("node %s: holds %d people to the skeleton profiles from its parent", self.name, tracked)


@dataclass
class _StateApplier:
    """Takes the root's state: calibrates the node, (re)starts the simulated cells, passes it down."""

    tree: Tree
    name: str
    node: Node
    cells: list[_DeferredCell]
    downlink: Downlink | None
    state_file: Path | None
    rate_hz: float
    state: TreeState | None = None
    _raw: bytes = b""

    def take(self, data: bytes, save: bool = True) -> None:
        if data == self._raw:
            return
        state = TreeState.from_bytes(data, f"node {self.name}: state from the parent")
        missing = [c.name for c in self.cells if c.name not in state.world_from_cell]
        if missing:
            raise WamtError(f"node {self.name}: the state has no calibration for cells {', '.join(missing)}")
        calibration = {c.name: state.world_from_cell[c.name] for c in self.cells}
        self.node.world_from_cell = {**self.node.world_from_cell, **calibration}
        if self.state is None or (state.epoch_s, state.heights_m) != (self.state.epoch_s, self.state.heights_m):
            self._simulate(state)
        if save and self.state_file is not None:
            state.save(self.state_file)
        if self.downlink is not None:
            self.downlink.set_state(data)
        self.state, self._raw = state, data
        log.info("node %s: calibrated, simulation time 0 is %.6f", self.name, state.epoch_s)

    def _simulate(self, state: TreeState) -> None:
        rig = state.apply_heights(self.tree.rig)
        simulated = {c.name: c for c in build_simulation(rig, state.epoch_s, self.rate_hz).cells}
        for cell in self.cells:
            cell.current = simulated[cell.name]
