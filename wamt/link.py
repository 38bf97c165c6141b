"""Links of the node tree over ZeroMQ: merged frames go up to the parent, the root's state comes down.

A node connects up with an :class:`Uplink` (a DEALER socket named after the node) and accepts any
number of children with a :class:`Downlink` (a ROUTER socket), which is a push cell: it hands every
child's frame to the node like any cell's. Each message is one ZeroMQ part: a kind byte, then

- ``H`` + session (8 bytes): a child that has no state yet asks for it;
- ``F`` + session + a frame in the wire format (:mod:`wamt.wire`);
- ``S`` + the root's state (opaque bytes, see :class:`wamt.tree.TreeState`), parent to child;
- ``P`` + skeleton profiles of the child's people (opaque bytes, see :func:`wamt.tree.profiles_to_bytes`),
  parent to child.

The session is random per process start, so a restarted child's sequence numbers start afresh while
late and duplicate frames of one session are dropped. Queues are bounded and the newest frame wins:
a slow or absent link costs at most a few frames of memory. ZeroMQ reconnects by itself, every
0.1 s at first and at least every 0.5 s. With keys, links use CURVE (encryption and authentication
of both ends); a child whose key is not its parent's list is refused and logged.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import zmq
import zmq.asyncio
import zmq.auth
from zmq.auth.asyncio import AsyncioAuthenticator
from zmq.utils.monitor import parse_monitor_message

from .errors import ConfigError, FrameError, WamtError, worth_logging
from .pose import Frame
from .tree import MAX_STATE_BYTES
from .wire import HEADER_BYTES, MAX_NAME_BYTES, MAX_USERS, USER_BYTES, decode_frame, encode_frame

__all__ = ["Keys", "LinkStats", "Uplink", "Downlink", "endpoint"]

log = logging.getLogger(__name__)

HELLO = b"H"
FRAME = b"F"
STATE = b"S"
PROFILES = b"P"
SESSION_BYTES = 8
RECONNECT_MS = 100
RECONNECT_MAX_MS = 500
#: Messages ZeroMQ may queue per direction and peer, beyond the one pending frame of an uplink.
QUEUE_MESSAGES = 4
MAX_UP_BYTES = 1 + SESSION_BYTES + HEADER_BYTES + MAX_NAME_BYTES + MAX_USERS * USER_BYTES
HELLO_PERIOD_S = 0.25
#: Messages read in one go before the newest frame of each child is handed on.
MAX_BATCH = 256
_POLL_MS = 100
_HANDSHAKE_FAILED = (
    zmq.EVENT_HANDSHAKE_FAILED_AUTH | zmq.EVENT_HANDSHAKE_FAILED_PROTOCOL | zmq.EVENT_HANDSHAKE_FAILED_NO_DETAIL
)


def endpoint(address: tuple[str, int]) -> str:
    """The ZeroMQ TCP endpoint of ``(host, port)``."""
    host, port = address
    return f"tcp://{host}:{port}"


@dataclass(frozen=True)
class Keys:
    """CURVE keys of one end of a link (Z85 text): its own pair and the public keys of its peers."""

    public: bytes
    secret: bytes
    peers: frozenset[bytes]

    @classmethod
    def from_dir(cls, keys_dir: Path, own: str, peers: tuple[str, ...]) -> Keys:
        """Load ``own.key_secret`` and each peer's ``NAME.key`` from ``keys_dir`` (made by ``wamt keys``)."""
        public, secret = _certificate(keys_dir / f"{own}.key_secret")
        if secret is None:
            raise ConfigError(f"{keys_dir / (own + '.key_secret')}: holds no secret key; run 'wamt keys {own}'")
        return cls(public, secret, frozenset(_certificate(keys_dir / f"{p}.key")[0] for p in peers))


def _certificate(path: Path) -> tuple[bytes, bytes | None]:
    try:
        return zmq.auth.load_certificate(path)
    except (OSError, ValueError) as err:
        raise ConfigError(f"{path}: cannot read CURVE key ({err}); make keys with 'wamt keys'") from err


