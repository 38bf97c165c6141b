"""The Godot 4 addon (godot/addons/wamt) in the real engine, headless, fed by a real `wamt serve`.

pytest listens to the same stream on a second adapter port and computes what every bone must be:
keep-last joint values per person, the preset's bone for each joint, the rig's rest as T-pose.
"""

from __future__ import annotations

import json
import math
import select
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from oscpeer import free_udp_port

from frames import as_array, decode, reassemble
from wamt import quaternion as q
from wamt.joints import JOINT_NAMES, PARENTS

GODOT_PROJECT = Path(__file__).resolve().parents[1] / "godot"
SERVE_S = 3.0
RATE_HZ = 30.0
# A walker who stays in view, and a runner who leaves every sensor's range and is removed.
RIG = """
[rig]
name = "godot-test"
rate_hz = 30.0
master = "center"
seed = 3
[[cell]]
name = "center"
[cell.placement]
position = [0.0, 1.0, 0.0]
orientation = [0.0, 3.0, 0.0]
[[person]]
name = "walker"
motion = "gait"
path = [[-1.0, 2.6], [1.0, 2.6]]
[[person]]
name = "runner"
motion = "gait"
path = [[0.6, 3.2], [0.6, 14.0]]
speed = 1.8
"""
HUMANOID = {"waist": "Hips", "torso": "Spine", "neck": "Neck", "head": "Head"}
for _side, _s in (("left", "Left"), ("right", "Right")):
    HUMANOID.update({
        f"{_side}_collar": f"{_s}Shoulder", f"{_side}_shoulder": f"{_s}UpperArm",
        f"{_side}_elbow": f"{_s}LowerArm", f"{_side}_wrist": f"{_s}Hand", f"{_side}_hip": f"{_s}UpperLeg",
        f"{_side}_knee": f"{_s}LowerLeg", f"{_side}_ankle": f"{_s}Foot", f"{_side}_foot": f"{_s}Toes",
    })
MIXAMO_NAMES = {
    "LeftUpperArm": "LeftArm", "LeftLowerArm": "LeftForeArm", "RightUpperArm": "RightArm",
    "RightLowerArm": "RightForeArm", "LeftUpperLeg": "LeftUpLeg", "LeftLowerLeg": "LeftLeg",
    "RightUpperLeg": "RightUpLeg", "RightLowerLeg": "RightLeg", "LeftToes": "LeftToeBase",
    "RightToes": "RightToeBase",
}
MIXAMO = {j: "mixamorig_" + MIXAMO_NAMES.get(b, b) for j, b in HUMANOID.items()}
BONE_TABLES = {"Mannequins": HUMANOID, "Mixamo": MIXAMO}




def run_checked(cmd: list[str], timeout: float) -> str:
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    output = done.stdout + done.stderr
    assert done.returncode == 0, output
    assert "ERROR" not in output, output
    return output


@pytest.fixture
def project(tmp_path, godot_command) -> Path:
    """A copy of the demo project with the addon, imported (class_name scripts need the import)."""
    path = tmp_path / "project"
    shutil.copytree(GODOT_PROJECT, path, ignore=shutil.ignore_patterns(".godot"))
    run_checked([*godot_command, "--headless", "--path", str(path), "--import"], timeout=180)
    return path


