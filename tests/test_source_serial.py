"""The serial cell, driven through a real pseudo-terminal pair: good lines, garbage, and unplugging."""

from __future__ import annotations

import os
import time

import numpy as np
import pytest

from wamt.errors import FrameError
from wamt.sources.serial import SerialCell, checksum, parse_line

pytest.importorskip("serial", reason="pyserial (pip install 'wamt[serial]')")


def sentence(body: str) -> bytes:
    return b"$" + body.encode() + b"*%02X\r\n" % checksum(body.encode())


class Device:
    """A pty whose slave is reached through a stable symlink, like /dev/serial/by-id paths."""

    def __init__(self, link) -> None:
        self.link = link
        self.plug()

    def plug(self) -> None:
        self.master, self.slave = os.openpty()
        if self.link.is_symlink():
            self.link.unlink()
        self.link.symlink_to(os.ttyname(self.slave))

    def unplug(self) -> None:
        os.close(self.master)
        os.close(self.slave)
        self.link.unlink()

    def send(self, data: bytes) -> None:
        os.write(self.master, data)


def _poll(cell: SerialCell, seconds: float = 2.0) -> list:
    frames, t0 = [], time.monotonic()
    while time.monotonic() - t0 < seconds:
        frame = cell.read(time.time())
        if frame is not None:
            frames.append(frame)
            return frames
        time.sleep(0.01)
    return frames


@pytest.fixture
def device(tmp_path):
    dev = Device(tmp_path / "ttyWAMT")
    yield dev
    for fd in (dev.master, dev.slave):
        try:
            os.close(fd)
        except OSError:
            pass


FRAME = [sentence("P,7,3,0,100,1700,2500,1,3,120,1000,2400,0.5"), sentence("Q,7,3,3,0,0,0,1,1"),
         sentence("F,7,1")]


def test_a_frame_of_positions_and_orientations_arrives_in_metres(device):
    cell = SerialCell("suit", str(device.link))
    try:
        assert cell.read(time.time()) is None
        device.send(b"".join(FRAME))
        (frame,) = _poll(cell)
    finally:
        cell.close()
    assert frame.cell == "suit" and frame.sequence == 7 and frame.user_ids.tolist() == [3]
    np.testing.assert_allclose(frame.positions[0, 0], [0.1, 1.7, 2.5])
    assert frame.position_confidence[0, 3] == 0.5 and frame.rotation_confidence[0, 3] == 1.0
    assert frame.position_confidence[0, 1] == 0 and np.isnan(frame.positions[0, 1]).all()


def test_garbage_bad_checksums_and_partial_lines_are_counted_and_survived(device):
    cell = SerialCell("suit", str(device.link))
    bad_sum = FRAME[0][:-4] + b"00\r\n"
    try:
        assert cell.read(time.time()) is None  # opens the port, which puts the pty in raw mode
        device.send(b"\x00\xffnoise\n" + bad_sum + b"$P,1,2*\n" + b"x" * 3000 + b"\n" + FRAME[0][:20])
        assert _poll(cell, 0.3) == []
        device.send(b"\n" + b"".join(FRAME))
        (frame,) = _poll(cell)
    finally:
        cell.close()
    assert frame.sequence == 7
    assert cell.drops.counts["checksum"] == 1
    assert cell.drops.counts["too_long"] == 1
    assert cell.drops.counts["malformed"] >= 2


def test_an_empty_frame_means_nobody_and_a_wrong_user_count_is_dropped(device):
    cell = SerialCell("suit", str(device.link))
    try:
        assert cell.read(time.time()) is None
        device.send(sentence("F,1,0"))
        (empty,) = _poll(cell)
        device.send(FRAME[0] + sentence("F,7,2") + sentence("F,8,0"))
        (after,) = _poll(cell)
    finally:
        cell.close()
    assert empty.is_empty and after.sequence == 8
    assert cell.drops.counts["invalid"] == 1


def test_unplugging_is_survived_and_the_port_reopened_with_back_off(device):
    cell = SerialCell("suit", str(device.link))
    try:
        assert cell.read(time.time()) is None and cell.connected
        device.unplug()
        for _ in range(50):  # one second: the first retry comes after 0.25 s, then after 0.5 s more
            cell.read(time.time())
            time.sleep(0.02)
        assert not cell.connected and cell.drops.counts["unplugged"] >= 2
        device.plug()
        deadline = time.monotonic() + 5
        while not cell.connected and time.monotonic() < deadline:
            cell.read(time.time())
            time.sleep(0.02)
        assert cell.connected and cell.reopens == 2
        device.send(b"".join(FRAME))
        (frame,) = _poll(cell)
    finally:
        cell.close()
    assert frame.sequence == 7


@pytest.mark.parametrize(
    "line", [b"P,1,1,0,1,2,3,1*00", b"$P,1,1,99,1,2,3,1*", b"$Z,1*5B", b"$P,1,1,0,a,2,3,1*26"]
)
def test_malformed_lines_are_refused(line):
    with pytest.raises(FrameError):
        parse_line(line)