@dataclass
class LinkStats:
    """Message counters of one link."""

    sent: int = 0
    received: int = 0
    replaced: int = 0  # frames overtaken by a newer one before they could be sent or merged
    late: int = 0  # frames whose sequence was not newer than the last one of their session
    refused: int = 0  # bad messages and messages from unknown peers

    def count_refused(self, reason: str, *args: object) -> None:
        self.refused += 1
        if worth_logging(self.refused):
            log.warning("dropped a message: " + reason + " (%d dropped so far)", *args, self.refused)


class Uplink:
    """A node's link to its parent: :meth:`send` each merged frame; :meth:`run` receives the state."""

    def __init__(self, context: zmq.asyncio.Context, name: str, address: tuple[str, int], keys: Keys | None):
        self.name = name
        self.address = address
        self.stats = LinkStats()
        self.has_state = False
        self._session = os.urandom(SESSION_BYTES)
        self._pending: bytes | None = None
        self._wake = asyncio.Event()
        self._sock = context.socket(zmq.DEALER)
        self._sock.routing_id = name.encode("utf-8")
        _bound(self._sock)
        self._sock.setsockopt(zmq.IMMEDIATE, 1)  # queue only on a live connection: no stale backlog
        self._sock.maxmsgsize = MAX_STATE_BYTES + 1
        if keys is not None:
            (server,) = keys.peers
            self._sock.curve_publickey, self._sock.curve_secretkey = keys.public, keys.secret
            self._sock.curve_serverkey = server
        self._sock.connect(endpoint(address))

    def send(self, frame: Frame) -> None:
        """Queue ``frame`` for the parent; never blocks. A frame not yet sent is replaced by the next."""
        try:
            message = FRAME + self._session + encode_frame(frame)
        except FrameError as err:
            self.stats.count_refused("%s", err)
            return
        self._offer(message)

    async def run(self, on_state: Callable[[bytes], None],
                  on_profiles: Callable[[bytes], None] | None = None) -> None:
        """Until cancelled: flush the pending frame, ask for state, hand each state received to ``on_state``
        and each set of skeleton profiles to ``on_profiles``."""
        tasks = [
            asyncio.ensure_future(self._receive({STATE: on_state, PROFILES: on_profiles})),
            asyncio.ensure_future(self._flush()),
            asyncio.ensure_future(_watch(self._sock, f"link {self.name} -> {endpoint(self.address)}")),
        ]
        try:
            await asyncio.gather(*tasks)
        finally:
            for task in tasks:
                task.cancel()
            await asyncio.gather(*tasks, return_exceptions=True)

    def close(self) -> None:
        self._sock.close(linger=0)

    def _offer(self, message: bytes) -> None:
        if self._pending is None and _try_send(self._sock, message):
            self.stats.sent += 1
            return
        if self._pending is not None:
            self.stats.replaced += 1
        self._pending = message
        self._wake.set()

    async def _flush(self) -> None:
        next_hello = 0.0
        loop = asyncio.get_running_loop()
        while True:
            if not self.has_state and self._pending is None and loop.time() >= next_hello:
                self._offer(HELLO + self._session)
                next_hello = loop.time() + HELLO_PERIOD_S
            if self._pending is None:
                # Woken the moment a frame cannot go at once, so that it waits no longer than the queue.
                self._wake.clear()
                with contextlib.suppress(TimeoutError):
                    await asyncio.wait_for(self._wake.wait(), HELLO_PERIOD_S)
            elif await self._sock.poll(_POLL_MS, zmq.POLLOUT) and _try_send(self._sock, self._pending):
                self._pending = None
                self.stats.sent += 1

    async def _receive(self, handlers: dict[bytes, Callable[[bytes], None] | None]) -> None:
        while True:
            message = await self._sock.recv()
            self.stats.received += 1
            kind = message[:1]
            if kind not in handlers:
                self.stats.count_refused("unknown message kind %r from the parent", kind)
                continue
            handler = handlers[kind]
            if handler is None:
                continue
            try:
                handler(message[1:])
            except WamtError as err:
                what = "state" if kind == STATE else "skeleton profiles"
                self.stats.count_refused("%s from the parent: %s", what, err)
                continue
            if kind == STATE:
                self.has_state = True


