"""A cell read from a serial device (a microcontroller's sensors, an inertial suit) line by line.

Line format (docs/sources.md): ``$BODY*HH`` then ``\\n`` (a ``\\r`` before it is allowed), where HH is
the XOR of the bytes of BODY in two hex digits, as in NMEA 0183. BODY is comma-separated:

- ``P,<frame>,<user>,<joint>,<x>,<y>,<z>,<conf>[,<joint>,...]``: joint positions in millimetres;
- ``Q,<frame>,<user>,<joint>,<qx>,<qy>,<qz>,<qw>,<conf>[,<joint>,...]``: joint orientations;
- ``F,<frame>,<users>``: frame ``frame`` is complete and had ``users`` users (0: nobody seen).

Joints are canonical indices 0..23. Garbage, bad checksums, malformed and over-long lines are
dropped and counted; an unplugged device is closed and reopened with exponential back-off.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import FrameError, SourceError
from ..joints import N_JOINTS
from ..pose import Frame
from .drops import Drops

__all__ = ["SerialCell", "parse_line", "checksum", "MAX_LINE_BYTES", "Sample"]

log = logging.getLogger("wamt.sources")

MAX_LINE_BYTES = 1024
#: Bytes taken from the port per read, so one read cannot stall the loop.
MAX_READ_BYTES = 65536
BACKOFF_FIRST_S = 0.25
BACKOFF_MAX_S = 8.0
_GROUP = {"P": 5, "Q": 6}


def checksum(body: bytes) -> int:
    """XOR of every byte of the line body."""
    return int(np.bitwise_xor.reduce(np.frombuffer(body, dtype=np.uint8), initial=0))


@dataclass(frozen=True)
class Sample:
    """One parsed line: kind P, Q or F; for P/Q the joints (k,) and values (k, 4 or 5)."""

    kind: str
    frame: int
    user: int
    joints: np.ndarray
    values: np.ndarray


def parse_line(line: bytes) -> Sample:
    """One line without its newline -> a Sample; FrameError names what is wrong."""
    text = line.rstrip(b"\r")
    if not text.startswith(b"$") or text[-3:-2] != b"*":
        raise FrameError("expected $BODY*HH")
    body = text[1:-3]
    try:
        expected = int(text[-2:], 16)
    except ValueError:
        raise FrameError(f"checksum {text[-2:]!r} is not two hex digits") from None
    if checksum(body) != expected:
        raise FrameError(f"checksum {expected:02X} does not match the line's {checksum(body):02X}")
    fields = body.decode("ascii", "replace").split(",")
    kind = fields[0]
    try:
        if kind == "F" and len(fields) == 3:
            return Sample("F", int(fields[1]), int(fields[2]), np.zeros(0, np.intp), np.zeros((0, 0)))
        width = _GROUP.get(kind)
        if width is None or len(fields) < 3 + width or (len(fields) - 3) % width:
            raise FrameError(f"sentence {kind!r} with {len(fields)} fields is not a P, Q or F line")
        groups = np.array(fields[3:], dtype=np.float64).reshape(-1, width)
    except ValueError as err:
        raise FrameError(f"a field is not a number ({err})") from None
    joints = groups[:, 0]
    if not np.all((joints == np.round(joints)) & (joints >= 0) & (joints < N_JOINTS)):
        raise FrameError(f"joint indices must be integers 0..{N_JOINTS - 1}")
    return Sample(kind, int(fields[1]), int(fields[2]), joints.astype(np.intp), groups[:, 1:])


@dataclass
class _FrameBuilder:
    """Samples of the frame being received, per user."""

    frame: int
    users: dict[int, list[np.ndarray]] = field(default_factory=dict)

    def add(self, s: Sample) -> None:
        arrays = self.users.setdefault(s.user, [
            np.full((N_JOINTS, 3), np.nan), np.full((N_JOINTS, 4), np.nan), np.zeros(N_JOINTS), np.zeros(N_JOINTS),
        ])
        if s.kind == "P":
            arrays[0][s.joints] = s.values[:, :3] / 1000.0
            arrays[2][s.joints] = s.values[:, 3]
        else:
            arrays[1][s.joints] = s.values[:, :4]
            arrays[3][s.joints] = s.values[:, 4]

    def frame_of(self, cell: str, now: float, users: int) -> Frame:
        if users != len(self.users):
            raise FrameError(f"frame {self.frame} announced {users} users but {len(self.users)} arrived")
        if not self.users:
            return Frame.empty(cell, now, self.frame)
        stacked = [np.stack([u[i] for u in self.users.values()]) for i in range(4)]
        return Frame.from_arrays(cell, now, self.frame, np.array(list(self.users), dtype=np.int64), *stacked)


def _open_port(port: str, baudrate: int) -> Any:
    try:
        import serial
    except ImportError as err:
        raise SourceError(
            "the serial cell needs pyserial, which is not installed: pip install 'wamt[serial]'"
        ) from err
    try:
        return serial.Serial(port, baudrate, timeout=0)
    except (serial.SerialException, OSError) as err:
        raise SourceError(f"cannot open serial port {port}: {err}") from err


@dataclass
class SerialCell:
    """A polled cell reading the line format above from ``port``; frames are stamped on arrival."""

    name: str
    port: str
    baudrate: int = 115200
    rate_hz: float = 30.0
    drops: Drops = field(init=False)
    reopens: int = 0

    def __post_init__(self) -> None:
        self.drops = Drops(f"serial cell {self.name}")
        self._serial = None
        self._buffer = b""
        self._building: _FrameBuilder | None = None
        self._backoff_s = BACKOFF_FIRST_S
        self._retry_at = -math.inf

    @property
    def connected(self) -> bool:
        return self._serial is not None

    def read(self, now: float) -> Frame | None:
        """The newest frame completed since the last read, or None."""
        if self._serial is None and not self._reopen(now):
            return None
        try:
            data = self._serial.read(MAX_READ_BYTES)
        except Exception as err:  # pyserial raises SerialException, OSError or TypeError on unplug
            self._unplugged(now, err)
            return None
        return self._consume(data, now)

    def close(self) -> None:
        if self._serial is not None:
            self._serial.close()
            self._serial = None

    def _reopen(self, now: float) -> bool:
        if now < self._retry_at:
            return False
        try:
            self._serial = _open_port(self.port, self.baudrate)
        except SourceError as err:
            self._retry_at = now + self._backoff_s
            self._backoff_s = min(self._backoff_s * 2, BACKOFF_MAX_S)
            self.drops.count("unplugged", f"{err}; next try in {self._retry_at - now:.2f} s")
            return False
        if self.reopens or self.drops.counts["unplugged"]:
            log.info("serial cell %s: %s open again", self.name, self.port)
        self.reopens += 1
        self._backoff_s = BACKOFF_FIRST_S
        self._buffer, self._building = b"", None
        return True

    def _unplugged(self, now: float, err: Exception) -> None:
        log.error("serial cell %s: %s went away (%s); reopening with back-off", self.name, self.port, err)
        self.drops.count("unplugged", str(err))
        try:
            self._serial.close()
        except Exception:  # closing a vanished device may fail too; it is gone either way
            log.debug("closing %s failed", self.port, exc_info=True)
        self._serial = None
        self._retry_at = now + self._backoff_s

    def _consume(self, data: bytes, now: float) -> Frame | None:
        lines = (self._buffer + data).split(b"\n")
        self._buffer = lines.pop()
        if len(self._buffer) > MAX_LINE_BYTES:
            self.drops.count("too_long", f"a line of more than {MAX_LINE_BYTES} bytes")
            self._buffer = b""
        newest = None
        for line in lines:
            frame = self._line(line, now)
            if frame is not None:
                if newest is not None:
                    self.drops.count("superseded", "more than one frame arrived between two reads")
                newest = frame
        return newest

    def _line(self, line: bytes, now: float) -> Frame | None:
        if len(line) > MAX_LINE_BYTES:
            self.drops.count("too_long", f"a line of {len(line)} bytes")
            return None
        if not line.strip():
            return None
        try:
            sample = parse_line(line)
        except FrameError as err:
            self.drops.count("checksum" if "checksum" in str(err) else "malformed", str(err))
            return None
        building = self._building
        if building is not None and building.frame != sample.frame:
            self.drops.count("incomplete", f"frame {building.frame} ended without its F line")
            building = None
        if sample.kind != "F":
            self._building = building or _FrameBuilder(sample.frame)
            self._building.add(sample)
            return None
        self._building = None
        try:
            return (building or _FrameBuilder(sample.frame)).frame_of(self.name, now, sample.user)
        except FrameError as err:
            self.drops.count("invalid", str(err))
            return None
