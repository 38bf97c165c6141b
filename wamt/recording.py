"""Recordings: every cell frame a node received, in an append-only file that survives a crash.

Layout (little-endian; docs/sources.md has the full description):

- file header: ``WAMTREC\\0`` (8 bytes), uint16 format version, uint32 length L, L bytes of UTF-8 JSON
  (rig name, rate, cells and their calibration), uint32 CRC-32 of the JSON.
- then one record per cell frame: uint32 length N, float64 receive time (Unix s), N bytes of one
  :mod:`wamt.wire` message (which carries the cell name, frame time and sequence), uint32 CRC-32
  of the time and the message.

Each record is written with one ``write`` and flushed, so after ``kill -9`` the file ends with
complete records and at most one partial one, which the reader recognises and ignores.
"""

from __future__ import annotations

import json
import struct
import zlib
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

import numpy as np

from .calibration import Transform
from .errors import FrameError, WamtError
from .pose import Frame
from .wire import decode_frame, encode_frame

__all__ = [
    "MAGIC", "FORMAT_VERSION", "MAX_RECORD_BYTES", "RecordingError", "RecordingHeader", "Record",
    "RecordingWriter", "Span", "read_header", "read_records", "scan",
]

MAGIC = b"WAMTREC\x00"
FORMAT_VERSION = 1
#: Larger records are refused on reading: a wire message holds at most 64 users (about 32 kB).
MAX_RECORD_BYTES = 1 << 20
MAX_HEADER_BYTES = 1 << 20

_START = struct.Struct("<8sHI")
_LENGTH = struct.Struct("<I")
_TIME = struct.Struct("<d")
_CRC = struct.Struct("<I")


class RecordingError(WamtError):
    """A recording cannot be read or written; the message names the file and the problem."""


@dataclass(frozen=True)
class RecordingHeader:
    """What a recording says about itself: the rig, its rate and where each cell is."""

    rig: str
    rate_hz: float
    world_from_cell: Mapping[str, Transform]

    def to_json(self) -> bytes:
        cells = [
            {"name": name, "rotation": t.rotation.tolist(), "translation": t.translation.tolist()}
            for name, t in self.world_from_cell.items()
        ]
        doc = {"format": "wamt-recording", "rig": self.rig, "rate_hz": self.rate_hz, "cells": cells}
        return json.dumps(doc, separators=(",", ":")).encode("utf-8")

    @classmethod
    def from_json(cls, raw: bytes, source: str) -> RecordingHeader:
        try:
            doc = json.loads(raw.decode("utf-8"))
            cells = {c["name"]: Transform(np.array(c["rotation"]), np.array(c["translation"]))
                     for c in doc["cells"]}
            return cls(str(doc["rig"]), float(doc["rate_hz"]), cells)
        except (ValueError, KeyError, TypeError) as err:
            raise RecordingError(f"{source}: damaged recording header ({err})") from err


@dataclass(frozen=True)
class Record:
    """One recorded cell frame and when the node received it (Unix s)."""

    received: float
    frame: Frame


class RecordingWriter:
    """Appends cell frames to a new recording; use as a tap: ``writer.write(frame, now)``."""

    def __init__(self, path: Path, header: RecordingHeader) -> None:
        self.path = Path(path)
        self.frames = 0
        self.bytes = 0
        try:
            self._file: BinaryIO = open(self.path, "xb")  # noqa: SIM115 (closed by close())
        except OSError as err:
            raise RecordingError(f"{self.path}: cannot create recording: {err.strerror or err}") from err
        meta = header.to_json()
        self._append(_START.pack(MAGIC, FORMAT_VERSION, len(meta)) + meta + _CRC.pack(zlib.crc32(meta)))

    def write(self, frame: Frame, received: float) -> int:
        """Append one frame; returns the bytes written."""
        body = _TIME.pack(received) + encode_frame(frame)
        record = _LENGTH.pack(len(body) - _TIME.size) + body + _CRC.pack(zlib.crc32(body))
        self._append(record)
        self.frames += 1
        return len(record)

    def close(self) -> None:
        self._file.close()

    def _append(self, data: bytes) -> None:
        try:
            self._file.write(data)
            self._file.flush()
        except OSError as err:
            raise RecordingError(f"{self.path}: cannot write: {err.strerror or err}") from err
        self.bytes += len(data)

    def __enter__(self) -> RecordingWriter:
        return self

    def __exit__(self, *_: object) -> None:
        self.close()


