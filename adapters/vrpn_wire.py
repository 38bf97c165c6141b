"""VRPN's wire format (version 07.38): cookie, message framing, descriptions and report bodies.

Pure bytes in, bytes out; the server in ``vrpn.py`` does the I/O. All integers and doubles are
big-endian. Facts from VRPN's sources, as summarised in docs/vrpn.md.
"""

from __future__ import annotations

import math
import re
import struct
from dataclasses import dataclass

import numpy as np

from wamt.errors import AdapterError

__all__ = [
    "COOKIE", "COOKIE_SIZE", "check_cookie", "HEADER", "MAX_PAYLOAD", "MAX_NAME",
    "SENDER_DESCRIPTION", "TYPE_DESCRIPTION", "POS_QUAT", "PING", "PONG", "TEXT", "ANALOG",
    "VrpnProtocolError", "Message", "MessageReader", "message", "description", "pos_quat_reports",
    "analog_message", "parse_connect_request", "REPORT_DTYPE", "description_name",
]

#: What each side sends first: version, two spaces, log mode '0' (no logging), five NULs.
COOKIE = b"vrpn: ver. 07.38  0" + b"\x00" * 5
COOKIE_SIZE = len(COOKIE)
_COOKIE_MATCH = b"vrpn: ver. 07."
_LOG_MODE_AT = 18

#: length (24 + unpadded payload), tv_sec, tv_usec, sender id, type id, sequence number.
HEADER = struct.Struct(">IIIiiI")
#: Largest padded payload one TCP message may carry.
MAX_PAYLOAD = 64000
#: Longest sender or type name a peer accepts.
MAX_NAME = 95

SENDER_DESCRIPTION = -1
TYPE_DESCRIPTION = -2

POS_QUAT = "vrpn_Tracker Pos_Quat"
PING = "vrpn_Base ping_message"
PONG = "vrpn_Base pong_message"
TEXT = "vrpn_Base text_message"
ANALOG = "vrpn_Analog Channel"

#: One Pos_Quat message: 24-byte header, then int32 sensor, int32 padding, 3 + 4 doubles (64 bytes).
REPORT_DTYPE = np.dtype([
    ("length", ">u4"), ("sec", ">u4"), ("usec", ">u4"), ("sender", ">i4"), ("type", ">i4"), ("seq", ">u4"),
    ("sensor", ">i4"), ("pad", ">i4"), ("position", ">f8", (3,)), ("quaternion", ">f8", (4,)),
])
_REPORT_PAYLOAD = REPORT_DTYPE.itemsize - HEADER.size
_NAME_CHARS = re.compile(rb"[A-Za-z0-9.]+")
_LOWEST_PORT = 1024


class VrpnProtocolError(AdapterError):
    """A peer sent bytes that break the VRPN protocol; its connection is closed."""


@dataclass(frozen=True)
class Message:
    sender: int
    type: int
    payload: bytes


def check_cookie(cookie: bytes) -> None:
    """Accept any 07.xx peer with a log mode digit 0..3, as VRPN itself does."""
    if not cookie.startswith(_COOKIE_MATCH):
        raise VrpnProtocolError(f"not a VRPN 07.xx cookie: {cookie[:16]!r}")
    if cookie[_LOG_MODE_AT:_LOG_MODE_AT + 1] not in (b"0", b"1", b"2", b"3"):
        raise VrpnProtocolError(f"bad log mode in cookie {cookie!r}")


def _time_fields(timestamp: float) -> tuple[int, int]:
    sec = math.floor(timestamp)
    return sec & 0xFFFFFFFF, min(999_999, round((timestamp - sec) * 1e6))


def message(sender: int, type_id: int, payload: bytes, timestamp: float, seq: int = 0) -> bytes:
    """One framed message, its payload zero-padded to a multiple of 8 bytes."""
    padding = -len(payload) % 8
    if len(payload) + padding > MAX_PAYLOAD:
        raise AdapterError(f"vrpn: a {len(payload)}-byte payload exceeds {MAX_PAYLOAD} bytes")
    sec, usec = _time_fields(timestamp)
    head = HEADER.pack(HEADER.size + len(payload), sec, usec, sender, type_id, seq & 0xFFFFFFFF)
    return head + payload + b"\x00" * padding


