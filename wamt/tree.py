"""The node tree: which node runs where, who its parent is, and what the root hands down to all of them.

=====================================  ==================================================================
key                                    meaning
=====================================  ==================================================================
``[[node]]``                           one table per node; none: no tree (``wamt serve`` alone)
``node.name``                          str, required, unique, ``[A-Za-z0-9_-]+``
``node.parent``                        str: the parent node; exactly one node (the root) has none
``node.listen``                        ``"HOST:PORT"`` where the node accepts its children; required
                                       for a node with children. ``127.0.0.1`` keeps it on this machine;
                                       ``0.0.0.0`` (all interfaces) must be asked for explicitly
``node.connect``                       ``"HOST:PORT"`` of the parent, default the parent's ``listen``
``node.keys``                          directory (relative to the file) of CURVE keys made by
                                       ``wamt keys``: the node's ``NAME.key_secret`` and the public
                                       ``NAME.key`` of its parent and children. A link is encrypted and
                                       authenticated when the parent has ``keys``; then so must the child
``node.state_file``                    path (relative to the file) where the node keeps what the root
                                       sent; default ``NAME.state.json`` in the user's state directory
``cell.node``                          (in ``[[cell]]``) the node owning the cell, default the root
=====================================  ==================================================================

What the root distributes (:class:`TreeState`): the calibration of every cell (world_from_cell), each
simulated person's height and the simulation epoch (Unix time of motion time 0), so simulated cells on
every machine simulate the same world. Learned skeleton profiles go down live, from every node to its
children (:func:`profiles_to_bytes`).
"""

from __future__ import annotations

import contextlib
import json
import os
import re
from collections.abc import Iterator
from dataclasses import dataclass, replace
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from .calibration import Transform
from .errors import ConfigError, WamtError
from .joints import PARENTS
from .rig import CellConfig, Rig, builtin_rig_names, load_rig
from .validate import Key, check_unique, integer, read_toml, required, string, table, tables

__all__ = [
    "NodeConfig", "Tree", "TreeState", "load_tree", "resolve_tree", "default_state_file", "MAX_STATE_BYTES",
    "profiles_to_bytes", "profiles_from_bytes",
]

_NAME = re.compile(r"[A-Za-z0-9_-]+")
_ADDRESS = re.compile(r"(?P<host>[A-Za-z0-9.-]+|\*):(?P<port>[0-9]+)")
_NODE_KEYS = ("name", "parent", "listen", "connect", "keys", "state_file")
STATE_VERSION = 1
#: What a node accepts from its parent: calibration of a few hundred cells fits easily.
MAX_STATE_BYTES = 1 << 20
_BONES = int((PARENTS >= 0).sum())
# No bone of a person is longer (metres).
_MAX_BONE_M = 1.5


@dataclass(frozen=True)
class NodeConfig:
    """One node of the tree; addresses are ``(host, port)``."""

    name: str
    parent: str | None
    listen: tuple[str, int] | None
    connect: tuple[str, int] | None
    keys_dir: Path | None
    state_file: Path | None


@dataclass(frozen=True)
class Tree:
    """A rig with its node tree; every cell belongs to exactly one node."""

    rig: Rig
    nodes: tuple[NodeConfig, ...]

    @property
    def root(self) -> NodeConfig:
        return next(n for n in self.nodes if n.parent is None)

    def node(self, name: str) -> NodeConfig:
        """The node called ``name``; ConfigError naming the nodes there are."""
        for node in self.nodes:
            if node.name == name:
                return node
        names = ", ".join(n.name for n in self.nodes)
        raise ConfigError(f"{self.rig.source}: no node {name!r} in the tree; expected one of {names}")

    def children(self, name: str) -> tuple[str, ...]:
        return tuple(n.name for n in self.nodes if n.parent == name)

    def cells_of(self, name: str) -> tuple[CellConfig, ...]:
        return tuple(c for c in self.rig.cells if (c.node or self.root.name) == name)

    def parent_address(self, name: str) -> tuple[str, int]:
        """Where node ``name`` reaches its parent."""
        node = self.node(name)
        if node.connect is not None:
            return node.connect
        listen = None if node.parent is None else self.node(node.parent).listen
        if listen is None:
            raise ConfigError(f"{self.rig.source}: node {name!r} has no parent to connect to")
        return listen