def _open(path: Path) -> BinaryIO:
    try:
        return open(path, "rb")  # noqa: SIM115 (the callers close it)
    except OSError as err:
        raise RecordingError(f"{path}: cannot open recording: {err.strerror or err}") from err


def _read_header(f: BinaryIO, source: str) -> RecordingHeader:
    start = f.read(_START.size)
    if len(start) < _START.size or start[:8] != MAGIC:
        raise RecordingError(f"{source}: not a wamt recording (expected the magic {MAGIC!r})")
    _, version, length = _START.unpack(start)
    if version != FORMAT_VERSION:
        raise RecordingError(f"{source}: recording format {version}; this wamt reads {FORMAT_VERSION}")
    if length > MAX_HEADER_BYTES:
        raise RecordingError(f"{source}: header of {length} bytes exceeds {MAX_HEADER_BYTES}")
    meta, crc = f.read(length), f.read(_CRC.size)
    if len(crc) < _CRC.size or _CRC.unpack(crc)[0] != zlib.crc32(meta):
        raise RecordingError(f"{source}: recording header is truncated or damaged")
    return RecordingHeader.from_json(meta, source)


def read_header(path: Path) -> RecordingHeader:
    """The header of the recording at ``path``."""
    with _open(Path(path)) as f:
        return _read_header(f, str(path))


def read_records(path: Path, progress: Callable[[int], None] | None = None) -> Iterator[Record]:
    """Every complete record in file order; stops quietly at a truncated last record (a crash).

    ``progress`` is called with the bytes consumed by each record. A damaged record before the
    end raises RecordingError naming its offset.
    """
    with _open(Path(path)) as f:
        _read_header(f, str(path))
        while True:
            offset = f.tell()
            head = f.read(_LENGTH.size + _TIME.size)
            if len(head) < _LENGTH.size + _TIME.size:
                return
            (length,) = _LENGTH.unpack_from(head)
            if length > MAX_RECORD_BYTES:
                raise RecordingError(f"{path}: record at byte {offset} claims {length} bytes; file damaged")
            rest = f.read(length + _CRC.size)
            if len(rest) < length + _CRC.size:
                return
            body = head[_LENGTH.size:] + rest[:length]
            if _CRC.unpack_from(rest, length)[0] != zlib.crc32(body):
                if not f.read(1):
                    return
                raise RecordingError(f"{path}: record at byte {offset} fails its checksum; file damaged")
            yield _record(body, path, offset)
            if progress is not None:
                progress(f.tell() - offset)


@dataclass(frozen=True)
class Span:
    """Receive times of the first and last complete record (Unix s), the record count and file size."""

    first: float
    last: float
    records: int
    bytes: int

    @property
    def duration_s(self) -> float:
        return self.last - self.first if self.records else 0.0


def scan(path: Path) -> Span:
    """The span of a recording, reading only record heads (no decoding, no checksums)."""
    first = last = 0.0
    count = 0
    with _open(Path(path)) as f:
        _read_header(f, str(path))
        size = Path(path).stat().st_size
        while True:
            head = f.read(_LENGTH.size + _TIME.size)
            if len(head) < _LENGTH.size + _TIME.size:
                break
            (length,) = _LENGTH.unpack_from(head)
            if f.tell() + length + _CRC.size > size:
                break
            f.seek(length + _CRC.size, 1)
            last = _TIME.unpack_from(head, _LENGTH.size)[0]
            first = last if count == 0 else first
            count += 1
    return Span(first, last, count, size)


def _record(body: bytes, path: Path, offset: int) -> Record:
    try:
        return Record(_TIME.unpack_from(body)[0], decode_frame(body[_TIME.size:]))
    except FrameError as err:
        raise RecordingError(f"{path}: record at byte {offset}: {err}") from err
