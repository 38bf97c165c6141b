"""Fused frames as JSON over WebSocket, for web pages: the udp-json documents, one per message.

A server on the node's event loop (the ``websockets`` library). Each frame is encoded once, as
the same schema-version-1 document the ``udp-json`` adapter sends, but whole: one text message
per frame (``"part":[0,1]``) unless a frame exceeds 1 MiB. A client that falls behind misses
frames instead of slowing anyone down. Specified in docs/websocket.md.
"""

from __future__ import annotations

import asyncio
import logging
import socket
import time
from typing import ClassVar

from websockets.asyncio.server import Server, ServerConnection, broadcast, serve

from wamt.adapter import Option
from wamt.errors import AdapterError
from wamt.pose import Frame

from ._listen import bind_socket
from .udp_json import encode_frame

__all__ = ["WebSocketAdapter", "DEFAULT_PORT", "MAX_MESSAGE_BYTES", "MAX_BACKLOG_BYTES"]

log = logging.getLogger(__name__)

DEFAULT_PORT = 8765
#: Largest document; bigger frames are split into parts like udp-json datagrams.
MAX_MESSAGE_BYTES = 1 << 20
#: A client with more unsent bytes than this misses frames until it catches up.
MAX_BACKLOG_BYTES = 1 << 20
#: Clients have nothing to say; anything larger than this from one closes its connection.
MAX_INCOMING_BYTES = 4096
WARN_INTERVAL_S = 5.0
#: Close code 1013, "try again later": the server is full.
_TRY_AGAIN_LATER = 1013


class WebSocketAdapter:
    """Serves every fused frame as a JSON text message to WebSocket clients (see docs/websocket.md)."""

    name: ClassVar[str] = "websocket"
    options: ClassVar[tuple[Option, ...]] = (
        Option("host", str, "127.0.0.1", "address to listen on (0.0.0.0: every interface)"),
        Option("port", int, DEFAULT_PORT, "TCP port to listen on"),
        Option("max_clients", int, 32, "most clients connected at once"),
    )

    def __init__(self, host: str = "127.0.0.1", port: int = DEFAULT_PORT, max_clients: int = 32) -> None:
        if max_clients < 1:
            raise AdapterError(f"websocket: max_clients={max_clients} must be >= 1")
        self.host, self.port, self.max_clients = host, port, max_clients
        self.clients: set[ServerConnection] = set()
        self.skipped = 0
        self._server_task: asyncio.Task | None = None
        self._sock: socket.socket | None = None
        self._last_warning = float("-inf")

    def open(self) -> None:
        try:
            asyncio.get_running_loop()
        except RuntimeError:
            raise AdapterError("websocket: open() must be called inside the running asyncio event loop") from None
        self._sock = bind_socket("websocket", self.host, self.port, socket.SOCK_STREAM)
        self.port = self._sock.getsockname()[1]
        self._server_task = asyncio.ensure_future(self._listen(self._sock))
        log.info("websocket: serving on ws://%s:%d/", self.host, self.port)

    def send(self, frame: Frame) -> None:
        if not self.clients:
            return
        ready = [c for c in self.clients if c.transport.get_write_buffer_size() <= MAX_BACKLOG_BYTES]
        if len(ready) < len(self.clients):
            self._skip(len(self.clients) - len(ready))
        for document in encode_frame(frame, MAX_MESSAGE_BYTES):
            broadcast(ready, document.decode("ascii"))

    def close(self) -> None:
        task = self._server_task
        if task is not None:
            if task.done() and not task.cancelled() and task.exception() is None:
                task.result().close()  # the server owns the socket now and closes it
            else:
                task.cancel()
                if self._sock is not None:
                    self._sock.close()
        for client in list(self.clients):
            client.transport.abort()
        self._server_task = self._sock = None

    async def _listen(self, sock: socket.socket) -> Server:
        return await serve(self._serve, sock=sock, max_size=MAX_INCOMING_BYTES, compression=None)

    async def _serve(self, connection: ServerConnection) -> None:
        if len(self.clients) >= self.max_clients:
            await connection.close(_TRY_AGAIN_LATER, f"at most {self.max_clients} clients")
            return
        self.clients.add(connection)
        try:
            async for _ in connection:  # nothing is expected from clients: read and drop
                pass
        except Exception as err:  # a client vanishing mid-message is routine, not a server fault
            log.debug("websocket: client %s: %s", connection.remote_address, err)
        finally:
            self.clients.discard(connection)

    def _skip(self, count: int) -> None:
        self.skipped += count
        now = time.monotonic()
        if now - self._last_warning >= WARN_INTERVAL_S:
            log.warning("websocket: %d slow client(s) skipped a frame; %d skipped in total", count, self.skipped)
            self._last_warning = now
