"""Links over real ZeroMQ sockets on loopback: frames up, state down, and everything a bad peer can do."""

from __future__ import annotations

import asyncio
import logging
import os
import socket
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import pytest
import zmq
import zmq.asyncio

from frames import make_frame
from wamt.errors import WamtError
from wamt.link import FRAME, STATE, Downlink, Keys, Uplink
from wamt.pose import Frame
from wamt.wire import encode_frame

STATE_BYTES = b'{"example": "state"}'


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


async def until(condition: Callable[[], bool], timeout_s: float = 10.0) -> float:
    """Seconds until ``condition`` held; fails after ``timeout_s``."""
    loop = asyncio.get_running_loop()
    start = loop.time()
    while not condition():
        if loop.time() - start > timeout_s:
            raise AssertionError(f"condition not met within {timeout_s} s")
        await asyncio.sleep(0.01)
    return loop.time() - start


class Parent:
    """A Downlink streaming into a list, with the given state to hand down."""

    def __init__(self, context: zmq.asyncio.Context, port: int, children=("child",), keys: Keys | None = None):
        self.link = Downlink(context, "parent", ("127.0.0.1", port), children, keys)
        self.frames: list[Frame] = []

    async def __aenter__(self) -> Parent:
        # ZeroMQ closes sockets in its I/O thread: a port just closed in this process may still be held.
        for _ in range(40):
            try:
                self.link.open()
                break
            except WamtError:
                await asyncio.sleep(0.05)
        else:
            raise AssertionError("could not listen again on the port")
        self.link.set_state(STATE_BYTES)
        self.task = asyncio.ensure_future(self.link.stream(self.frames.append))
        return self

    async def __aexit__(self, *exc) -> None:
        self.task.cancel()
        await asyncio.gather(self.task, return_exceptions=True)
        self.link.close()


async def with_child(context, port, keys=None, name="child"):
    child = Uplink(context, name, ("127.0.0.1", port), keys)
    states: list[bytes] = []
    task = asyncio.ensure_future(child.run(states.append))
    return child, states, task


async def stop(child: Uplink, task: asyncio.Future) -> None:
    task.cancel()
    await asyncio.gather(task, return_exceptions=True)
    child.close()


def frame(seq: int, cell: str = "child", users: int = 1) -> Frame:
    return make_frame(users, sequence=seq, cell=cell)


@pytest.fixture
def context():
    ctx = zmq.asyncio.Context()
    yield ctx
    ctx.destroy(linger=0)


def test_frames_go_up_and_the_state_comes_down(context):
    async def scenario():
        port = free_port()
        async with Parent(context, port) as parent:
            child, states, task = await with_child(context, port)
            await until(lambda: states == [STATE_BYTES])
            # One at a time: the link keeps only the newest frame when the parent falls behind, which
            # a busy machine could make it do here.
            for seq in range(1, 6):
                child.send(frame(seq))
                await until(lambda seq=seq: len(parent.frames) == seq)
            await stop(child, task)
        assert [f.sequence for f in parent.frames] == [1, 2, 3, 4, 5]
        assert all(f.cell == "child" and f.n_users == 1 for f in parent.frames)

    asyncio.run(scenario())


def test_skeleton_profiles_come_down_to_the_child_they_are_for(context):
    async def scenario():
        port = free_port()
        async with Parent(context, port, children=("child", "other")) as parent:
            child = Uplink(context, "child", ("127.0.0.1", port), None)
            profiles: list[bytes] = []
            task = asyncio.ensure_future(child.run(lambda _: None, profiles.append))
            # The parent knows a child once it has heard from it.
            await until(lambda: child.has_state)
            parent.link.send_profiles("other", b"not yours")
            parent.link.send_profiles("child", b"yours")
            await until(lambda: profiles == [b"yours"])
            await stop(child, task)

    asyncio.run(scenario())


async def raw_child(context, port: int, name: bytes = b"child") -> zmq.asyncio.Socket:
    sock = context.socket(zmq.DEALER)
    sock.routing_id = name
    sock.linger = 0
    sock.connect(f"tcp://127.0.0.1:{port}")
    return sock


