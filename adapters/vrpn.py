"""A VRPN tracker server: every global person as one ``vrpn_Tracker`` device with 24 sensors.

Runs on the node's event loop: ``open()`` binds TCP and UDP on one port and serves both ways of
connecting (a UDP request answered by connecting back over TCP, and ``tcp://`` clients), any
number of clients up to ``max_clients``. Each new connection gets the cookie and the descriptions
of every device and type before its first report; pings are answered with pongs; whatever a
client sends is read and dropped. Specified in docs/vrpn.md.
"""

from __future__ import annotations

import asyncio
import logging
import socket
import time
from typing import ClassVar

import numpy as np

from wamt.adapter import Option
from wamt.errors import AdapterError
from wamt.joints import N_JOINTS
from wamt.pose import Frame
from wamt.quaternion import IDENTITY

from . import vrpn_wire as wire
from ._listen import bind_socket
from .axes import axes_named

__all__ = ["VrpnAdapter", "DEFAULT_PORT", "TYPES"]

log = logging.getLogger(__name__)

DEFAULT_PORT = 3883
#: Our type ids, the same on every connection.
TYPES = (wire.POS_QUAT, wire.PING, wire.PONG, wire.TEXT, wire.ANALOG)
_POS_QUAT, _PING, _PONG, _TEXT, _ANALOG = range(len(TYPES))
#: A client whose unsent bytes exceed this misses frames until it catches up.
MAX_BACKLOG_BYTES = 512 * 1024
CONNECT_TIMEOUT_S = 5.0
WARN_INTERVAL_S = 5.0
_SENSORS = np.arange(N_JOINTS)


class _Warnings:
    """Counts one kind of trouble and logs it at most every WARN_INTERVAL_S."""

    def __init__(self, what: str) -> None:
        self.what = what
        self.count = 0
        self._last = float("-inf")

    def note(self, detail: str) -> None:
        self.count += 1
        now = time.monotonic()
        if now - self._last >= WARN_INTERVAL_S:
            log.warning("vrpn: %s: %s (%d so far)", self.what, detail, self.count)
            self._last = now


class _Connection(asyncio.Protocol):
    """One client: sends the greeting, reads its messages, answers pings, drops the rest."""

    def __init__(self, server: VrpnAdapter, endpoint: tuple[str, int] | None = None) -> None:
        self._server = server
        self.endpoint = endpoint
        self.transport: asyncio.Transport | None = None
        self._cookie = b""
        self._reader = wire.MessageReader()
        self._senders: dict[int, str] = {}
        self._types: dict[int, str] = {}

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        assert isinstance(transport, asyncio.Transport)
        self.transport = transport
        if not self._server.accept(self):
            transport.abort()
            return
        transport.write(wire.COOKIE + self._server.greeting)

    def connection_lost(self, exc: Exception | None) -> None:
        self._server.forget(self)

    def data_received(self, data: bytes) -> None:
        try:
            if len(self._cookie) < wire.COOKIE_SIZE:
                need = wire.COOKIE_SIZE - len(self._cookie)
                self._cookie += data[:need]
                data = data[need:]
                if len(self._cookie) < wire.COOKIE_SIZE:
                    return
                wire.check_cookie(self._cookie)
            for msg in self._reader.feed(data):
                self._handle(msg)
        except wire.VrpnProtocolError as err:
            self._server.protocol_errors.note(f"closing connection from {self._peer()}: {err}")
            if self.transport is not None:
                self.transport.abort()

    def _handle(self, msg: wire.Message) -> None:
        if msg.type == wire.SENDER_DESCRIPTION:
            self._senders[msg.sender] = wire.description_name(msg.payload)
        elif msg.type == wire.TYPE_DESCRIPTION:
            self._types[msg.sender] = wire.description_name(msg.payload)
        elif self._types.get(msg.type) == wire.PING:
            sender = self._server.sender_ids.get(self._senders.get(msg.sender, ""))
            if sender is not None:
                self.write(wire.message(sender, _PONG, b"", time.time()))

    def write(self, data: bytes) -> bool:
        """Queue bytes unless the client is gone or too far behind; never blocks."""
        transport = self.transport
        if transport is None or transport.is_closing():
            return False
        if transport.get_write_buffer_size() > MAX_BACKLOG_BYTES:
            return False
        transport.write(data)
        return True

    def _peer(self) -> str:
        peer = self.transport.get_extra_info("peername") if self.transport else None
        return f"{peer[0]}:{peer[1]}" if peer else "?"


