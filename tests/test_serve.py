"""End to end: ``wamt serve`` as a subprocess, read by liblo's oscdump and by a plain UDP socket."""

from __future__ import annotations

import re
import signal
import socket
import subprocess
import sys
import time

import numpy as np
from oscpeer import free_udp_port
from simtools import single_view_median_error_m, unmirrored

from frames import as_array, decode, reassemble
from wamt.joints import JOINT_NAMES
from wamt.rig import builtin_rig
from wamt.simulation import build_simulation

DURATION_S = 4.0
RATE_HZ = 30.0






def serve(*adapters: str) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "wamt.cli", "serve", "--duration", str(DURATION_S), "--rate", str(RATE_HZ)]
    for a in adapters:
        cmd += ["--adapter", a]
    return subprocess.Popen(cmd, stderr=subprocess.PIPE, text=True)


def epoch_from(stderr: str) -> float:
    match = re.search(r"simulation time 0 is ([0-9.]+)", stderr)
    assert match, f"serve did not log its simulation epoch:\n{stderr}"
    return float(match.group(1))


def truth_at(epoch: float, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(frames, joints, 3) ground truth of the default rig's one walker, and (frames,) whether no
    sensor saw the walker from behind then (mirrored views are scored by ``wamt eval``, not here)."""
    sim = build_simulation(builtin_rig("three-side-by-side"), epoch_s=epoch)
    truth = np.stack([sim.world.ground_truth(t)[0][0] for t in times])
    return truth, unmirrored(sim, times)


def receive_json(sock: socket.socket, until: float) -> list[dict]:
    docs = []
    while time.monotonic() < until and len(docs) < 10_000:
        try:
            data = sock.recv(65536)
        except TimeoutError:
            continue
        assert len(data) <= 1472
        docs.append(decode(data))
    return docs


def test_serve_streams_fused_joints_close_to_ground_truth(oscdump_path, tmp_path):
    osc_port, json_port = free_udp_port(), free_udp_port()
    # A file, not a pipe: a full pipe would stall oscdump and make it lose datagrams.
    dump_out = (tmp_path / "oscdump.txt").open("w")
    dump = subprocess.Popen([oscdump_path, "-L", str(osc_port)], stdout=dump_out, text=True)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", json_port))
    sock.settimeout(0.2)
    try:
        time.sleep(0.3)
        proc = serve(f"osc:port={osc_port}", f"udp-json:port={json_port}")
        docs = receive_json(sock, until=time.monotonic() + DURATION_S + 15)
        _, stderr = proc.communicate(timeout=30)
        assert proc.returncode == 0, stderr
    finally:
        sock.close()
        dump.terminate()
        dump.wait(timeout=10)
        dump_out.close()
    osc_lines = (tmp_path / "oscdump.txt").read_text()
    epoch = epoch_from(stderr)
    assert "frames/s" in stderr

    frames = reassemble(docs)
    assert len(frames) >= 0.8 * RATE_HZ * DURATION_S
    tracked = [f for f in frames.values() if f["people"]]
    assert len(tracked) >= 0.8 * len(frames)
    assert all(len(f["people"]) == 1 for f in tracked)
    times = np.array([f["time"] for f in tracked])
    people = [next(iter(f["people"].values())) for f in tracked]
    pos = np.stack([as_array(p["position"], 3) for p in people])
    conf = np.stack([as_array(p["confidence"], 1)[:, 0] for p in people])
    truth, clean = truth_at(epoch, times)
    error = np.linalg.norm(pos - truth, axis=-1)[clean[:, None] & (conf == 1.0)]
    assert error.size > 0.2 * conf.size
    assert np.median(error) < 1.1 * single_view_median_error_m("kinect-v1", 2.8)
    assert np.percentile(error, 95) < 3.0 * single_view_median_error_m("kinect-v1", 3.2)

    check_osc(osc_lines.splitlines(), epoch)


def ntp_to_unix(stamp: str) -> float:
    seconds, fraction = stamp.split(".")
    return int(seconds, 16) + int(fraction, 16) / 2**32 - 2_208_988_800


def check_osc(lines: list[str], epoch: float) -> None:
    frame_lines = [line.split() for line in lines if " /wamt/frame " in line]
    assert len(frame_lines) >= 0.8 * RATE_HZ * DURATION_S
    for stamp, _, types, _number, _users, t in frame_lines:
        assert types == "iid"
        assert abs(ntp_to_unix(stamp) - float(t)) < 1e-3
    joint = re.compile(r"^(\S+) /wamt/user/(\d+)/joint/(\w+) fffffffff((?: \S+){9})$")
    joints = [m for m in map(joint.match, lines) if m]
    assert {m.group(3) for m in joints} == set(JOINT_NAMES)
    seen = [m for m in joints if float(m.group(4).split()[7]) == 1.0]
    assert seen
    times = np.array([ntp_to_unix(m.group(1)) for m in seen])
    names = [JOINT_NAMES.index(m.group(3)) for m in seen]
    got = np.array([[float(v) for v in m.group(4).split()[:3]] for m in seen])
    truth, clean = truth_at(epoch, times)
    error = np.linalg.norm(got - truth[np.arange(len(seen)), names], axis=-1)[clean]
    assert np.median(error) < 1.1 * single_view_median_error_m("kinect-v1", 2.8)


def test_serve_help_names_the_options():
    out = subprocess.run([sys.executable, "-m", "wamt.cli", "serve", "--help"], capture_output=True, text=True)
    assert out.returncode == 0
    for option in ("--config", "--adapter", "--duration", "--rate"):
        assert option in out.stdout


def test_serve_with_broken_config_exits_2_naming_the_file(tmp_path):
    rig = tmp_path / "broken.toml"
    rig.write_text('[rig]\nname = "x"\nrate_hz = "fast"\nmaster = "a"\n')
    out = subprocess.run(
        [sys.executable, "-m", "wamt.cli", "serve", "--config", str(rig), "--duration", "1"],
        capture_output=True, text=True, timeout=60,
    )
    assert out.returncode == 2
    assert "broken.toml" in out.stderr and "rate_hz" in out.stderr


def test_serve_with_unknown_adapter_exits_2_listing_the_installed_ones():
    out = subprocess.run(
        [sys.executable, "-m", "wamt.cli", "serve", "--adapter", "carrier-pigeon", "--duration", "1"],
        capture_output=True, text=True, timeout=60,
    )
    assert out.returncode == 2
    assert "carrier-pigeon" in out.stderr and "osc" in out.stderr and "udp-json" in out.stderr


def started_until(marker: str, *verb: str) -> tuple[subprocess.Popen, list[str]]:
    """``wamt VERB...`` running, once its stderr has shown ``marker`` (at most 30 s); the lines so far."""
    proc = subprocess.Popen([sys.executable, "-m", "wamt.cli", *verb], stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 30
    lines = []
    while time.monotonic() < deadline:
        line = proc.stderr.readline()
        lines.append(line)
        if marker in line or not line:
            break
    return proc, lines


def test_ctrl_c_stops_cleanly_with_exit_0():
    proc, lines = started_until("frames/s", "serve")
    proc.send_signal(signal.SIGINT)
    _, rest = proc.communicate(timeout=30)
    assert proc.returncode == 0, "".join(lines) + rest
    assert "stopped" in rest
    assert "Traceback" not in rest


def test_ctrl_c_in_the_middle_of_other_work_exits_130_without_a_traceback():
    # long-run simulates ten minutes: far from done when interrupted.
    proc, lines = started_until("evaluating", "eval", "long-run")
    time.sleep(0.5)
    proc.send_signal(signal.SIGINT)
    _, rest = proc.communicate(timeout=30)
    assert proc.returncode == 130, "".join(lines) + rest
    assert "interrupted" in rest and "Traceback" not in rest


def test_adapters_verb_lists_installed_adapters_with_options():
    out = subprocess.run([sys.executable, "-m", "wamt.cli", "adapters"], capture_output=True, text=True)
    assert out.returncode == 0
    assert "osc:" in out.stdout and "udp-json:" in out.stdout
    assert "raw 9000" in out.stdout and "wamt 7000" in out.stdout