@dataclass
class _Child:
    session: bytes
    sequence: int = -1


class Downlink:
    """A node's link to its children, a push cell: each child's newest valid frame goes to ``submit``."""

    def __init__(
        self, context: zmq.asyncio.Context, name: str, address: tuple[str, int], children: tuple[str, ...],
        keys: Keys | None,
    ):
        self.name = f"{name}-children"
        self.address = address
        self.stats = LinkStats()
        self._children = {c.encode("utf-8") for c in children}
        self._known: dict[bytes, _Child] = {}
        self._state: bytes | None = None
        self._context = context
        self._keys = keys
        self._auth: AsyncioAuthenticator | None = None
        self._sock: zmq.asyncio.Socket | None = None

    def open(self) -> None:
        """Bind the listening socket; call inside the running event loop."""
        sock = self._context.socket(zmq.ROUTER)
        _bound(sock)
        sock.setsockopt(zmq.ROUTER_HANDOVER, 1)  # a restarted child takes over its old name at once
        sock.maxmsgsize = MAX_UP_BYTES
        if self._keys is not None:
            self._auth = AsyncioAuthenticator(self._context)
            self._auth.start()
            self._auth.configure_curve_callback("*", _KnownKeys(self._keys.peers, self.name))
            sock.curve_server = True
            sock.curve_publickey, sock.curve_secretkey = self._keys.public, self._keys.secret
        try:
            sock.bind(endpoint(self.address))
        except zmq.ZMQError as err:
            sock.close(linger=0)
            raise WamtError(f"{self.name}: cannot listen on {endpoint(self.address)}: {err}") from err
        self._sock = sock

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close(linger=0)
        if self._auth is not None:
            self._auth.stop()

    def send_profiles(self, child: str, profiles: bytes) -> None:
        """Hand skeleton profiles to one child, if it is connected; a full queue drops them (they come
        again with the next round)."""
        routing_id = child.encode("utf-8")
        if self._sock is None or routing_id not in self._known:
            return
        done = self._sock.send_multipart([routing_id, PROFILES + profiles], zmq.DONTWAIT)
        if done.exception() is None:
            self.stats.sent += 1

    def set_state(self, state: bytes) -> None:
        """Remember the root's state and pass it to every child known so far (and later to new ones)."""
        self._state = state
        for routing_id in self._known:
            self._send_state(routing_id)

    async def stream(self, submit: Callable[[Frame], None]) -> None:
        """Call ``submit`` with every child's newest frame until cancelled."""
        if self._sock is None:
            raise WamtError(f"{self.name}: open() the link before streaming from it")
        watch = asyncio.ensure_future(_watch(self._sock, f"link {endpoint(self.address)} <- children"))
        try:
            while True:
                for frame in self._newest(await self._batch()):
                    try:
                        submit(frame)
                    except WamtError as err:
                        self.stats.count_refused("frame of %s: %s", frame.cell, err)
        finally:
            watch.cancel()
            await asyncio.gather(watch, return_exceptions=True)

    async def _batch(self) -> list[list[bytes]]:
        assert self._sock is not None
        batch = [await self._sock.recv_multipart()]
        while len(batch) < MAX_BATCH and await self._sock.poll(0, zmq.POLLIN):
            batch.append(await self._sock.recv_multipart())
        return batch

    def _newest(self, batch: list[list[bytes]]) -> list[Frame]:
        newest: dict[str, Frame] = {}
        for parts in batch:
            frame = self._accept(parts)
            if frame is None:
                continue
            if frame.cell in newest:
                self.stats.replaced += 1
            newest[frame.cell] = frame
        return list(newest.values())

    def _accept(self, parts: list[bytes]) -> Frame | None:
        self.stats.received += 1
        if len(parts) != 2 or parts[0] not in self._children:
            self.stats.count_refused("%s: message from unknown peer %r", self.name, parts[0][:MAX_NAME_BYTES])
            return None
        routing_id, message = parts
        kind, session, body = message[:1], message[1:1 + SESSION_BYTES], message[1 + SESSION_BYTES:]
        if kind not in (HELLO, FRAME) or len(session) != SESSION_BYTES:
            self.stats.count_refused("%s: malformed message from %r", self.name, routing_id)
            return None
        child = self._known.get(routing_id)
        if child is None or child.session != session or kind == HELLO:
            if child is None or child.session != session:
                log.info("%s: child %s (re)connected", self.name, routing_id.decode())
            self._known[routing_id] = child = _Child(session)
            self._send_state(routing_id)
        if kind == HELLO:
            return None
        return self._frame(routing_id, child, body)

    def _frame(self, routing_id: bytes, child: _Child, body: bytes) -> Frame | None:
        try:
            frame = decode_frame(body)
        except FrameError as err:
            self.stats.count_refused("%s: from %r: %s", self.name, routing_id, err)
            return None
        if frame.cell.encode("utf-8") != routing_id:
            self.stats.count_refused("%s: child %r sent a frame of %r", self.name, routing_id, frame.cell)
            return None
        if frame.sequence <= child.sequence:
            self.stats.late += 1
            return None
        child.sequence = frame.sequence
        return frame

    def _send_state(self, routing_id: bytes) -> None:
        if self._state is None or self._sock is None:
            return
        # A full queue drops the message; the child asks again until it has the state.
        done = self._sock.send_multipart([routing_id, STATE + self._state], zmq.DONTWAIT)
        if done.exception() is None:
            self.stats.sent += 1


