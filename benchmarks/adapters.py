"""Adapter benchmarks: encoding cost per frame (8 people x 24 joints) and sustained frames/s on one core.

Run ``python benchmarks/adapters.py``. Also measures VRPN reports per second delivered to several
clients, and what a stalled VRPN or WebSocket client costs ``send()`` (the fusion's side).
"""

from __future__ import annotations

import asyncio
import socket
import threading
import time

import numpy as np

from wamt import quaternion as q
from wamt.adapters.osc import OscAdapter
from wamt.adapters.udp_json import UdpJsonAdapter, encode_frame
from wamt.adapters.vrpn import VrpnAdapter
from wamt.adapters.websocket import MAX_MESSAGE_BYTES, WebSocketAdapter
from wamt.joints import N_JOINTS
from wamt.pose import Frame

PEOPLE = 8


def frame(sequence: int = 0) -> Frame:
    rng = np.random.default_rng(sequence)
    positions = rng.uniform(-10, 10, (PEOPLE, N_JOINTS, 3))
    rotations = q.normalize(rng.normal(size=(PEOPLE, N_JOINTS, 4)))
    conf = np.ones((PEOPLE, N_JOINTS))
    return Frame.from_arrays("root", time.time(), sequence, np.arange(PEOPLE) + 1, positions, rotations, conf)


def per_call_s(fn, seconds: float = 1.0) -> float:
    calls, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        fn()
        calls += 1
    return (time.perf_counter() - start) / calls


def datagram_rows(f: Frame) -> list[tuple[str, float, float]]:
    rows = []
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sink:
        sink.bind(("127.0.0.1", 0))
        port = sink.getsockname()[1]
        for name, adapter in (
            ("osc raw", OscAdapter(port=port)),
            ("osc vmc", OscAdapter(port=port, profile="vmc")),
            ("osc vrchat", OscAdapter(port=port, profile="vrchat")),
            ("osc vmt", OscAdapter(port=port, profile="vmt")),
            ("udp-json wamt", UdpJsonAdapter(port=port)),
            ("udp-json openptrack", UdpJsonAdapter(port=port, profile="openptrack")),
        ):
            adapter.open()
            rows.append((name, per_call_s(lambda a=adapter: a.encode(f)), per_call_s(lambda a=adapter: a.send(f))))
            adapter.close()
    return rows


def drain(sock: socket.socket, counter: list[int], stop: threading.Event) -> None:
    sock.settimeout(0.2)
    while not stop.is_set():
        try:
            data = sock.recv(1 << 20)
        except TimeoutError:
            continue
        if not data:
            return
        counter[0] += len(data)


async def server_rows(f: Frame) -> list[tuple[str, float, float]]:
    rows = []
    vrpn = VrpnAdapter(port=0)
    vrpn.open()
    await asyncio.sleep(0.1)
    rows.append(("vrpn (no client)", per_call_s(lambda: vrpn.encode(f)), per_call_s(lambda: vrpn.send(f))))
    stalled = socket.create_connection(("127.0.0.1", vrpn.port))
    await asyncio.sleep(0.1)
    for _ in range(2000):  # fill the stalled client's buffers
        vrpn.send(f)
        await asyncio.sleep(0)
    rows.append(("vrpn, 1 stalled client", per_call_s(lambda: vrpn.encode(f)), per_call_s(lambda: vrpn.send(f))))
    stalled.close()
    vrpn.close()
    ws = WebSocketAdapter(port=0)
    ws.open()
    await asyncio.sleep(0.1)
    reader, writer = await asyncio.open_connection("127.0.0.1", ws.port)
    writer.write(b"GET / HTTP/1.1\r\nHost: x\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
                 b"Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n\r\n")
    await asyncio.sleep(0.2)  # connected, then never reads: a stalled page
    for _ in range(2000):
        ws.send(f)
        await asyncio.sleep(0)
    rows.append(("websocket, 1 stalled client", per_call_s(lambda: encode_frame(f, MAX_MESSAGE_BYTES)),
                 per_call_s(lambda: ws.send(f))))
    writer.close()
    ws.close()
    return rows


async def vrpn_delivery(f: Frame, clients: int, seconds: float = 2.0) -> tuple[float, float]:
    """Reports per second sent, and received by the slowest of ``clients`` tcp:// clients, at about 120 Hz."""
    vrpn = VrpnAdapter(port=0, max_clients=clients)
    vrpn.open()
    await asyncio.sleep(0.1)
    stop = threading.Event()
    counters = [[0] for _ in range(clients)]
    socks = [socket.create_connection(("127.0.0.1", vrpn.port)) for _ in range(clients)]
    threads = [threading.Thread(target=drain, args=(s, c, stop)) for s, c in zip(socks, counters)]
    for t in threads:
        t.start()
    await asyncio.sleep(0.2)
    start = time.perf_counter()
    sent = 0
    while time.perf_counter() - start < seconds:
        vrpn.send(f)
        sent += 1
        await asyncio.sleep(1 / 120)  # about a 120 Hz merge rate
    await asyncio.sleep(0.3)
    stop.set()
    for t in threads:
        t.join()
    for s in socks:
        s.close()
    vrpn.close()
    return sent * PEOPLE * N_JOINTS / seconds, min(c[0] for c in counters) / 88 / seconds


def main() -> None:
    f = frame()
    print(f"{PEOPLE} people x {N_JOINTS} joints, all tracked\n")
    print(f"{'adapter':<26} {'encode ms':>10} {'send ms':>9} {'frames/s':>10}")
    for name, encode_s, send_s in datagram_rows(f) + asyncio.run(server_rows(f)):
        print(f"{name:<26} {encode_s * 1e3:>10.3f} {send_s * 1e3:>9.3f} {1 / send_s:>10.0f}")
    for clients in (1, 4, 8):
        sent, received = asyncio.run(vrpn_delivery(f, clients))
        print(f"vrpn, {clients} tcp clients: {sent:,.0f} reports/s sent, {received:,.0f}/s received by each")


if __name__ == "__main__":
    main()