class _ConnectRequests(asyncio.DatagramProtocol):
    """The UDP side: each valid '<ip> <port>' datagram makes the server connect back over TCP."""

    def __init__(self, server: VrpnAdapter) -> None:
        self._server = server

    def datagram_received(self, data: bytes, addr: tuple) -> None:
        try:
            endpoint = wire.parse_connect_request(data)
        except wire.VrpnProtocolError as err:
            self._server.protocol_errors.note(f"UDP datagram from {addr[0]}:{addr[1]}: {err}")
            return
        self._server.connect_back(endpoint)


class _Slots:
    """Device slot of each global person: the lowest free one when first seen, freed when gone."""

    def __init__(self, count: int) -> None:
        self._count = count
        self.of: dict[int, int] = {}

    def update(self, ids: list[int]) -> tuple[list[int | None], list[int]]:
        """Slots of ``ids`` (None: all taken) and the slots freed by people no longer present."""
        present = set(ids)
        freed = [slot for pid, slot in self.of.items() if pid not in present]
        self.of = {pid: slot for pid, slot in self.of.items() if pid in present}
        free = sorted(set(range(self._count)) - set(self.of.values()), reverse=True)
        for pid in ids:
            if pid not in self.of and free:
                self.of[pid] = free.pop()
        return [self.of.get(pid) for pid in ids], freed


def _device_names(template: str, count: int, option: str) -> list[str]:
    if "{}" not in template:
        raise AdapterError(f"vrpn: {option}={template!r} must contain {{}} where the device number goes")
    names = [template.replace("{}", str(k)) for k in range(count)]
    for name in names:
        if not name.isascii() or len(name) > wire.MAX_NAME or "@" in name:
            raise AdapterError(f"vrpn: {option}: device name {name!r} must be ASCII, without '@', "
                               f"at most {wire.MAX_NAME} characters")
    return names