class _KnownKeys:
    """ZAP callback: admit exactly the configured public keys, log each refusal (rate-limited)."""

    def __init__(self, keys: frozenset[bytes], link: str):
        self._keys = keys
        self._link = link
        self.refused = 0

    def callback(self, domain: str, key: bytes) -> bool:
        if key in self._keys:
            return True
        self.refused += 1
        if worth_logging(self.refused):
            log.warning("%s: refused a peer with unknown CURVE key %s (%d refused)", self._link, key.decode(),
                        self.refused)
        return False


def _bound(sock: zmq.Socket) -> None:
    """Small bounded queues, quick reconnection, no lingering on close."""
    sock.sndhwm = sock.rcvhwm = QUEUE_MESSAGES
    sock.linger = 0
    sock.reconnect_ivl = RECONNECT_MS
    sock.reconnect_ivl_max = RECONNECT_MAX_MS


def _try_send(sock: zmq.asyncio.Socket, message: bytes) -> bool:
    """Send at once if the queue has room; zmq.asyncio completes a DONTWAIT send immediately."""
    done = sock.send(message, zmq.DONTWAIT)
    error = done.exception()
    if error is None:
        return True
    if isinstance(error, zmq.Again):
        return False
    raise WamtError(f"cannot send on the link: {error}") from error


async def _watch(sock: zmq.asyncio.Socket, link: str) -> None:
    """Log connections, disconnections and refused handshakes of ``sock`` until cancelled."""
    events = zmq.EVENT_CONNECTED | zmq.EVENT_ACCEPTED | zmq.EVENT_DISCONNECTED | _HANDSHAKE_FAILED
    monitor = sock.get_monitor_socket(events)
    failures = 0
    try:
        while True:
            event = parse_monitor_message(await monitor.recv_multipart())
            kind = event["event"]
            if kind & _HANDSHAKE_FAILED:
                failures += 1
                if worth_logging(failures):
                    log.warning("%s: handshake refused (%s, %d so far): wrong or missing CURVE key?", link,
                                zmq.Event(kind).name, failures)
            else:
                log.info("%s: %s %s", link, zmq.Event(kind).name.lower(), event["endpoint"].decode())
    finally:
        sock.disable_monitor()
        monitor.close(linger=0)
