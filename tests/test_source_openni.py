"""The OpenNI 2 part of the sensor cell, for real, against OpenNI 2's built-in Dummy device."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from wamt.sources.openni import openni_directories

SCRIPT = textwrap.dedent("""
    import json, os, sys
    from wamt.errors import SourceError
    from wamt.sources.openni import NiteCell, OpenNIDevice
    device = OpenNIDevice(sys.argv[1] or None, [sys.argv[2]]).open()
    report = {"uri": device.uri_opened, "frames": device.depth_frames(3)}
    try:
        NiteCell("kinect", device, nite_directories=[sys.argv[3]]).open()
    except SourceError as err:
        report["nite"] = str(err)
    try:
        OpenNIDevice("no-such-device", [sys.argv[2]]).open()
    except SourceError as err:
        report["missing"] = str(err)
    device.close()
    print(json.dumps(report), flush=True)
    # OpenNI 2's own shutdown (run at exit) sometimes crashes; what is tested has been reported.
    os._exit(0)
""")


@pytest.fixture
def dummy_only(tmp_path) -> Path:
    """libOpenNI2 with only its Dummy driver: the USB driver crashes at process exit without hardware."""
    pytest.importorskip("openni", reason="the openni package (pip install 'wamt[openni]')")
    dirs = openni_directories()
    if not dirs:
        from conftest import _missing
        _missing("libOpenNI2.so (apt-get install libopenni2-dev)")
    lib = Path(dirs[0])
    (tmp_path / "OpenNI2" / "Drivers").mkdir(parents=True)
    (tmp_path / "libOpenNI2.so").symlink_to((lib / "libOpenNI2.so").resolve())
    (tmp_path / "OpenNI2" / "Drivers" / "libDummyDevice.so.0").symlink_to(
        (lib / "OpenNI2" / "Drivers" / "libDummyDevice.so.0").resolve())
    return tmp_path


def _process(uri: str, lib: Path, tmp_path: Path) -> subprocess.CompletedProcess:
    # A separate process: OpenNI 2 keeps global state and its native code may crash at shutdown.
    return subprocess.run([sys.executable, "-c", SCRIPT, uri, str(lib), str(tmp_path / "no-nite")],
                          capture_output=True, text=True, timeout=60, env={**os.environ, "PYTHONUNBUFFERED": "1"})


def _run(uri: str, lib: Path, tmp_path: Path) -> dict:
    proc = _process(uri, lib, tmp_path)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_the_dummy_device_opens_by_uri_and_streams_depth(dummy_only, tmp_path):
    report = _run("Dummy", dummy_only, tmp_path)
    assert report["uri"] == "Dummy"
    indices = [f[0] for f in report["frames"]]
    assert indices == sorted(indices) and len(set(indices)) == 3
    assert all(f[1] > 0 and f[2] > 0 for f in report["frames"])


def test_without_a_uri_and_without_hardware_the_error_says_no_device_is_plugged_in(dummy_only, tmp_path):
    # The Dummy device opens by its URI only; it is not listed among the devices found.
    proc = _process("", dummy_only, tmp_path)
    assert proc.returncode == 1
    assert "cannot open any device" in proc.stderr and "plugged in" in proc.stderr


def test_missing_nite_and_missing_devices_name_what_to_install(dummy_only, tmp_path):
    report = _run("Dummy", dummy_only, tmp_path)
    assert "libNiTE2.so" in report["nite"] and "NITE2_REDIST64" in report["nite"]
    assert "no-such-device" in report["missing"] and "plugged in" in report["missing"]
