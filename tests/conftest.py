"""Fixtures for the external things some tests need: real peers and real motion capture.

A missing one skips the test on a developer's machine and fails it on CI (CI=true), where
tests/run installs everything.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest


def pytest_sessionstart(session: pytest.Session) -> None:
    """Compile the merge's kernels before any test starts a service in a subprocess against a time limit:
    compiling takes seconds, loading numba's cache does not."""
    from wamt.warmup import warm_up

    warm_up()


def _missing(what: str) -> None:
    if os.environ.get("CI") == "true":
        pytest.fail(f"{what} is required when CI=true")
    pytest.skip(f"{what} is not available")


@pytest.fixture
def oscdump_path() -> str:
    """Path of liblo's oscdump, an OSC implementation independent of ours."""
    path = shutil.which("oscdump")
    if path is None:
        _missing("oscdump (liblo-tools)")
    return path


@pytest.fixture
def godot_command() -> list[str]:
    """Godot 4 as tests/setup/godot.sh installs it: a Debian forky root run through its own loader."""
    root = Path(os.environ.get("WAMT_GODOT_ROOT", Path.home() / ".cache" / "wamt" / "godot-forky"))
    libs = root / "usr" / "lib" / "x86_64-linux-gnu"
    if not (root / "usr" / "bin" / "godot").is_file():
        _missing(f"Godot 4 (tests/setup/godot.sh installs it into {root})")
    return [str(root / "usr" / "lib64" / "ld-linux-x86-64.so.2"), "--library-path",
            f"{libs}:{libs / 'pulseaudio'}", str(root / "usr" / "bin" / "godot")]


@pytest.fixture
def mono_tools() -> dict[str, str]:
    """Mono's C# compiler, NUnit's console runner and the NUnit 2.6 framework assembly."""
    tools = {name: shutil.which(name) for name in ("mcs", "nunit-console")}
    framework = Path("/usr/lib/cli/nunit.framework-2.6.3/nunit.framework.dll")
    if None in tools.values() or not framework.is_file():
        _missing("mono's mcs and nunit-console (tests/setup/mono.sh installs them)")
    return {**tools, "framework": str(framework)}


@pytest.fixture
def motion_dir() -> Path:
    """The CMU motion capture folder (shared/data/motion beside the checkout)."""
    path = Path(__file__).resolve().parents[2] / "shared" / "data" / "motion"
    if not (path / "131_01.bvh").is_file():
        _missing(f"CMU motion data in {path.parent.parent.name}/data/motion")
    return path


@pytest.fixture
def oscdump(oscdump_path: str):
    """oscdump listening on a free port of 127.0.0.1 (see tests/oscpeer.py)."""
    from oscpeer import OscDump

    dump = OscDump(oscdump_path)
    yield dump
    dump.close()