def test_bad_late_and_duplicate_messages_are_dropped_and_the_link_stays_up(context, caplog):
    async def scenario():
        port = free_port()
        session, other = os.urandom(8), os.urandom(8)
        async with Parent(context, port) as parent:
            sock = await raw_child(context, port)
            good = encode_frame(frame(5))
            sends = [
                FRAME + session + good,
                b"garbage",
                FRAME + session + good[:-3],  # truncated
                FRAME + session + encode_frame(frame(3)),  # late
                FRAME + session + good,  # duplicate
                FRAME + session + encode_frame(frame(6, cell="someone-else")),  # impostor
                FRAME + session + encode_frame(frame(6)),
                FRAME + other + encode_frame(frame(1)),  # a restarted child: new session
            ]
            for message in sends:
                await sock.send(message)
                await asyncio.sleep(0.02)
            await until(lambda: len(parent.frames) == 3)
            assert (await sock.recv()) == STATE + STATE_BYTES
            sock.close()
        assert [f.sequence for f in parent.frames] == [5, 6, 1]
        assert parent.link.stats.late == 2 and parent.link.stats.refused == 3

    with caplog.at_level(logging.WARNING, logger="wamt.link"):
        asyncio.run(scenario())
    assert "dropped a message" in caplog.text and "malformed" in caplog.text


def test_a_peer_that_is_not_a_child_is_refused(context, caplog):
    async def scenario():
        port = free_port()
        async with Parent(context, port) as parent:
            sock = await raw_child(context, port, b"stranger")
            await sock.send(FRAME + os.urandom(8) + encode_frame(frame(1, cell="stranger")))
            await until(lambda: parent.link.stats.refused == 1)
            sock.close()
        assert parent.frames == []

    with caplog.at_level(logging.WARNING, logger="wamt.link"):
        asyncio.run(scenario())
    assert "unknown peer" in caplog.text


def test_a_restarted_parent_is_reached_again_within_a_second(context):
    async def scenario():
        port = free_port()
        child, states, task = await with_child(context, port)
        async with Parent(context, port) as parent:
            await until(lambda: len(states) == 1)
            child.send(frame(1))
            await until(lambda: len(parent.frames) == 1)
        async with Parent(context, port) as parent:
            loop = asyncio.get_running_loop()
            back = loop.time()
            seq = 2
            while not parent.frames and loop.time() - back < 3.0:
                child.send(frame(seq))
                seq += 1
                await asyncio.sleep(1 / 60)
            recovered = loop.time() - back
        await stop(child, task)
        assert parent.frames, "the child never reached the restarted parent"
        assert recovered < 1.0
        # The new parent does not know the child's session: it sends the state again.
        assert len(states) == 2

    asyncio.run(scenario())


def test_a_link_without_parent_keeps_only_the_newest_frame(context):
    async def scenario():
        child = Uplink(context, "child", ("127.0.0.1", free_port()), None)
        for seq in range(1, 1001):
            child.send(frame(seq))
        child.close()
        return child.stats

    stats = asyncio.run(scenario())
    assert stats.sent == 0 and stats.replaced == 999


def make_keys(directory: Path, *names: str) -> None:
    cmd = [sys.executable, "-m", "wamt.cli", "keys", "--dir", str(directory), *names]
    subprocess.run(cmd, check=True, timeout=30, capture_output=True)


def test_curve_admits_the_right_key_and_refuses_a_wrong_one(context, tmp_path, caplog):
    make_keys(tmp_path / "tree", "parent", "child")
    make_keys(tmp_path / "rogue", "child")

    async def scenario():
        port = free_port()
        parent_keys = Keys.from_dir(tmp_path / "tree", "parent", ("child",))
        async with Parent(context, port, keys=parent_keys) as parent:
            rogue_pair = Keys.from_dir(tmp_path / "rogue", "child", ())
            # The rogue knows the parent's public key but has a key pair of its own making.
            rogue_keys = Keys(rogue_pair.public, rogue_pair.secret, frozenset({parent_keys.public}))
            rogue, rogue_states, rogue_task = await with_child(context, port, rogue_keys)
            for seq in range(1, 20):
                rogue.send(frame(seq))
                await asyncio.sleep(0.02)
            await stop(rogue, rogue_task)
            assert parent.frames == [] and rogue_states == []
            child_keys = Keys.from_dir(tmp_path / "tree", "child", ("parent",))
            good, states, task = await with_child(context, port, child_keys)
            await until(lambda: states == [STATE_BYTES])
            good.send(frame(1))
            await until(lambda: len(parent.frames) == 1)
            await stop(good, task)

    with caplog.at_level(logging.WARNING, logger="wamt.link"):
        asyncio.run(scenario())
    assert "unknown CURVE key" in caplog.text


def test_keys_refuses_to_overwrite_a_key(tmp_path):
    make_keys(tmp_path, "root")
    cmd = [sys.executable, "-m", "wamt.cli", "keys", "--dir", str(tmp_path), "root"]
    result = subprocess.run(cmd, timeout=30, capture_output=True, text=True)
    assert result.returncode == 2 and "already exists" in result.stderr
    assert (tmp_path / "root.key_secret").stat().st_mode & 0o077 == 0
