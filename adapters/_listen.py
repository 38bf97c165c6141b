"""Listening sockets for server adapters, bound at open() so that a busy port fails at start-up."""

from __future__ import annotations

import errno
import socket

from wamt.errors import AdapterError

__all__ = ["bind_socket"]


def bind_socket(adapter: str, host: str, port: int, kind: int) -> socket.socket:
    """A non-blocking socket bound to host:port (TCP also listening); AdapterError says what to change."""
    if not 0 <= port <= 65535:
        raise AdapterError(f"{adapter}: port {port} is out of range 0..65535")
    proto = "TCP" if kind == socket.SOCK_STREAM else "UDP"
    try:
        family, _, _, _, address = socket.getaddrinfo(host, port, type=kind, flags=socket.AI_PASSIVE)[0]
    except (socket.gaierror, UnicodeError) as err:
        raise AdapterError(
            f"{adapter}: cannot resolve host {host!r}: {err}; give an address of this machine"
        ) from err
    sock = socket.socket(family, kind)
    try:
        if kind == socket.SOCK_STREAM:
            # Lets a restarted server listen again while old connections linger in TIME_WAIT.
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        sock.bind(address)
        if kind == socket.SOCK_STREAM:
            sock.listen(16)
        sock.setblocking(False)
    except OSError as err:
        sock.close()
        hint = "; choose another port or stop the program using it" if err.errno == errno.EADDRINUSE else ""
        raise AdapterError(
            f"{adapter}: cannot listen on {host}:{port} ({proto}): {err.strerror or err}{hint}"
        ) from err
    return sock
