"""Several hosts on one machine: a root and three node "PCs" in network namespaces joined by links with
delay and loss; a node is killed and restarted mid-stream while the others keep tracking."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from test_tree import CONFIG, Tree, epoch_of

PORT = 5620
RECEIVER = """
import json, socket, sys, time
sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
sock.bind(("127.0.0.1", int(sys.argv[1])))
sock.settimeout(0.1)
end = time.time() + float(sys.argv[2])
with open(sys.argv[3], "w") as out:
    while time.time() < end:
        try:
            doc = json.loads(sock.recv(65536))
        except TimeoutError:
            continue
        if doc["part"][0] == 0:
            out.write(f"{time.time()} {doc['users']}\\n")
            out.flush()
"""


def _ip(*args: str) -> None:
    subprocess.run(["ip", *args], check=True, timeout=10, capture_output=True)


@pytest.fixture
def hosts(tmp_path):
    """Namespaces "r" (the root's PC) and "1".."3", each node PC joined to the root by its own link with
    5 ms +- 1 ms delay each way and 1 % loss (TUN devices and the relay of impairment.py)."""
    tag = f"w{os.getpid() % 100000}"
    names = {k: f"{tag}{k}" for k in ("r", "1", "2", "3")}
    reason = None
    if os.geteuid() != 0:
        reason = "network namespaces need root"
    elif not Path("/dev/net/tun").exists():
        reason = "no /dev/net/tun for the impaired links"
    else:
        try:
            _ip("netns", "add", names["r"])
        except (subprocess.CalledProcessError, FileNotFoundError) as err:
            reason = f"'ip netns add' failed: {getattr(err, 'stderr', b'').decode(errors='replace') or err}"
    if reason is not None:
        if os.environ.get("CI") == "true":
            pytest.fail(f"{reason}; the namespace test must run when CI=true")
        pytest.skip(reason)
    devices = [(f"{tag}r{i}", f"{tag}c{i}") for i in ("1", "2", "3")]
    relay = None
    try:
        for pair in devices:
            for device in pair:
                _ip("tuntap", "add", "dev", device, "mode", "tun")
        relay = subprocess.Popen(
            [sys.executable, str(Path(__file__).with_name("impairment.py")), "--seconds", "60",
             *[d for pair in devices for d in pair]],
            stdout=subprocess.PIPE, stderr=(tmp_path / "impairment.log").open("w"), text=True)
        assert relay.stdout is not None and relay.stdout.readline().strip() == "ready", "the relay did not start"
        _ip("-n", names["r"], "link", "set", "lo", "up")
        for i, (root_side, node_side) in zip(("1", "2", "3"), devices):
            ns = names[i]
            _ip("netns", "add", ns)
            _ip("-n", ns, "link", "set", "lo", "up")
            for where, device, own, other in ((names["r"], root_side, "1", "2"), (ns, node_side, "2", "1")):
                _ip("link", "set", device, "netns", where)
                _ip("-n", where, "addr", "add", f"10.77.{i}.{own}", "peer", f"10.77.{i}.{other}", "dev", device)
                _ip("-n", where, "link", "set", device, "up")
        yield names
    finally:
        for ns in names.values():
            subprocess.run(["ip", "netns", "del", ns], timeout=10, capture_output=True)
        for pair in devices:
            for device in pair:  # those never moved into a namespace
                subprocess.run(["ip", "tuntap", "del", "dev", device, "mode", "tun"], timeout=10,
                               capture_output=True)
        if relay is not None:
            # With its devices gone the relay stops by itself and says what it carried.
            try:
                relay.wait(timeout=5)
            except subprocess.TimeoutExpired:
                relay.kill()
                relay.wait(timeout=10)
    carried = (tmp_path / "impairment.log").read_text()
    print(carried)
    match = re.search(r"carried (\d+) packets, dropped (\d+)", carried)
    assert match and int(match[1]) > 0 and int(match[2]) > 0, f"the links were not impaired: {carried}"


def wait_for_tracking(received: Path, timeout_s: float) -> None:
    """Until the root has sent a frame with the walker; fails after ``timeout_s``."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if received.exists() and any(line.split()[1] != "0" for line in received.read_text().splitlines()):
            return
        time.sleep(0.05)
    raise AssertionError("the root never sent a frame with the walker")


def wait_for_child(tree: Tree, child: str, timeout_s: float) -> None:
    """Until the root has logged ``child``'s connection; fails after ``timeout_s``."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if f"root-children: child {child}" in tree.log("root"):
            return
        time.sleep(0.05)
    raise AssertionError(f"{child} never connected to the root")


def tree_config(tmp_path: Path) -> Path:
    text = (CONFIG / "fig1c-cell-per-node.toml").read_text()
    text = text.replace('listen = "127.0.0.1:5620"', f'listen = "0.0.0.0:{PORT}"')
    for i, name in enumerate(("pc-center", "pc-left", "pc-right"), start=1):
        text = text.replace(f'name = "{name}"\nparent = "root"',
                            f'name = "{name}"\nparent = "root"\nconnect = "10.77.{i}.1:{PORT}"')
    # At half speed the walker enters the left view (x > 0.7 m) only 8 s into the motion, well after the
    # outage even on a slow machine.
    text = text.replace("speed = 1.0", "speed = 0.5")
    path = tmp_path / "tree.toml"
    path.write_text(text)
    return path


def clock_s(hh_mm_ss: str) -> int:
    hh, mm, ss = (int(x) for x in hh_mm_ss.split(":"))
    return hh * 3600 + mm * 60 + ss


def test_a_node_killed_and_restarted_mid_stream_rejoins_while_the_rest_keeps_tracking(hosts, tmp_path):
    config = tree_config(tmp_path)
    ns = {"pc-center": hosts["1"], "pc-left": hosts["2"], "pc-right": hosts["3"]}
    tree = Tree(config, tmp_path, 7000)
    received = tmp_path / "received.txt"
    receiver = subprocess.Popen(["ip", "netns", "exec", hosts["r"], sys.executable, "-c", RECEIVER, "7000",
                                 "13", str(received)])
    try:
        tree.start("root", 11.0, root=True, prefix=("ip", "netns", "exec", hosts["r"]))
        for name, where in ns.items():
            tree.start(name, 10.5, prefix=("ip", "netns", "exec", where))
        # The walker starts in the right view and reaches the left one 8 s into the motion; pc-left sees
        # nothing before, so killing it must not disturb tracking.
        wait_for_tracking(received, timeout_s=8.0)
        # On a loaded machine pc-left may start last: the test is of its rejoining, so it must have joined.
        wait_for_child(tree, "pc-left", timeout_s=5.0)
        killed = time.time()
        tree.kill("pc-left")
        time.sleep(1.0)
        restarted = time.time()
        tree.start("pc-left", 4.0, prefix=("ip", "netns", "exec", ns["pc-left"]))
        tree.wait()
        receiver.wait(timeout=30)
    finally:
        tree.stop()
        if receiver.poll() is None:
            receiver.kill()
            receiver.wait(timeout=10)
    root_log = tree.log("root")
    back_s = restarted + 1.0 - epoch_of(root_log)
    assert back_s < 7.5, f"the outage ended {back_s:.1f} s into the motion, when the walker nears the left view"
    rows = np.loadtxt(received, ndmin=2)
    times, users = rows[:, 0], rows[:, 1]
    outage = (times > killed) & (times < restarted + 1.0)
    gaps = np.diff(times[outage])
    print(f"root frames during the outage: {outage.sum()} in {restarted + 1.0 - killed:.1f} s, longest gap "
          f"{gaps.max() * 1000:.0f} ms at {times[outage][gaps.argmax()] - killed:.2f} s after the kill, "
          f"with the walker: {int(users[outage].sum())}")
    assert outage.sum() >= 0.9 * 30 * (restarted + 1.0 - killed)
    # A loaded two-core machine stalls the root's output for up to ~150 ms now and then; a root waiting on
    # the dead child would instead lose frames (the count above) or stall far longer.
    assert gaps.max() < 0.25 and users[outage].mean() > 0.9
    # The restarted node rejoins: the root sees its new session and hands it the state again.
    assert epoch_of(root_log) > 0
    rejoined = [m for m in re.finditer(r"(\d\d:\d\d:\d\d) INFO wamt.link: root-children: child pc-left", root_log)]
    assert len(rejoined) == 2, root_log
    # From the restarted node's first log line, not from its launch: starting Python and importing take
    # seconds of their own on a loaded machine.
    started = re.search(r"^(\d\d:\d\d:\d\d) ", tree.log("pc-left"), re.M)
    assert started, tree.log("pc-left")
    delay_s = (clock_s(rejoined[1].group(1)) - clock_s(started.group(1))) % 86400
    print(f"pc-left rejoined {delay_s} s (log clock, 1 s resolution) after it started")
    assert delay_s <= 2
    assert "cells 1/1 alive" in tree.log("pc-left")
