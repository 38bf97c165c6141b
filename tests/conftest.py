"""Fixtures for the external things some tests need: real peers and real motion capture.

A missing one skips the test on a developer's machine and fails it on CI (CI=true), where
tests/run installs everything.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest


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
def motion_dir() -> Path:
    """The CMU motion capture folder (shared/data/motion beside the checkout)."""
    path = Path(__file__).resolve().parents[2] / "shared" / "data" / "motion"
    if not (path / "131_01.bvh").is_file():
        _missing(f"CMU motion data in {path.parent.parent.name}/data/motion")
    return path