class VrpnAdapter:
    """Serves each person as a VRPN tracker (24 sensors, FAAST order) to VRPN clients (see docs/vrpn.md)."""

    name: ClassVar[str] = "vrpn"
    options: ClassVar[tuple[Option, ...]] = (
        Option("host", str, "127.0.0.1", "address to listen on (0.0.0.0: every interface)"),
        Option("port", int, DEFAULT_PORT, "TCP and UDP port to listen on"),
        Option("devices", str, "Tracker{}", "tracker device names, {} = 0, 1, ... per person present"),
        Option("max_people", int, 8, "most people served at once (one device each)"),
        Option("axes", str, "openni", "axis convention: openni (right-handed Y up), unity or z-up"),
        Option("analog", str, "", "vrpn_Analog confidence device names, e.g. Confidence{}; empty: none"),
        Option("max_clients", int, 16, "most clients connected at once"),
    )

    def __init__(
        self, host: str = "127.0.0.1", port: int = DEFAULT_PORT, devices: str = "Tracker{}", max_people: int = 8,
        axes: str = "openni", analog: str = "", max_clients: int = 16,
    ) -> None:
        if not 1 <= max_people <= 1000:
            raise AdapterError(f"vrpn: max_people={max_people} must be in 1..1000")
        if max_clients < 1:
            raise AdapterError(f"vrpn: max_clients={max_clients} must be >= 1")
        self.host, self.port, self.max_clients = host, port, max_clients
        self._axes = axes_named("vrpn", axes)
        trackers = _device_names(devices, max_people, "devices")
        analogs = _device_names(analog, max_people, "analog") if analog else []
        if set(trackers) & set(analogs):
            raise AdapterError("vrpn: analog device names must differ from the tracker device names")
        #: Our sender id of every device name we serve: trackers 0.., analog devices after them.
        self.sender_ids = {name: i for i, name in enumerate(trackers + analogs)}
        self._analog = bool(analogs)
        self._analog_base = max_people
        self._slots = _Slots(max_people)
        self.greeting = b"".join(
            [wire.description(wire.SENDER_DESCRIPTION, i, n, 0.0) for n, i in self.sender_ids.items()]
            + [wire.description(wire.TYPE_DESCRIPTION, i, n, 0.0) for i, n in enumerate(TYPES)]
        )
        self.connections: set[_Connection] = set()
        self._pending: set[tuple[str, int]] = set()
        self._tasks: set[asyncio.Task] = set()
        self._closers: list = []
        self.protocol_errors = _Warnings("bad data from a client")
        self.connect_errors = _Warnings("cannot connect back to a client")
        self.overflow = _Warnings("more people than devices (raise max_people)")
        self.lagging = _Warnings("client too slow, frames skipped")

    # The adapter contract.

    def open(self) -> None:
        try:
            loop = asyncio.get_running_loop()
        except RuntimeError:
            raise AdapterError("vrpn: open() must be called inside the running asyncio event loop") from None
        tcp = bind_socket("vrpn", self.host, self.port, socket.SOCK_STREAM)
        try:
            udp = bind_socket("vrpn", self.host, tcp.getsockname()[1], socket.SOCK_DGRAM)
        except AdapterError:
            tcp.close()
            raise
        self.port = tcp.getsockname()[1]
        self._closers = [tcp.close, udp.close]
        self._start(loop.create_server(lambda: _Connection(self), sock=tcp))
        self._start(loop.create_datagram_endpoint(lambda: _ConnectRequests(self), sock=udp))
        log.info("vrpn: serving %s on %s:%d (TCP and UDP)", ", ".join(self.sender_ids), self.host, self.port)

    def send(self, frame: Frame) -> None:
        data = self.encode(frame)
        for connection in list(self.connections):
            if not connection.write(data):
                self.lagging.note("a client is gone or behind by more than the backlog limit")

    def close(self) -> None:
        for task in self._tasks:
            task.cancel()
        for connection in list(self.connections):
            if connection.transport is not None:
                connection.transport.abort()
        for closer in self._closers:
            closer()
        self._closers = []

    # Encoding, shared by every connection.

    def encode(self, frame: Frame) -> bytes:
        """The reports of one frame: Pos_Quat messages of every tracked joint, analog confidences."""
        slots, freed = self._slots.update(frame.user_ids.tolist())
        positions = self._axes.positions(frame.positions)
        rotations = self._axes.rotations(np.where(frame.rotation_confidence[..., None] > 0,
                                                  frame.rotations, IDENTITY))
        parts = []
        for user, slot in enumerate(slots):
            if slot is None:
                self.overflow.note(f"person {int(frame.user_ids[user])} is not served")
                continue
            seen = frame.position_confidence[user] > 0
            parts.append(wire.pos_quat_reports(slot, _POS_QUAT, frame.timestamp, frame.sequence,
                                               _SENSORS[seen], positions[user, seen], rotations[user, seen]))
            if self._analog:
                confidence = np.concatenate((frame.position_confidence[user], frame.rotation_confidence[user]))
                parts.append(self._analog_report(slot, frame, confidence))
        if self._analog:
            # A device whose person has gone reports zero confidence once, so clients can tell.
            parts += [self._analog_report(slot, frame, np.zeros(2 * N_JOINTS)) for slot in freed]
        return b"".join(parts)

    def _analog_report(self, slot: int, frame: Frame, channels: np.ndarray) -> bytes:
        sender = self._analog_base + slot
        return wire.analog_message(sender, _ANALOG, frame.timestamp, frame.sequence, channels)

    # Connection bookkeeping, called by the protocols.

    def accept(self, connection: _Connection) -> bool:
        if len(self.connections) >= self.max_clients:
            self.protocol_errors.note(f"refusing a client: max_clients={self.max_clients} are connected")
            return False
        self.connections.add(connection)
        return True

    def forget(self, connection: _Connection) -> None:
        self.connections.discard(connection)

    def connect_back(self, endpoint: tuple[str, int]) -> None:
        """Connect to a client that asked over UDP, unless it is connected or being connected already."""
        known = {c.endpoint for c in self.connections} | self._pending
        if endpoint in known or len(self.connections) + len(self._pending) >= self.max_clients:
            return
        self._pending.add(endpoint)
        self._start(self._connect(endpoint))

    async def _connect(self, endpoint: tuple[str, int]) -> None:
        loop = asyncio.get_running_loop()
        try:
            await asyncio.wait_for(
                loop.create_connection(lambda: _Connection(self, endpoint), *endpoint), CONNECT_TIMEOUT_S
            )
        except (TimeoutError, OSError) as err:
            self.connect_errors.note(f"{endpoint[0]}:{endpoint[1]}: {err or 'timed out'}")
        finally:
            self._pending.discard(endpoint)

    def _start(self, coro) -> None:
        task = asyncio.ensure_future(coro)
        self._tasks.add(task)
        task.add_done_callback(self._done)

    def _done(self, task: asyncio.Task) -> None:
        self._tasks.discard(task)
        if task.cancelled():
            return
        result = task.exception() or task.result()
        if isinstance(result, BaseException):
            log.error("vrpn: %s", result)
        elif isinstance(result, asyncio.AbstractServer):
            self._closers.insert(0, result.close)
        elif isinstance(result, tuple):
            self._closers.insert(0, result[0].close)
