"""Recordings: the file format, crash safety, and replay through a node."""

from __future__ import annotations

import asyncio
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from frames import make_frame
from wamt.calibration import Transform
from wamt.cli import main
from wamt.clock import VirtualClock, WallClock
from wamt.node import Node
from wamt.recording import RecordingError, RecordingHeader, RecordingWriter, read_header, read_records, scan
from wamt.runner import Runner
from wamt.sources.replay import Replay
from wamt.wire import HEADER_BYTES, USER_BYTES

HEADER = RecordingHeader("test", 30.0, {"a": Transform.identity(), "b": Transform.identity()})


def _write(path: Path, n: int, users: int = 2) -> list:
    frames = [make_frame(users, seed=k, timestamp=1000.0 + k / 30, sequence=k, cell="ab"[k % 2]) for k in range(n)]
    with RecordingWriter(path, HEADER) as writer:
        for k, frame in enumerate(frames):
            writer.write(frame, 1000.0 + k / 30)
    return frames


def test_recorded_frames_read_back_with_cells_times_and_values(tmp_path):
    path = tmp_path / "r.wamtrec"
    frames = _write(path, 20)
    records = list(read_records(path))
    assert [r.frame.cell for r in records] == [f.cell for f in frames]
    assert [r.received for r in records] == pytest.approx([1000.0 + k / 30 for k in range(20)])
    for record, frame in zip(records, frames):
        assert record.frame.sequence == frame.sequence
        np.testing.assert_array_equal(record.frame.user_ids, frame.user_ids)
        np.testing.assert_allclose(record.frame.positions, frame.positions, atol=1e-4)
    assert read_header(path).world_from_cell.keys() == {"a", "b"}


def test_a_record_costs_its_wire_message_plus_sixteen_bytes(tmp_path):
    path = tmp_path / "r.wamtrec"
    with RecordingWriter(path, HEADER) as writer:
        size = writer.write(make_frame(1, cell="a"), 1.0)
        empty = writer.write(make_frame(0, cell="a"), 2.0)
    assert size == 16 + HEADER_BYTES + 1 + USER_BYTES
    assert empty == 16 + HEADER_BYTES + 1


def test_a_torn_last_record_is_ignored_and_damage_before_it_is_reported(tmp_path):
    path = tmp_path / "r.wamtrec"
    _write(path, 5)
    whole = path.read_bytes()
    path.write_bytes(whole[:-7])
    assert len(list(read_records(path))) == 4
    assert scan(path).records == 4
    damaged = bytearray(whole)
    damaged[len(whole) // 2] ^= 0xFF
    path.write_bytes(bytes(damaged))
    with pytest.raises(RecordingError, match="checksum"):
        list(read_records(path))


def test_a_file_that_is_not_a_recording_is_refused(tmp_path):
    path = tmp_path / "x.wamtrec"
    path.write_bytes(b"hello, world")
    with pytest.raises(RecordingError, match="not a wamt recording"):
        read_header(path)


def test_recording_survives_kill_9_up_to_the_last_complete_frame(tmp_path):
    path = tmp_path / "live.wamtrec"
    proc = subprocess.Popen([sys.executable, "-m", "wamt.cli", "record", str(path)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline and (not path.exists() or path.stat().st_size < 20_000):
            time.sleep(0.05)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
    assert proc.returncode == -signal.SIGKILL
    records = list(read_records(path))
    assert len(records) >= 10
    assert {r.frame.cell for r in records} == {"left", "center", "right"}
    assert np.all(np.diff([r.received for r in records]) >= 0)


def _merged(path: Path, clock, rig_rate: float) -> tuple[list, Replay]:
    replay = Replay(path, clock.now())
    merged: list = []
    runner = Runner(Node("root", replay.header.world_from_cell, rig_rate), replay.cells(), [merged.append], clock)
    asyncio.run(runner.run(replay.span.duration_s + 2 / rig_rate))
    return merged, replay


def test_fast_replay_fuses_every_recorded_frame_again(tmp_path):
    path = tmp_path / "sim.wamtrec"
    assert main(["record", str(path), "--duration", "3", "--fast"]) == 0
    started = time.perf_counter()
    merged, replay = _merged(path, VirtualClock(), 30.0)
    assert time.perf_counter() - started < 3.0
    assert replay.finished and replay.skipped == 0
    assert 85 <= len(merged) <= 95
    assert sum(f.n_users for f in merged) > 60


def test_replay_in_recorded_time_takes_the_recorded_time(tmp_path):
    path = tmp_path / "sim.wamtrec"
    assert main(["record", str(path), "--duration", "0.6", "--fast"]) == 0
    started = time.monotonic()
    merged, replay = _merged(path, WallClock(), 30.0)
    elapsed = time.monotonic() - started
    assert replay.finished
    assert 0.55 <= elapsed < 2.0
    assert merged and abs(merged[-1].timestamp - time.time()) < 1.0


def test_replay_verb_runs_a_recording_through_adapters(tmp_path):
    path = tmp_path / "sim.wamtrec"
    assert main(["record", str(path), "--duration", "1", "--fast"]) == 0
    assert main(["replay", str(path), "--fast", "--adapter", "udp-json:port=9"]) == 0
    assert main(["replay", str(tmp_path / "missing.wamtrec")]) == 2
