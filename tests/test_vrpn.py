"""The vrpn adapter against a VRPN client written here from the protocol reference (docs/vrpn.md).

Both ways of connecting, the cookie, descriptions before reports, 64-byte Pos_Quat bodies, pongs,
several clients, clients vanishing or stalling; a real VRPN client binary when one is installed.
"""

from __future__ import annotations

import shutil
import socket
import struct
import subprocess
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

from frames import LoopThread, make_frame
from wamt.adapters.axes import AXES
from wamt.adapters.vrpn import VrpnAdapter
from wamt.errors import AdapterError
from wamt.joints import N_JOINTS
from wamt.pose import Frame

WAIT_S = 5.0
COOKIE = b"vrpn: ver. 07.38  0\x00\x00\x00\x00\x00"
HEADER = struct.Struct(">IIIiiI")


class Client:
    """A VRPN client after the reference: cookie, name-mapped descriptions, framed messages."""

    def __init__(self, sock: socket.socket) -> None:
        sock.settimeout(WAIT_S)
        self.sock = sock
        self.cookie = self._exact(24)
        sock.sendall(COOKIE)
        self.senders: dict[int, str] = {}
        self.types: dict[int, str] = {}
        self.undescribed = 0

    @classmethod
    def tcp(cls, port: int) -> Client:
        """'Tracker0@tcp://127.0.0.1:port': connect directly."""
        return cls(socket.create_connection(("127.0.0.1", port), timeout=WAIT_S))

    @classmethod
    def lob(cls, port: int) -> Client:
        """'Tracker0@127.0.0.1:port': ask over UDP, accept the server's TCP connection back."""
        with socket.socket() as listener, socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as udp:
            listener.bind(("127.0.0.1", 0))
            listener.listen(1)
            listener.settimeout(0.25)
            request = f"127.0.0.1 {listener.getsockname()[1]}".encode() + b"\x00"
            for _ in range(int(WAIT_S / 0.25)):
                udp.sendto(request, ("127.0.0.1", port))
                try:
                    conn, _ = listener.accept()
                    return cls(conn)
                except TimeoutError:
                    continue
        pytest.fail("the server did not connect back")

    def _exact(self, n: int) -> bytes:
        data = b""
        while len(data) < n:
            chunk = self.sock.recv(n - len(data))
            assert chunk, "server closed the connection"
            data += chunk
        return data

    def message(self) -> tuple[int, str, str, bytes, float]:
        """Next message as (length field, sender name, type name, payload, time); learns descriptions."""
        length, sec, usec, sender, kind, _ = HEADER.unpack(self._exact(24))
        size = length - 24
        payload = self._exact(size + (-size % 8))[:size]
        if kind in (-1, -2):
            (n,) = struct.unpack_from(">I", payload)
            assert payload[4 + n - 1] == 0 and len(payload) == 4 + n
            (self.senders if kind == -1 else self.types)[sender] = payload[4:4 + n - 1].decode()
            return length, "", "description", payload, sec + usec / 1e6
        if sender not in self.senders or kind not in self.types:
            self.undescribed += 1
        return length, self.senders.get(sender, "?"), self.types.get(kind, "?"), payload, sec + usec / 1e6

    def reports(self, count: int) -> list[tuple[str, int, np.ndarray, float]]:
        """The next ``count`` Pos_Quat reports as (device, sensor, 7 values, time)."""
        found = []
        deadline = time.monotonic() + WAIT_S
        while len(found) < count and time.monotonic() < deadline:
            length, device, kind, payload, stamp = self.message()
            if kind == "vrpn_Tracker Pos_Quat":
                assert length == 24 + 64 and len(payload) == 64
                sensor, pad, *values = struct.unpack(">ii3d4d", payload)
                assert pad == sensor
                found.append((device, sensor, np.array(values), stamp))
        assert len(found) == count
        return found

    def send(self, sender: int, kind: int, payload: bytes = b"") -> None:
        size = len(payload)
        self.sock.sendall(HEADER.pack(24 + size, 0, 0, sender, kind, 0) + payload + b"\xee" * (-size % 8))

    def describe(self, kind: int, defined: int, name: str) -> None:
        raw = name.encode() + b"\x00"
        self.send(defined, kind, struct.pack(">I", len(raw)) + raw)

    def close(self) -> None:
        self.sock.close()


@pytest.fixture
def loop():
    thread = LoopThread()
    yield thread
    thread.close()


@pytest.fixture
def server(loop: LoopThread):
    adapter = VrpnAdapter(port=0, analog="Confidence{}")
    loop.call(adapter.open)
    yield adapter
    loop.call(adapter.close)


