"""The node tree: its configuration, the state the root hands down, and trees of real processes."""

from __future__ import annotations

import re
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from frames import as_array, decode, reassemble
from wamt.calibration import Transform
from wamt.errors import ConfigError, WamtError
from wamt.rig import load_rig
from wamt.simulation import build_simulation
from wamt.tree import TreeState, load_tree, profiles_from_bytes, profiles_to_bytes

CONFIG = Path(__file__).resolve().parents[1] / "config"
# Median joint error of the person at the root. The simulated trackers' own faults (mirrored back
# views, latency, bias) dominate it; what the tree adds is checked in test_wire.py (< 0.1 mm).
MAX_MEDIAN_ERROR_M = 0.2


def free_port(kind: int = socket.SOCK_STREAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def shipped(name: str, tmp_path: Path) -> Path:
    """A shipped tree config with its listen ports moved to free ones."""
    text = (CONFIG / f"{name}.toml").read_text()
    text = re.sub(r'"127\.0\.0\.1:56\d\d"', lambda _: f'"127.0.0.1:{free_port()}"', text)
    path = tmp_path / f"{name}.toml"
    path.write_text(text)
    return path


def test_the_three_arrangements_of_figure_1_load():
    names = ("fig1a-local-cells", "fig1b-mixed", "fig1c-cell-per-node")
    a, b, c = (load_tree(CONFIG / f"{n}.toml") for n in names)
    assert [n.name for n in a.nodes] == ["root"] and len(a.cells_of("root")) == 3
    assert b.root.name == "hall" and b.children("hall") == ("foyer",)
    assert [x.name for x in b.cells_of("hall")] == ["a-south", "a-west"] and len(b.cells_of("foyer")) == 1
    assert b.parent_address("foyer") == ("127.0.0.1", 5610)
    assert c.cells_of("root") == () and len(c.children("root")) == 3
    assert all(len(c.cells_of(n)) == 1 for n in c.children("root"))


def test_a_rig_without_nodes_has_no_tree():
    assert load_tree(CONFIG / "three-side-by-side.toml") is None


BASE = """
[rig]
name = "t"
master = "a"
[[cell]]
name = "a"
{cell}
[cell.placement]
"""


@pytest.mark.parametrize(
    "nodes, cell, problem",
    [
        ('[[node]]\nname = "r"\n[[node]]\nname = "s"', "", "exactly one node without a parent"),
        ('[[node]]\nname = "r"\n[[node]]\nname = "s"\nparent = "x"', "", r"node\[1\].parent: unknown node 'x'"),
        ('[[node]]\nname = "r"\n[[node]]\nname = "s"\nparent = "t"\n[[node]]\nname = "t"\nparent = "s"\n'
         'listen = "127.0.0.1:1"', "", "cycle"),
        ('[[node]]\nname = "r"\n[[node]]\nname = "s"\nparent = "r"', "", r"node\[0\].listen: .*child 's'"),
        ('[[node]]\nname = "r"\nlisten = "0.0.0.0:5600"\n[[node]]\nname = "s"\nparent = "r"', "",
         r"node\[1\].connect: .*all interfaces"),
        ('[[node]]\nname = "r"\nlisten = "localhost"', "", r"node\[0\].listen: expected \"HOST:PORT\""),
        ('[[node]]\nname = "r"\nlisten = "127.0.0.1:70000"', "", "a port in 1..65535"),
        ('[[node]]\nname = "r"\nlisten = "127.0.0.1:5600"\nkeys = "k"\n[[node]]\nname = "s"\nparent = "r"', "",
         r"node\[1\].keys: parent 'r' uses CURVE"),
        ('[[node]]\nname = "r"', 'node = "q"', r"cell\[0\].node: unknown node 'q'"),
        ("", 'node = "q"', r"cell\[0\].node: names a node, but the file has no \[\[node\]\]"),
        ('[[node]]\nname = "r"\nport = 1', "", r"node\[0\].port: unknown key"),
    ],
)
def test_a_broken_tree_names_the_key_and_the_problem(tmp_path, nodes, cell, problem):
    path = tmp_path / "rig.toml"
    path.write_text(BASE.format(cell=cell) + "\n" + nodes + "\n")
    with pytest.raises(ConfigError, match=problem):
        load_tree(path)


def test_the_state_round_trips_through_bytes_and_a_file(tmp_path):
    rig = load_rig(CONFIG / "fig1c-cell-per-node.toml")
    state = TreeState.of_rig(rig, 1_700_000_000.25)
    path = tmp_path / "deep" / "pc-left.state.json"
    state.save(path)
    again = TreeState.load(path)
    assert again is not None and again.epoch_s == state.epoch_s and again.heights_m == {"walker": 1.75}
    for name, t in state.world_from_cell.items():
        np.testing.assert_allclose(again.world_from_cell[name].translation, t.translation)
        np.testing.assert_allclose(again.world_from_cell[name].rotation, t.rotation)
    assert TreeState.load(tmp_path / "absent.json") is None


@pytest.mark.parametrize("data", [b"", b"[]", b'{"version": 2}', b'{"version": 1, "epoch_s": NaN}', b"\xff"])
def test_a_malformed_state_is_refused(data):
    with pytest.raises(WamtError, match="tree state"):
        TreeState.from_bytes(data, "test")


def test_profiles_change_the_simulated_people():
    rig = load_rig(CONFIG / "fig1c-cell-per-node.toml")
    state = TreeState(0.0, {"center": Transform.identity()}, {"walker": 1.5})
    assert state.apply_heights(rig).people[0].height_m == 1.5


class Tree:
    """Processes of a node tree on this machine: the root (wamt serve) and its nodes (wamt node)."""

    def __init__(self, config: Path, tmp_path: Path, json_port: int):
        self.config, self.tmp, self.json_port = config, tmp_path, json_port
        self.procs: dict[str, subprocess.Popen] = {}
        self.logs: dict[str, Path] = {}

    def start(self, name: str, duration_s: float, root: bool = False, prefix: tuple[str, ...] = ()) -> None:
        wamt = [*prefix, sys.executable, "-m", "wamt.cli"]
        if root:
            cmd = [*wamt, "serve", "--config", str(self.config), "--adapter", f"udp-json:port={self.json_port}"]
        else:
            cmd = [*wamt, "node", "--config", str(self.config), "--name", name,
                   "--state", str(self.tmp / f"{name}.state.json")]
        log = self.tmp / f"{name}.{len(self.logs)}.log"
        self.logs[name] = log
        with log.open("w") as out:
            self.procs[name] = subprocess.Popen([*cmd, "--duration", str(duration_s)], stderr=out)

    def kill(self, name: str) -> None:
        self.procs[name].kill()
        self.procs[name].wait(timeout=10)

    def wait(self) -> None:
        for name, proc in self.procs.items():
            assert proc.wait(timeout=30) in (0, -9), f"{name} failed:\n{self.logs[name].read_text()}"

    def stop(self) -> None:
        for proc in self.procs.values():
            if proc.poll() is None:
                proc.kill()
                proc.wait(timeout=10)

    def log(self, name: str) -> str:
        return self.logs[name].read_text()


def receive(sock: socket.socket, seconds: float) -> list[dict]:
    docs: list[dict] = []
    end = time.monotonic() + seconds
    while time.monotonic() < end and len(docs) < 20_000:
        try:
            docs.append(decode(sock.recv(65536)))
        except TimeoutError:
            continue
    return docs


def json_socket() -> tuple[socket.socket, int]:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(0.1)
    return sock, sock.getsockname()[1]


def tracked_error_m(docs: list[dict], config: Path, epoch: float) -> tuple[np.ndarray, np.ndarray]:
    """Times (frames,) of root frames with one person, and that person's median joint error (frames,)."""
    world = build_simulation(load_rig(config), epoch_s=epoch).world
    frames = [f for f in reassemble(docs).values() if f["users"] == 1]
    times = np.array([f["time"] for f in frames])
    errors = []
    for f in frames:
        person = next(iter(f["people"].values()))
        pos, conf = as_array(person["position"], 3), as_array(person["confidence"], 1)[:, 0]
        truth = world.ground_truth(f["time"])[0][0]
        errors.append(np.median(np.linalg.norm(pos - truth, axis=-1)[conf > 0]))
    return times, np.array(errors)


def epoch_of(log: str) -> float:
    match = re.search(r"simulation time 0 is ([0-9.]+)", log)
    assert match, log
    return float(match.group(1))


def test_three_nodes_with_one_cell_each_under_a_root_track_the_walker(tmp_path):
    config = shipped("fig1c-cell-per-node", tmp_path)
    sock, port = json_socket()
    tree = Tree(config, tmp_path, port)
    try:
        tree.start("root", 8.0, root=True)
        for name in ("pc-left", "pc-center", "pc-right"):
            tree.start(name, 7.5)
        docs = receive(sock, 8.5)
        tree.wait()
    finally:
        tree.stop()
        sock.close()
    epoch = epoch_of(tree.log("root"))
    for name in ("pc-left", "pc-center", "pc-right"):
        assert f"simulation time 0 is {epoch:.6f}" in tree.log(name)
        assert TreeState.load(tmp_path / f"{name}.state.json").epoch_s == pytest.approx(epoch, abs=1e-6)
    times, errors = tracked_error_m(docs, config, epoch)
    # The walker starts outside the views and enters the left one about 1.5 s in.
    assert len(times) > 60, f"only {len(times)} root frames with the walker"
    assert np.median(errors) < MAX_MEDIAN_ERROR_M
    # The root learns the walker's skeleton in its first confident seconds and hands it to the nodes
    # that see him, under their own ids.
    held = [n for n in ("pc-left", "pc-center", "pc-right")
            if "holds 1 people to the skeleton profiles from its parent" in tree.log(n)]
    assert held, "no node took the walker's skeleton profile from the root"


def test_a_mixed_tree_merges_local_and_networked_cells(tmp_path):
    config = shipped("fig1b-mixed", tmp_path)
    sock, port = json_socket()
    tree = Tree(config, tmp_path, port)
    try:
        tree.start("hall", 4.0, root=True)
        tree.start("foyer", 3.5)
        docs = receive(sock, 4.5)
        tree.wait()
    finally:
        tree.stop()
        sock.close()
    times, errors = tracked_error_m(docs, config, epoch_of(tree.log("hall")))
    assert len(times) > 30 and np.median(errors) < MAX_MEDIAN_ERROR_M
    assert "child foyer (re)connected" in tree.log("hall")


def test_one_node_with_local_cells_serves_alone(tmp_path):
    config = shipped("fig1a-local-cells", tmp_path)
    sock, port = json_socket()
    tree = Tree(config, tmp_path, port)
    try:
        tree.start("root", 3.0, root=True)
        docs = receive(sock, 3.5)
        tree.wait()
    finally:
        tree.stop()
        sock.close()
    times, errors = tracked_error_m(docs, config, epoch_of(tree.log("root")))
    assert len(times) > 30 and np.median(errors) < MAX_MEDIAN_ERROR_M


def test_a_restarted_node_starts_from_its_saved_state_without_its_parent(tmp_path):
    config = shipped("fig1c-cell-per-node", tmp_path)
    TreeState.of_rig(load_rig(config), time.time()).save(tmp_path / "pc-left.state.json")
    tree = Tree(config, tmp_path, free_port(socket.SOCK_DGRAM))
    try:
        tree.start("pc-left", 2.5)
        tree.wait()
    finally:
        tree.stop()
    log = tree.log("pc-left")
    assert "starting from the saved state" in log and "cells 1/1 alive" in log


def test_node_refuses_the_root_and_unknown_names(tmp_path):
    config = shipped("fig1c-cell-per-node", tmp_path)
    for name, problem in (("root", "run it with 'wamt serve'"), ("nobody", "no node 'nobody'")):
        cmd = [sys.executable, "-m", "wamt.cli", "node", "--config", str(config), "--name", name]
        result = subprocess.run(cmd, capture_output=True, text=True, timeout=30)
        assert result.returncode == 2 and problem in result.stderr


def test_skeleton_profiles_survive_the_wire_and_bad_ones_are_named():
    lengths = np.full(23, 0.25)
    lengths[4] = np.nan
    back = profiles_from_bytes(profiles_to_bytes({7: lengths}), "test")
    np.testing.assert_array_equal(back[7], lengths)
    for bad, message in (
        (b"not json", "malformed"),
        (profiles_to_bytes({7: np.full(5, 0.25)}), "5 bone lengths"),
        (profiles_to_bytes({7: np.full(23, -0.1)}), "outside"),
        (profiles_to_bytes({7: np.full(23, 9.0)}), "outside"),
        (b'{"version": 9, "profiles": {}}', "version 9"),
    ):
        with pytest.raises(WamtError, match=message):
            profiles_from_bytes(bad, "from the parent")
