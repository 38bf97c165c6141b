"""A fire-and-forget UDP sender shared by the datagram adapters: it drops rather than waits."""

from __future__ import annotations

import logging
import socket
import time
from typing import ClassVar

from wamt.errors import AdapterError
from wamt.pose import Frame

__all__ = ["UdpSender", "DatagramAdapter", "check_port"]

log = logging.getLogger(__name__)

#: At most one drop warning per this many seconds, so a missing receiver cannot flood the log.
WARN_INTERVAL_S = 5.0


def check_port(adapter: str, port: int) -> int:
    """The port itself if it is a usable UDP destination port, else an AdapterError naming it."""
    if not 1 <= port <= 65535:
        raise AdapterError(f"{adapter}: port {port} is out of range 1..65535")
    return port


class UdpSender:
    """A connected, non-blocking UDP socket that counts the datagrams it could not hand over.

    Connecting lets the kernel report an absent receiver (ICMP port unreachable) as
    ConnectionRefusedError on a later send, so drops are counted even on a quiet network.
    """

    def __init__(self, adapter: str, host: str, port: int) -> None:
        self._adapter = adapter
        self._host = host
        self._port = check_port(adapter, port)
        self._sock: socket.socket | None = None
        self._unreported = 0
        self._last_warning = float("-inf")
        self.dropped = 0

    def open(self) -> None:
        """Resolve the host and connect the socket; raises AdapterError naming what failed."""
        where = f"{self._host}:{self._port}"
        try:
            infos = socket.getaddrinfo(self._host, self._port, type=socket.SOCK_DGRAM)
        except (socket.gaierror, UnicodeError) as err:
            raise AdapterError(f"{self._adapter}: cannot resolve host {self._host!r}: {err}") from err
        family, kind, proto, _, address = infos[0]
        sock = socket.socket(family, kind, proto)
        try:
            sock.setblocking(False)
            sock.connect(address)
        except OSError as err:
            sock.close()
            raise AdapterError(f"{self._adapter}: cannot send to {where}: {err.strerror or err}") from err
        self.close()
        self._sock = sock

    def send(self, data: bytes) -> None:
        """Hand one datagram to the kernel, or count it as dropped; never blocks or raises."""
        if self._sock is None:
            raise AdapterError(f"{self._adapter}: send() called before open()")
        try:
            self._sock.send(data)
        except OSError as err:  # full buffer, refused port, unreachable network: all mean a drop
            self._drop(err)

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None

    def _drop(self, err: OSError) -> None:
        self.dropped += 1
        self._unreported += 1
        now = time.monotonic()
        if now - self._last_warning >= WARN_INTERVAL_S:
            log.warning(
                "%s: dropped %d datagram(s) to %s:%d (%s); %d dropped in total",
                self._adapter, self._unreported, self._host, self._port,
                err.strerror or type(err).__name__, self.dropped,
            )
            self._last_warning = now
            self._unreported = 0


class DatagramAdapter:
    """Base of the adapters that turn each frame into datagrams for one receiver."""

    name: ClassVar[str]

    def __init__(self, host: str, port: int) -> None:
        self._sender = UdpSender(self.name, host, port)

    @property
    def dropped(self) -> int:
        """Datagrams the kernel refused (no receiver, full buffer) since the adapter was made."""
        return self._sender.dropped

    def encode(self, frame: Frame) -> list[bytes]:
        raise NotImplementedError

    def open(self) -> None:
        self._sender.open()

    def send(self, frame: Frame) -> None:
        for datagram in self.encode(frame):
            self._sender.send(datagram)

    def close(self) -> None:
        self._sender.close()