def wait_for_clients(loop: LoopThread, adapter: VrpnAdapter, count: int) -> None:
    loop.wait_until(lambda: len(adapter.connections) == count,
                    lambda: f"{len(adapter.connections)} clients connected, expected {count}", rounds=100)


def check_reports(frame: Frame, reports: list, user: int = 0, device: str = "Tracker0") -> None:
    seen = np.flatnonzero(frame.position_confidence[user] > 0)
    assert [r[1] for r in reports] == seen.tolist()
    assert {r[0] for r in reports} == {device}
    rot = np.where(frame.rotation_confidence[user, :, None] > 0, frame.rotations[user], [0, 0, 0, 1])
    expected = np.concatenate((frame.positions[user], rot), axis=-1)[seen]
    np.testing.assert_allclose(np.array([r[2] for r in reports]), expected, rtol=0, atol=1e-12)
    assert all(abs(r[3] - frame.timestamp) < 1e-6 for r in reports)


@pytest.mark.parametrize("mode", ["tcp", "lob"])
def test_client_gets_cookie_descriptions_then_64_byte_reports(loop, server, mode: str) -> None:
    client = getattr(Client, mode)(server.port)
    try:
        assert client.cookie == COOKIE
        wait_for_clients(loop, server, 1)
        frame = make_frame(1, seed=3)
        loop.call(server.send, frame)
        check_reports(frame, client.reports(int((frame.position_confidence[0] > 0).sum())))
        assert client.undescribed == 0, "every sender and type must be described before use"
        assert {"Tracker0", "Tracker7", "Confidence0"} <= set(client.senders.values())
        assert {"vrpn_Tracker Pos_Quat", "vrpn_Base pong_message", "vrpn_Analog Channel"} <= set(
            client.types.values())
    finally:
        client.close()


def test_ping_from_a_device_is_answered_by_a_pong_from_that_device(loop, server) -> None:
    client = Client.tcp(server.port)
    try:
        client.describe(-1, 40, "Tracker1")
        client.describe(-2, 41, "vrpn_Base ping_message")
        client.describe(-1, 42, "NotOurs")
        client.send(42, 41)  # a ping for a device the server does not serve: no pong
        client.send(40, 41)
        deadline = time.monotonic() + WAIT_S
        while time.monotonic() < deadline:
            _, device, kind, payload, _ = client.message()
            if kind == "vrpn_Base pong_message":
                assert (device, payload) == ("Tracker1", b"")
                break
        else:
            pytest.fail("no pong")
    finally:
        client.close()


def test_every_person_is_its_own_device_and_slots_are_reused(loop, server) -> None:
    client = Client.tcp(server.port)
    try:
        wait_for_clients(loop, server, 1)
        two = make_frame(2, seed=5, all_tracked=True)
        loop.call(server.send, two)
        reports = client.reports(2 * N_JOINTS)
        check_reports(two, reports[:N_JOINTS], 0, "Tracker0")
        check_reports(two, reports[N_JOINTS:], 1, "Tracker1")
        # The first person leaves; a newcomer takes the free device Tracker0, the second keeps Tracker1.
        ids = np.array([two.user_ids[1], 9999])
        later = Frame.from_arrays("n", two.timestamp + 1, 43, ids, two.positions[::-1], two.rotations[::-1],
                                  two.position_confidence, two.rotation_confidence)
        loop.call(server.send, later)
        devices = [r[0] for r in client.reports(2 * N_JOINTS)]
        assert devices == ["Tracker1"] * N_JOINTS + ["Tracker0"] * N_JOINTS
    finally:
        client.close()


def test_confidence_device_sends_48_channels(loop, server) -> None:
    client = Client.tcp(server.port)
    try:
        wait_for_clients(loop, server, 1)
        frame = make_frame(1, seed=9)
        loop.call(server.send, frame)
        for _ in range(200):
            _, device, kind, payload, _ = client.message()
            if kind == "vrpn_Analog Channel":
                break
        values = struct.unpack(f">{len(payload) // 8}d", payload)
        assert device == "Confidence0" and values[0] == 2 * N_JOINTS == len(values) - 1
        expected = np.concatenate((frame.position_confidence[0], frame.rotation_confidence[0]))
        np.testing.assert_array_equal(values[1:], expected)
    finally:
        client.close()


def test_unity_axes_convert_positions_and_rotations() -> None:
    frame = make_frame(1, seed=2, all_tracked=True)
    data = VrpnAdapter(axes="unity").encode(frame)
    first = struct.unpack(">ii3d4d", data[24:88])
    unity = AXES["unity"]
    np.testing.assert_allclose(first[2:5], unity.positions(frame.positions[0, 0]))
    np.testing.assert_allclose(first[5:], unity.rotations(frame.rotations[0, 0]))
    x, y, z = frame.positions[0, 0]
    assert first[2:5] == pytest.approx((x, y, -z))


