"""The websocket adapter read by the websockets library's client: same JSON as udp-json, whole frames."""

from __future__ import annotations

import contextlib
import json
import socket
from pathlib import Path

import jsonschema
import pytest
from websockets.sync.client import connect

from frames import LoopThread, decode, make_frame, reassemble
from wamt.adapters.websocket import WebSocketAdapter
from wamt.errors import AdapterError

SCHEMA = json.loads((Path(__file__).parent.parent / "docs" / "frame.schema.json").read_text())
WAIT_S = 5.0


@pytest.fixture
def loop():
    thread = LoopThread()
    yield thread
    thread.close()


@pytest.fixture
def server(loop: LoopThread):
    adapter = WebSocketAdapter(port=0, max_clients=3)
    loop.call(adapter.open)
    yield adapter
    loop.call(adapter.close)


def wait_for_clients(loop: LoopThread, adapter: WebSocketAdapter, count: int) -> None:
    loop.wait_until(lambda: len(adapter.clients) == count,
                    lambda: f"{len(adapter.clients)} clients, expected {count}")


def test_clients_receive_each_frame_as_one_valid_document(loop, server) -> None:
    with connect(f"ws://127.0.0.1:{server.port}/", open_timeout=WAIT_S) as a, \
            connect(f"ws://127.0.0.1:{server.port}/", open_timeout=WAIT_S) as b:
        wait_for_clients(loop, server, 2)
        frame = make_frame(8, seed=8)
        loop.call(server.send, frame)
        for client in (a, b):
            text = client.recv(timeout=WAIT_S)
            assert isinstance(text, str)
            doc = decode(text.encode())
            jsonschema.validate(doc, SCHEMA)
            assert doc["part"] == [0, 1] and doc["users"] == 8
            people = reassemble([doc])[(frame.cell, frame.sequence)]["people"]
            assert sorted(people) == sorted(frame.user_ids.tolist())


def test_vanished_and_stalled_clients_do_not_stop_the_others(loop, server) -> None:
    stalled = socket.create_connection(("127.0.0.1", server.port), timeout=WAIT_S)
    stalled.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    stalled.sendall(b"GET / HTTP/1.1\r\nHost: x\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
                    b"Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n\r\n")
    with connect(f"ws://127.0.0.1:{server.port}/", open_timeout=WAIT_S) as good, \
            connect(f"ws://127.0.0.1:{server.port}/", open_timeout=WAIT_S) as gone:
        wait_for_clients(loop, server, 3)
        gone.socket.close()
        frame = make_frame(30, seed=1)  # about 45 kB a frame, to fill the stalled client's buffers soon
        received = 0
        for k in range(2000):
            loop.call(server.send, frame)
            received += 1
            assert decode(good.recv(timeout=WAIT_S).encode())["frame"] == frame.sequence
            if server.skipped and k > 20:
                break
        assert server.skipped > 0, "the stalled client must be skipped, not waited for"
        assert received == k + 1
    stalled.close()


def test_more_than_max_clients_are_turned_away(loop, server) -> None:
    with contextlib.ExitStack() as stack:
        for _ in range(3):
            stack.enter_context(connect(f"ws://127.0.0.1:{server.port}/", open_timeout=WAIT_S))
        wait_for_clients(loop, server, 3)
        with connect(f"ws://127.0.0.1:{server.port}/", open_timeout=WAIT_S) as extra:
            with pytest.raises(Exception, match="1013"):
                extra.recv(timeout=WAIT_S)


def test_port_in_use_is_a_clear_error_at_open(loop, server) -> None:
    with pytest.raises(AdapterError, match=rf"websocket: cannot listen on 127.0.0.1:{server.port} \(TCP\)"):
        loop.call(WebSocketAdapter(port=server.port).open)