def description(kind: int, defined_id: int, name: str, timestamp: float) -> bytes:
    """A sender (kind -1) or type (kind -2) description: uint32 length incl. NUL, name, NUL."""
    raw = name.encode("ascii")
    if len(raw) > MAX_NAME:
        raise AdapterError(f"vrpn: name {name!r} is longer than {MAX_NAME} characters")
    return message(defined_id, kind, struct.pack(">I", len(raw) + 1) + raw + b"\x00", timestamp)


def description_name(payload: bytes) -> str:
    """The name a description payload defines."""
    if len(payload) < 4:
        raise VrpnProtocolError("description shorter than its length field")
    (length,) = struct.unpack_from(">I", payload)
    if not 1 <= length <= MAX_NAME + 1 or len(payload) < 4 + length:
        raise VrpnProtocolError(f"description with a bad name length {length}")
    return payload[4:4 + length].rstrip(b"\x00").decode("ascii", "replace")


class MessageReader:
    """Cuts a TCP byte stream into messages; raises VrpnProtocolError on an impossible length."""

    def __init__(self) -> None:
        self._buffer = bytearray()

    def feed(self, data: bytes) -> list[Message]:
        self._buffer += data
        found: list[Message] = []
        while len(self._buffer) >= HEADER.size:
            length, _, _, sender, type_id, _ = HEADER.unpack_from(self._buffer)
            payload = length - HEADER.size
            if not 0 <= payload <= MAX_PAYLOAD:
                raise VrpnProtocolError(f"message length {length} outside 24..{HEADER.size + MAX_PAYLOAD}")
            total = HEADER.size + payload + (-payload % 8)
            if len(self._buffer) < total:
                break
            found.append(Message(sender, type_id, bytes(self._buffer[HEADER.size:HEADER.size + payload])))
            del self._buffer[:total]
        return found


def pos_quat_reports(
    sender: int, type_id: int, timestamp: float, seq: int,
    sensors: np.ndarray, positions_m: np.ndarray, quaternions: np.ndarray,
) -> bytes:
    """Pos_Quat messages (88 bytes each) for sensors (n,), positions (n, 3) and quaternions (n, 4) xyzw."""
    records = np.zeros(sensors.shape[0], dtype=REPORT_DTYPE)
    records["length"] = HEADER.size + _REPORT_PAYLOAD
    records["sec"], records["usec"] = _time_fields(timestamp)
    records["sender"] = sender
    records["type"] = type_id
    records["seq"] = seq & 0xFFFFFFFF
    records["sensor"] = sensors
    records["pad"] = sensors  # VRPN writes the sensor number again
    records["position"] = positions_m
    records["quaternion"] = quaternions
    return records.tobytes()


def analog_message(sender: int, type_id: int, timestamp: float, seq: int, channels: np.ndarray) -> bytes:
    """A vrpn_Analog Channel message: float64 channel count, then one float64 per channel."""
    values = np.concatenate(([float(channels.shape[0])], channels)).astype(">f8")
    return message(sender, type_id, values.tobytes(), timestamp, seq)


def parse_connect_request(datagram: bytes) -> tuple[str, int]:
    """The (host, TCP port) of a client's UDP 'please connect to me' request ("<ip> <port>\\0")."""
    fields = datagram.rstrip(b"\x00").split()
    if len(fields) != 2 or not _NAME_CHARS.fullmatch(fields[0]) or not fields[1].isdigit():
        raise VrpnProtocolError(f"not a connection request: {datagram[:64]!r}")
    port = int(fields[1])
    if not _LOWEST_PORT <= port <= 65535:
        raise VrpnProtocolError(f"connection request for port {port}, outside {_LOWEST_PORT}..65535")
    return fields[0].decode("ascii"), port