def start_probe(godot_command, project: Path, result: Path) -> subprocess.Popen:
    probe = subprocess.Popen(
        [*godot_command, "--headless", "--path", str(project), "-s", "res://tests/stream_probe.gd",
         "--", str(result), "30"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:
        ready, _, _ = select.select([probe.stdout], [], [], 1.0)
        line = probe.stdout.readline() if ready else ""
        if line.startswith("READY"):
            return probe
        if probe.poll() is not None:
            break
    probe.kill()
    pytest.fail(f"the Godot probe never became ready: {probe.communicate()[0]}")


def serve_and_listen(tmp_path: Path, godot_adapter: str) -> tuple[dict, dict[int, float]]:
    """Run wamt serve to Godot and to our own socket; our reassembled frames and their arrival times."""
    rig = tmp_path / "rig.toml"
    rig.write_text(RIG)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        sock.settimeout(0.2)
        serve = subprocess.Popen(
            [sys.executable, "-m", "wamt.cli", "serve", "--config", str(rig), "--duration", str(SERVE_S),
             "--rate", str(RATE_HZ), "--adapter", godot_adapter,
             "--adapter", f"udp-json:port={sock.getsockname()[1]}"],
            stderr=subprocess.PIPE, text=True,
        )
        docs, arrival = [], {}
        try:
            deadline = time.monotonic() + SERVE_S + 15
            while time.monotonic() < deadline and len(docs) < 5000:
                try:
                    doc = decode(sock.recv(2048))
                except TimeoutError:
                    if serve.poll() is not None:
                        break
                    continue
                docs.append(doc)
                arrival[doc["frame"]] = time.time()
        finally:
            if serve.poll() is None:
                serve.kill()
            stderr = serve.communicate(timeout=10)[1]
        assert serve.returncode == 0, stderr
    return reassemble(docs), arrival


def keep_last_states(frames: dict) -> dict[int, dict[int, dict]]:
    """Per sequence, per person: the last known position and rotation of every joint (None if never)."""
    states, people = {}, {}
    for (_, sequence), frame in sorted(frames.items(), key=lambda kv: kv[0][1]):
        people = {pid: people.get(pid, {"pos": [None] * 24, "rot": [None] * 24}) for pid in frame["people"]}
        for pid, arrays in frame["people"].items():
            pos, rot = as_array(arrays["position"], 3), as_array(arrays["rotation"], 4)
            for j in range(24):
                if arrays["confidence"][j] > 0 and not np.isnan(pos[j]).any():
                    people[pid]["pos"][j] = pos[j]
                if arrays["rotation_confidence"][j] > 0 and not np.isnan(rot[j]).any():
                    people[pid]["rot"][j] = rot[j] / np.linalg.norm(rot[j])
        states[sequence] = {pid: {k: list(v) for k, v in s.items()} for pid, s in people.items()}
    return states


def expected_bones(state: dict, table: dict[str, str], rests: dict[str, list]) -> dict[str, tuple]:
    """Rotation and position of every mapped bone in skeleton space, by forward kinematics."""
    rest_q = {b: np.array(v[:4]) for b, v in rests.items()}
    rest_p = {b: np.array(v[4:]) for b, v in rests.items()}
    result = {}
    for j in (3, 2, 1, 0, 4, 5, 6, 7, 10, 11, 12, 13, 16, 17, 18, 19, 20, 21, 22, 23):
        bone = table[JOINT_NAMES[j]]
        parent = table.get(JOINT_NAMES[PARENTS[j]]) if PARENTS[j] >= 0 else None
        tracked = state["rot"][j]
        if parent is None:
            rotation = rest_q[bone] if tracked is None else q.multiply(tracked, rest_q[bone])
            position = rest_p[bone] if state["pos"][j] is None else state["pos"][j]
        else:
            p_rot, p_pos = result[parent]
            to_parent = q.conjugate(rest_q[parent])
            local_rot = q.multiply(to_parent, rest_q[bone])
            local_pos = q.rotate(to_parent, rest_p[bone] - rest_p[parent])
            rotation = q.multiply(p_rot, local_rot) if tracked is None else q.multiply(tracked, rest_q[bone])
            position = p_pos + q.rotate(p_rot, local_pos)
        result[bone] = (rotation, position)
    return result


def angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    return math.degrees(2 * math.acos(min(1.0, abs(float(np.dot(a, b))))))


def run_probe(tmp_path, godot_command, project, fmt: str) -> tuple[dict, dict, dict[int, float]]:
    port = free_udp_port()
    (project / "override.cfg").write_text(f'[wamt]\nreceiver/format="{fmt}"\nreceiver/port={port}\n')
    result = tmp_path / "result.json"
    probe = start_probe(godot_command, project, result)
    try:
        frames, arrival = serve_and_listen(tmp_path, f"{fmt}:port={port}")
        output = probe.communicate(timeout=30)[0]
    finally:
        if probe.poll() is None:
            probe.kill()
            probe.communicate()
    assert probe.returncode == 0, output
    assert "ERROR" not in output, output
    return json.loads(result.read_text()), frames, arrival


@pytest.mark.peer
@pytest.mark.parametrize("fmt", ["udp-json", "osc"])
def test_godot_bones_follow_the_skeleton_that_was_sent(tmp_path, godot_command, project, fmt):
    result, frames, _ = run_probe(tmp_path, godot_command, project, fmt)
    states = keep_last_states(frames)
    # OSC carries float32, the JSON we compare with is rounded: 1 mm and 0.3 degrees cover both.
    records = [r for r in result["records"] if r["sequence"] in states]
    assert len(records) > RATE_HZ * SERVE_S, f"too few bone updates: {len(records)}"
    worst_deg, worst_m = 0.0, 0.0
    for record in records:
        state = states[record["sequence"]][record["id"]]
        expected = expected_bones(state, BONE_TABLES[record["set"]], result["rests"][record["set"]])
        for bone, (rotation, position) in expected.items():
            got = np.array(record["bones"][bone])
            worst_deg = max(worst_deg, angle_deg(got[:4], rotation))
            worst_m = max(worst_m, float(np.max(np.abs(got[4:] - position))))
        for name, got in record.get("stick", {}).items():
            sent = state["pos"][JOINT_NAMES.index(name)]
            worst_m = max(worst_m, float(np.max(np.abs(np.array(got) - sent))))
    assert worst_deg < 0.3 and worst_m < 0.002, (worst_deg, worst_m)


@pytest.mark.peer
def test_godot_adds_and_removes_an_avatar_per_person(tmp_path, godot_command, project):
    result, frames, arrival = run_probe(tmp_path, godot_command, project, "udp-json")
    sent_ids = {pid for frame in frames.values() for pid in frame["people"]}
    for set_name in BONE_TABLES:
        added = {e["added"] for e in result["events"] if e["set"] == set_name and "added" in e}
        removed = {e["removed"] for e in result["events"] if e["set"] == set_name and "removed" in e}
        assert added == sent_ids and removed == sent_ids
    last_seen = {pid: max(s for (_, s), f in frames.items() if pid in f["people"]) for pid in sent_ids}
    final = max(s for _, s in frames)
    left_early = [pid for pid, s in last_seen.items() if s < final - 5]
    assert left_early, f"the runner never left the sensors' range: {last_seen}"
    for event in result["events"]:
        if "removed" in event and event["removed"] in left_early:
            assert event["sequence"] == last_seen[event["removed"]] + 1
    # Latency: a datagram's arrival (our socket's clock) to the bone update in the engine.
    first: dict[int, dict] = {}
    for r in result["records"]:
        if r["set"] == "Mannequins" and r["sequence"] in arrival:
            if r["sequence"] not in first or r["applied_frame"] < first[r["sequence"]]["applied_frame"]:
                first[r["sequence"]] = r
    delays_ms = sorted(1000 * (r["applied_unix"] - arrival[s]) for s, r in first.items())
    frames_late = sorted(r["applied_frame"] - r["received_frame"] for r in first.values())
    print(f"godot latency over {len(first)} frames: median {delays_ms[len(delays_ms) // 2]:.1f} ms, "
          f"max {delays_ms[-1]:.1f} ms; engine frames from receive to bone update: max {frames_late[-1]}")
    assert frames_late[-1] == 0


def test_gdscript_passes_gdlint_and_gdparse():
    """gdtoolkit's gdlint and gdparse, run as modules of the interpreter that runs the tests."""
    scripts = sorted(map(str, GODOT_PROJECT.rglob("*.gd")))
    assert len(scripts) > 10
    for module in ("linter", "parser"):
        done = subprocess.run([sys.executable, "-m", f"gdtoolkit.{module}", *scripts],
                              capture_output=True, text=True, timeout=120)
        assert done.returncode == 0, done.stdout + done.stderr