def load_tree(path: Path) -> Tree | None:
    """The rig file's node tree, or None when it has no ``[[node]]`` tables."""
    path = Path(path)
    rig = load_rig(path)
    raw = read_toml(path, str(path))
    if "node" not in raw:
        for i, cell in enumerate(rig.cells):
            if cell.node is not None:
                raise Key(rig.source, f"cell[{i}].node").error("names a node, but the file has no [[node]] tables")
        return None
    key = Key(rig.source, "node")
    nodes = tuple(_parse_node(n, key.at(i), path.parent) for i, n in enumerate(tables(raw["node"], key, 1)))
    check_unique([n.name for n in nodes], key, "node")
    _check_tree(nodes, key)
    names = [n.name for n in nodes]
    for i, cell in enumerate(rig.cells):
        if cell.node is not None and cell.node not in names:
            raise Key(rig.source, f"cell[{i}].node").error(
                f"unknown node {cell.node!r}; expected one of {', '.join(names)}"
            )
    return Tree(rig, nodes)


def resolve_tree(arg: str | None) -> Tree | None:
    """The node tree of a rig named as ``wamt serve --config`` takes it (a path or a built-in name)."""
    if arg is None:
        return None
    if Path(arg).exists():
        return load_tree(Path(arg))
    if arg in builtin_rig_names():
        with resources.as_file(resources.files("wamt.rigs") / f"{arg}.toml") as path:
            return load_tree(path)
    raise ConfigError(f"rig {arg!r}: no such file and no built-in rig of that name")


def _parse_node(raw: Any, key: Key, base_dir: Path) -> NodeConfig:
    node = table(raw, key, _NODE_KEYS)
    name = string(required(node, "name", key / "name", "a string"), key / "name")
    if not _NAME.fullmatch(name):
        raise (key / "name").error(f"invalid name {name!r}; expected letters, digits, '_' or '-' only")
    parent = None if "parent" not in node else string(node["parent"], key / "parent")
    return NodeConfig(
        name=name,
        parent=parent,
        listen=None if "listen" not in node else _address(node["listen"], key / "listen"),
        connect=None if "connect" not in node else _address(node["connect"], key / "connect"),
        keys_dir=None if "keys" not in node else base_dir / string(node["keys"], key / "keys"),
        state_file=None if "state_file" not in node else base_dir / string(node["state_file"], key / "state_file"),
    )


def _address(value: Any, key: Key) -> tuple[str, int]:
    match = _ADDRESS.fullmatch(string(value, key))
    if match is None:
        raise key.error(f"expected \"HOST:PORT\", e.g. \"127.0.0.1:5600\", got {value!r}")
    port = integer(int(match["port"]), key, "a port in 1..65535", lambda p: 0 < p < 65536)
    return match["host"], port


def _check_tree(nodes: tuple[NodeConfig, ...], key: Key) -> None:
    names = [n.name for n in nodes]
    roots = [n.name for n in nodes if n.parent is None]
    if len(roots) != 1:
        raise key.error(f"expected exactly one node without a parent (the root), got {roots or 'none'}")
    for i, node in enumerate(nodes):
        if node.parent is not None and node.parent not in names:
            raise (key.at(i) / "parent").error(f"unknown node {node.parent!r}; expected one of {', '.join(names)}")
        if node.parent is not None and node.connect is None:
            parent = nodes[names.index(node.parent)]
            if parent.listen is None:
                raise (key.at(names.index(node.parent)) / "listen").error(
                    f"node {parent.name!r} has child {node.name!r}; expected \"HOST:PORT\" to listen on"
                )
            if parent.listen[0] in ("*", "0.0.0.0"):
                raise (key.at(i) / "connect").error(
                    f"parent {parent.name!r} listens on all interfaces; expected the \"HOST:PORT\" to reach it"
                )
        if node.parent is not None and nodes[names.index(node.parent)].keys_dir and node.keys_dir is None:
            raise (key.at(i) / "keys").error(f"parent {node.parent!r} uses CURVE keys; expected a keys directory")
        _check_no_cycle(node, nodes, names, key.at(i))


def _check_no_cycle(node: NodeConfig, nodes: tuple[NodeConfig, ...], names: list[str], key: Key) -> None:
    seen = [node.name]
    parent = node.parent
    while parent is not None:
        if parent in seen:
            raise (key / "parent").error(f"the parents form a cycle ({' -> '.join([*seen, parent])})")
        seen.append(parent)
        parent = nodes[names.index(parent)].parent


def default_state_file(tree: Tree, name: str) -> Path:
    """Where node ``name`` keeps the root's state unless its table or the command line says otherwise."""
    configured = tree.node(name).state_file
    if configured is not None:
        return configured
    base = Path(os.environ.get("XDG_STATE_HOME") or Path.home() / ".local" / "state")
    return base / "wamt" / tree.rig.name / f"{name}.state.json"