def test_several_clients_one_vanishing_and_one_stalled_cost_the_others_nothing(loop, server) -> None:
    readers = [Client.tcp(server.port), Client.lob(server.port)]
    vanishing = Client.tcp(server.port)
    stalled = Client.tcp(server.port)  # connected, never reads
    stalled.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    frame = make_frame(8, seed=8, all_tracked=True)
    pool = ThreadPoolExecutor(len(readers))
    try:
        wait_for_clients(loop, server, 4)
        counts = [pool.submit(count_reports_until_quiet, c) for c in readers]
        frames = 0
        # Until the stalled client's socket buffers are full and the server skips it, and a while longer.
        while frames < 30 or (server.lagging.count < 10 and frames < 1000):
            if frames == 10:
                vanishing.sock.close()  # gone without a word, mid-stream
            loop.call(server.send, frame)
            frames += 1
            loop.settle(0.002)
        assert [c.result(WAIT_S) for c in counts] == [frames * 8 * N_JOINTS] * len(readers)
        wait_for_clients(loop, server, 3)
        assert server.lagging.count > 0, "the stalled client must have been skipped, not waited for"
    finally:
        pool.shutdown(wait=False, cancel_futures=True)
        for client in [*readers, vanishing, stalled]:
            client.close()


def count_reports_until_quiet(client: Client, quiet_s: float = 0.5) -> int:
    client.sock.settimeout(quiet_s)
    count = 0
    for _ in range(100_000):
        try:
            count += client.message()[2] == "vrpn_Tracker Pos_Quat"
        except TimeoutError:
            break
    return count


def test_a_client_sending_garbage_is_dropped_and_others_carry_on(loop, server) -> None:
    bad = socket.create_connection(("127.0.0.1", server.port), timeout=WAIT_S)
    good = Client.tcp(server.port)
    try:
        bad.sendall(b"GET / HTTP/1.1\r\n\r\n" + b"x" * 20)
        assert bad.recv(24) == COOKIE
        bad.settimeout(WAIT_S)
        while bad.recv(65536):
            pass  # until the server closes it
        wait_for_clients(loop, server, 1)
        frame = make_frame(1, seed=1)
        loop.call(server.send, frame)
        check_reports(frame, good.reports(int((frame.position_confidence[0] > 0).sum())))
        assert server.protocol_errors.count == 1
    finally:
        bad.close()
        good.close()


def test_port_in_use_is_a_clear_error_at_open(loop, server) -> None:
    other = VrpnAdapter(port=server.port)
    with pytest.raises(AdapterError, match=rf"cannot listen on 127.0.0.1:{server.port} \(TCP\).*another port"):
        loop.call(other.open)


def test_bad_host_is_a_clear_error_at_open(loop) -> None:
    with pytest.raises(AdapterError, match="cannot resolve host 'no such host!'"):
        loop.call(VrpnAdapter(host="no such host!").open)


def test_open_outside_an_event_loop_says_so() -> None:
    with pytest.raises(AdapterError, match="inside the running asyncio event loop"):
        VrpnAdapter(port=0).open()


@pytest.mark.parametrize(("options", "fragment"), [
    ({"devices": "Tracker"}, "must contain {}"),
    ({"devices": "T@{}"}, "without '@'"),
    ({"max_people": 0}, "max_people=0"),
    ({"axes": "sideways"}, "unknown axes 'sideways'"),
    ({"analog": "Tracker{}"}, "must differ"),
])
def test_bad_options_are_rejected_when_built(options: dict, fragment: str) -> None:
    with pytest.raises(AdapterError, match=fragment):
        VrpnAdapter(**options)


@pytest.mark.peer
def test_real_vrpn_client_prints_our_tracker(loop, server) -> None:
    binary = shutil.which("vrpn_print_devices")
    if binary is None:
        pytest.skip("no VRPN client binary (vrpn_print_devices) on the PATH")
    proc = subprocess.Popen([binary, f"Tracker0@tcp://127.0.0.1:{server.port}"], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    try:
        frame = make_frame(1, seed=4, all_tracked=True)
        for _ in range(50):
            loop.call(server.send, frame)
            loop.settle(0.05)
    finally:
        proc.terminate()
        out, _ = proc.communicate(timeout=WAIT_S)
    assert "Tracker0" in out and "sensor" in out.lower()
