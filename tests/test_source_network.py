"""The network-fed cell: our JSON and OSC from real UDP sockets on 127.0.0.1, good and bad."""

from __future__ import annotations

import asyncio
import socket

import numpy as np
import pytest

from frames import make_frame, make_worst_case_frame
from wamt.adapters.osc import OscEncoder
from wamt.adapters.udp_json import encode_frame as json_datagrams
from wamt.errors import FrameError
from wamt.sources.json_input import decode_json_piece
from wamt.sources.network import NetworkCell, decode_piece
from wamt.sources.pieces import Reassembler


async def _exchange(cell: NetworkCell, datagrams: list[bytes], expect: int) -> list:
    """Send the datagrams to the cell over UDP and collect the frames it submits."""
    received: list = []
    task = asyncio.ensure_future(cell.stream(received.append))
    try:
        await asyncio.wait_for(cell.ready.wait(), 5)
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
            for data in datagrams:
                sock.sendto(data, cell.address)
                await asyncio.sleep(0.001)
        for _ in range(200):
            if len(received) >= expect:
                break
            await asyncio.sleep(0.01)
        await asyncio.sleep(0.05)
    finally:
        task.cancel()
        await asyncio.gather(task, return_exceptions=True)
    return received


def _run(cell: NetworkCell, datagrams: list[bytes], expect: int) -> list:
    return asyncio.run(_exchange(cell, datagrams, expect))


def _assert_same(got, sent, position_atol: float) -> None:
    np.testing.assert_array_equal(got.user_ids, sent.user_ids)
    np.testing.assert_allclose(got.positions, sent.positions, atol=position_atol)
    np.testing.assert_allclose(got.position_confidence, sent.position_confidence, atol=0.005)
    assert got.timestamp == pytest.approx(sent.timestamp, abs=1e-6)


def test_json_frames_split_over_datagrams_arrive_whole():
    sent = [make_frame(3, seed=1, sequence=5), make_worst_case_frame(2, sequence=6, cell="node-a")]
    datagrams = [d for f in sent for d in json_datagrams(f)]
    assert len(datagrams) > 2
    cell = NetworkCell("tracker", port=0)
    got = _run(cell, datagrams, expect=2)
    assert [f.cell for f in got] == ["tracker", "tracker"]
    for g, s in zip(got, sent):
        _assert_same(g, s, 0.0006)
    assert cell.drops.total == 0


def test_osc_frames_arrive_with_their_users_and_untracked_joints():
    sent = [make_frame(4, seed=2, sequence=9), make_frame(0, sequence=10)]
    datagrams = [b for f in sent for b in OscEncoder(max_bytes=4096).encode(f)]
    cell = NetworkCell("tracker", port=0)
    got = _run(cell, datagrams, expect=2)
    assert len(got) == 2 and got[1].is_empty
    _assert_same(got[0], sent[0], 1e-5)
    assert np.array_equal(np.isnan(got[0].positions), np.isnan(sent[0].positions))


BAD = {
    "garbage": b"\x00\x01hello",
    "not json": b"{not json",
    "nan": b'{"version":1,"node":"n","frame":1,"time":NaN,"users":0,"part":[0,1],"people":[]}',
    "wrong version": b'{"version":2,"node":"n","frame":1,"time":1,"users":0,"part":[0,1],"people":[]}',
    "short position": (b'{"version":1,"node":"n","frame":1,"time":1,"users":1,"part":[0,1],"people":[{"id":1,'
                       b'"joints":[0,1],"position":[1,2],"rotation":[0,0,0,1],"confidence":[1],'
                       b'"rotation_confidence":[1]}]}'),
    "confidence above 1": (b'{"version":1,"node":"n","frame":1,"time":1,"users":1,"part":[0,1],"people":[{"id":1,'
                           b'"joints":[0,1],"position":[1,2,3],"rotation":[0,0,0,1],"confidence":[7],'
                           b'"rotation_confidence":[1]}]}'),
    "truncated osc": b"#bundle\x00\x00\x00\x00\x00\x00\x00\x00\x01\x00\x00\x00\x40/wamt",
}


@pytest.mark.parametrize("name", sorted(BAD))
def test_bad_datagrams_are_refused_with_a_reason(name):
    with pytest.raises(FrameError):
        Reassembler("x").add(decode_piece(BAD[name]))


def test_bad_and_oversized_input_is_dropped_counted_and_the_cell_goes_on():
    good = make_frame(1, seed=3, sequence=1)
    datagrams = [*BAD.values(), b"{" + b" " * 2000 + b"}", *json_datagrams(good)]
    cell = NetworkCell("tracker", port=0)
    got = _run(cell, datagrams, expect=1)
    assert len(got) == 1
    _assert_same(got[0], good, 0.0006)
    assert cell.drops.counts["oversized"] == 1
    assert cell.drops.counts["malformed"] == len(BAD)


def test_a_flood_beyond_the_rate_limit_is_dropped_as_rate():
    cell = NetworkCell("tracker", port=0, max_datagrams_per_s=10)
    datagrams = [d for k in range(40) for d in json_datagrams(make_frame(0, sequence=k + 1))]
    got = _run(cell, datagrams, expect=10)
    assert 10 <= len(got) < 40
    assert cell.drops.counts["rate"] >= 40 - len(got) - 2


def test_lost_pieces_are_abandoned_and_late_pieces_ignored():
    cell = NetworkCell("tracker", port=0)
    parts = json_datagrams(make_worst_case_frame(2, sequence=100, cell="n"))
    later = json_datagrams(make_frame(1, sequence=101, cell="n"))
    assert cell.receive(parts[0], 0.0) is None
    assert cell.receive(later[0], 0.0) is not None
    assert cell.receive(parts[1], 0.0) is None
    assert cell.drops.counts["incomplete"] == 1 and cell.drops.counts["late"] == 1


def test_a_person_whose_joints_overflow_the_skeleton_is_refused():
    doc = (b'{"version":1,"node":"n","frame":1,"time":1,"users":1,"part":[0,1],"people":[{"id":1,'
           b'"joints":[23,2],"position":[1,2,3,4,5,6],"rotation":[0,0,0,1,0,0,0,1],"confidence":[1,1],'
           b'"rotation_confidence":[1,1]}]}')
    with pytest.raises(FrameError, match=r"joints\[1\]"):
        decode_json_piece(doc)