@dataclass(frozen=True, eq=False)
class TreeState:
    """What the root hands down: epoch_s (Unix s of motion time 0), world_from_cell and heights_m."""

    epoch_s: float
    world_from_cell: dict[str, Transform]
    heights_m: dict[str, float]

    @classmethod
    def of_rig(cls, rig: Rig, epoch_s: float) -> TreeState:
        """The root's state: calibration from the rig's placements, heights of its gait people."""
        heights = {p.name: p.height_m for p in rig.people if p.height_m is not None}
        return cls(epoch_s, rig.world_from_cell(), heights)

    def apply_heights(self, rig: Rig) -> Rig:
        """``rig`` with its people's heights replaced by the distributed ones."""
        people = tuple(
            replace(p, height_m=self.heights_m[p.name]) if p.name in self.heights_m and p.height_m else p
            for p in rig.people
        )
        return replace(rig, people=people)

    def to_bytes(self) -> bytes:
        cells = {
            name: {"rotation": t.rotation.tolist(), "translation": t.translation.tolist()}
            for name, t in self.world_from_cell.items()
        }
        doc = {"version": STATE_VERSION, "epoch_s": self.epoch_s, "cells": cells, "heights_m": self.heights_m}
        return json.dumps(doc, sort_keys=True).encode("utf-8")

    @classmethod
    def from_bytes(cls, data: bytes, source: str) -> TreeState:
        """Parse and check; raises WamtError naming ``source`` and the problem."""
        with _parsing(source, "tree state", data) as doc:
            epoch = _finite(doc["epoch_s"])
            cells = {
                str(name): Transform(np.array(t["rotation"], float), np.array(t["translation"], float))
                for name, t in doc["cells"].items()
            }
            heights = {str(name): _finite(h) for name, h in doc["heights_m"].items()}
        return cls(epoch, cells, heights)

    def save(self, path: Path) -> None:
        """Write atomically, so a node killed while writing still finds the previous state."""
        path.parent.mkdir(parents=True, exist_ok=True)
        partial = path.with_name(path.name + ".partial")
        partial.write_bytes(self.to_bytes())
        partial.replace(path)

    @classmethod
    def load(cls, path: Path) -> TreeState | None:
        """The saved state, or None when the file does not exist."""
        try:
            data = path.read_bytes()
        except FileNotFoundError:
            return None
        except OSError as err:
            raise WamtError(f"{path}: cannot read the saved tree state: {err.strerror or err}") from err
        return cls.from_bytes(data, str(path))


def _finite(value: Any) -> float:
    number = float(value)
    if isinstance(value, bool) or not np.isfinite(number):
        raise ValueError(f"expected a finite number, got {value!r}")
    return number


def profiles_to_bytes(profiles: dict[int, np.ndarray]) -> bytes:
    """Skeleton profiles for a child: its person id -> bone lengths (bones,) metres, NaN for a free bone."""
    doc = {
        "version": STATE_VERSION,
        "profiles": {str(pid): [None if not np.isfinite(v) else float(v) for v in lengths]
                     for pid, lengths in profiles.items()},
    }
    return json.dumps(doc, sort_keys=True).encode("utf-8")


def profiles_from_bytes(data: bytes, source: str) -> dict[int, np.ndarray]:
    """Parse and check profiles made by :func:`profiles_to_bytes`; raises WamtError naming the problem."""
    profiles = {}
    with _parsing(source, "skeleton profiles", data) as doc:
        for pid, lengths in doc["profiles"].items():
            if len(lengths) != _BONES:
                raise ValueError(f"person {pid} has {len(lengths)} bone lengths, expected {_BONES}")
            values = np.array([np.nan if v is None else _finite(v) for v in lengths])
            if np.any(values[np.isfinite(values)] <= 0.0) or np.any(values[np.isfinite(values)] > _MAX_BONE_M):
                raise ValueError(f"person {pid} has a bone length outside (0, {_MAX_BONE_M}] m")
            profiles[int(pid)] = values
    return profiles


@contextlib.contextmanager
def _parsing(source: str, what: str, data: bytes) -> Iterator[dict[str, Any]]:
    """The JSON document in ``data``, checked for size and version; any error in the ``with`` body or
    the document becomes a WamtError naming ``source`` and ``what``."""
    if len(data) > MAX_STATE_BYTES:
        raise WamtError(f"{source}: {what} of {len(data)} bytes exceed {MAX_STATE_BYTES}")
    try:
        doc = json.loads(data.decode("utf-8"))
        if doc["version"] != STATE_VERSION:
            raise WamtError(f"{source}: {what} version {doc['version']}, expected {STATE_VERSION}")
        yield doc
    except (ValueError, KeyError, TypeError, AttributeError) as err:
        raise WamtError(f"{source}: malformed {what} ({type(err).__name__}: {err})") from err
