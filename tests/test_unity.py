"""The Unity package (unity/com.wamt.tracking): its engine-free protocol assembly compiled with
mono's mcs (C# 7.2) and its NUnit tests run by nunit-console on packets from the real adapters.

The MonoBehaviours (Runtime/Engine) need UnityEngine, which cannot be had here: they are not
compiled by these tests (see the package's Documentation~).
"""

from __future__ import annotations

import json
import os
import re
import socket
import struct
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from frames import make_frame, make_worst_case_frame
from wamt.adapters.osc import OscEncoder
from wamt.adapters.udp_json import encode_frame
from wamt.joints import N_JOINTS

PACKAGE = Path(__file__).resolve().parents[1] / "unity" / "com.wamt.tracking"


def write_packets(path: Path, datagrams: list[bytes]) -> None:
    path.write_bytes(b"".join(struct.pack(">i", len(d)) + d for d in datagrams))


def _number(value: float) -> str:
    # .NET's invariant culture spells not-a-number "NaN".
    return "NaN" if np.isnan(value) else f"{value:.9g}"


def write_expected(path: Path, frames) -> None:
    """One line per sequence, id and joint: confidences, then position and rotation in Unity axes."""
    lines = []
    for frame in frames:
        for u, user_id in enumerate(frame.user_ids.tolist()):
            for j in range(N_JOINTS):
                x, y, z = frame.positions[u, j]
                qx, qy, qz, qw = frame.rotations[u, j]
                values = (frame.position_confidence[u, j], frame.rotation_confidence[u, j],
                          x, y, -z, -qx, -qy, qz, qw)
                lines.append(f"{frame.sequence} {user_id} {j} " + " ".join(_number(v) for v in values))
    path.write_text("\n".join(lines) + "\n")


def capture_serve(seconds: float) -> tuple[list[bytes], list[bytes]]:
    """The datagrams a real `wamt serve` sends to a udp-json and an osc adapter at once."""
    socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(2)]
    try:
        for s in socks:
            s.bind(("127.0.0.1", 0))
            s.setblocking(False)
        json_port, osc_port = (s.getsockname()[1] for s in socks)
        serve = subprocess.Popen(
            [sys.executable, "-m", "wamt.cli", "serve", "--duration", str(seconds),
             "--adapter", f"udp-json:port={json_port}", "--adapter", f"osc:port={osc_port}"],
            stderr=subprocess.PIPE, text=True,
        )
        captured: list[list[bytes]] = [[], []]
        deadline = time.monotonic() + seconds + 15
        try:
            while time.monotonic() < deadline and serve.poll() is None:
                for s, into in zip(socks, captured):
                    while len(into) < 5000:
                        try:
                            into.append(s.recv(65536))
                        except BlockingIOError:
                            break
                time.sleep(0.01)
        finally:
            if serve.poll() is None:
                serve.kill()
            stderr = serve.communicate(timeout=10)[1]
        assert serve.returncode == 0, stderr
        return captured[0], captured[1]
    finally:
        for s in socks:
            s.close()


@pytest.fixture
def fixtures(tmp_path) -> Path:
    folder = tmp_path / "fixtures"
    folder.mkdir()
    frames = [make_frame(5, seed=1, sequence=10), make_worst_case_frame(2, sequence=11),
              make_frame(0, sequence=12), make_frame(3, seed=2, sequence=13)]
    json_packets = [d for f in frames for d in encode_frame(f)]
    assert len(json_packets) > len(frames) + 2, "the frames must need parts and joint ranges"
    # Reordered parts of one frame must reassemble too.
    first = encode_frame(frames[0])
    json_packets[: len(first)] = reversed(first)
    write_packets(folder / "frames.json.packets", json_packets)
    osc_frames = [f for f in frames if np.all(np.abs(np.nan_to_num(f.positions)) < 50)]
    write_packets(folder / "frames.osc.packets", [b for f in osc_frames for b in OscEncoder(2600).encode(f)])
    write_expected(folder / "expected.txt", frames)
    json_live, osc_live = capture_serve(1.5)
    write_packets(folder / "serve.json.packets", json_live)
    write_packets(folder / "serve.osc.packets", osc_live)
    return folder


@pytest.mark.peer
def test_protocol_assembly_passes_its_nunit_tests_on_real_adapter_packets(tmp_path, mono_tools, fixtures):
    protocol = tmp_path / "Wamt.Protocol.dll"
    tests = tmp_path / "Wamt.Protocol.Tests.dll"
    compile_runs = [
        [mono_tools["mcs"], "-langversion:7.2", "-warnaserror", "-target:library", f"-out:{protocol}",
         *map(str, sorted((PACKAGE / "Runtime" / "Protocol").glob("*.cs")))],
        [mono_tools["mcs"], "-langversion:7.2", "-warnaserror", "-target:library", f"-out:{tests}",
         f"-r:{protocol}", f"-r:{mono_tools['framework']}",
         *map(str, sorted((PACKAGE / "Tests" / "Protocol").glob("*.cs")))],
    ]
    for cmd in compile_runs:
        done = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
        assert done.returncode == 0, done.stdout + done.stderr
    # nunit-console loads the framework assembly next to the tests.
    (tmp_path / "nunit.framework.dll").write_bytes(Path(mono_tools["framework"]).read_bytes())
    done = subprocess.run(
        [mono_tools["nunit-console"], "-nologo", "-noshadow", f"-xml={tmp_path / 'result.xml'}", str(tests)],
        capture_output=True, text=True, timeout=120, cwd=tmp_path,
        env={**os.environ, "WAMT_FIXTURES": str(fixtures)},
    )
    report = done.stdout + done.stderr
    assert done.returncode == 0, report
    summary = re.search(r"Tests run: (\d+), Errors: (\d+), Failures: (\d+).*?Ignored: (\d+)", report, re.S)
    assert summary, report
    run, errors, failures, ignored = map(int, summary.groups())
    assert run >= 7 and errors == failures == ignored == 0, report


def unity_imported(path: Path) -> bool:
    """Unity imports every file and folder except hidden ones and those in folders ending in '~'."""
    parts = path.relative_to(PACKAGE).parts
    return not any(p.startswith(".") or p.endswith("~") for p in parts) and path.suffix != ".meta"


def test_every_imported_unity_file_has_a_meta_with_a_unique_guid():
    guids: dict[str, Path] = {}
    for path in sorted(PACKAGE.rglob("*")):
        if not unity_imported(path):
            continue
        meta = path.with_name(path.name + ".meta")
        assert meta.is_file(), f"{path.relative_to(PACKAGE)} has no .meta"
        match = re.search(r"^guid: ([0-9a-f]{32})$", meta.read_text(), re.M)
        assert match, f"{meta.name} has no 32-digit guid"
        assert match.group(1) not in guids, f"{meta.name} repeats the guid of {guids.get(match.group(1))}"
        guids[match.group(1)] = path
    for meta in PACKAGE.rglob("*.meta"):
        assert meta.with_suffix("").exists(), f"{meta.relative_to(PACKAGE)} describes nothing"
    assert len(guids) > 10


def test_package_manifest_names_the_protocol_and_samples():
    manifest = json.loads((PACKAGE / "package.json").read_text())
    assert manifest["name"] == "com.wamt.tracking"
    assert re.fullmatch(r"\d+\.\d+\.\d+", manifest["version"])
    assert all((PACKAGE / s["path"]).is_dir() for s in manifest["samples"])
    protocol = json.loads((PACKAGE / "Runtime" / "Protocol" / "Wamt.Protocol.asmdef").read_text())
    assert protocol["noEngineReferences"] is True
