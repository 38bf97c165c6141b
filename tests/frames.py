"""Realistic fused frames for adapter tests: posed skeletons spread over a large floor."""

from __future__ import annotations

import asyncio
import json
import math
import threading
from collections.abc import Callable

import numpy as np
import pytest

from wamt import quaternion as q
from wamt.joints import N_JOINTS, PARENTS, REST_OFFSETS_M, joint_index
from wamt.pose import Frame

__all__ = [
    "make_frame", "make_worst_case_frame", "FRAME_TIME", "decode", "reassemble", "as_array",
]

#: A fixed moment in the past (2023-11-14), so receivers that honour OSC timetags act at once.
FRAME_TIME = 1_700_000_000.125

# Joints a depth sensor most often loses: extremities, occluded first.
_OFTEN_LOST = tuple(
    joint_index(n) for n in ("left_fingertip", "right_fingertip", "left_foot", "right_foot", "head")
)


def _parents_first() -> list[int]:
    order: list[int] = []
    while len(order) < N_JOINTS:
        order += [j for j in range(N_JOINTS) if j not in order and (PARENTS[j] < 0 or PARENTS[j] in order)]
    return order


_ORDER = _parents_first()


def _pose(rng: np.random.Generator, root: np.ndarray, yaw_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """Positions and global rotations of one person: the rest pose turned by yaw, joints bent a little."""
    bends = rng.normal(0.0, 15.0, size=(N_JOINTS, 3))
    local = q.from_yaw_pitch_roll(bends)
    positions = np.zeros((N_JOINTS, 3))
    rotations = np.zeros((N_JOINTS, 4))
    for j in _ORDER:
        parent = PARENTS[j]
        if parent < 0:
            rotations[j] = q.multiply(q.from_yaw_pitch_roll(np.array([yaw_deg, 0.0, 0.0])), local[j])
            positions[j] = root
        else:
            rotations[j] = q.multiply(rotations[parent], local[j])
            positions[j] = positions[parent] + q.rotate(rotations[parent], REST_OFFSETS_M[j])
    return positions, rotations


def make_frame(
    n_users: int,
    seed: int = 0,
    timestamp: float = FRAME_TIME,
    sequence: int = 42,
    cell: str = "node-a",
    all_tracked: bool = False,
) -> Frame:
    """A fused frame of ``n_users`` people on a 30 m x 30 m floor, each missing a few joints.

    Every person loses one to three of the joints sensors drop most; one joint in three
    of the others has a tracked position but an untracked rotation. ``all_tracked`` keeps every joint.
    """
    rng = np.random.default_rng(seed)
    ids = np.sort(rng.choice(np.arange(1, 5000), size=n_users, replace=False)).astype(np.int64)
    positions = np.zeros((n_users, N_JOINTS, 3))
    rotations = np.zeros((n_users, N_JOINTS, 4))
    pconf = rng.choice([0.5, 1.0], size=(n_users, N_JOINTS))
    rconf = pconf.copy()
    for u in range(n_users):
        root = np.array([rng.uniform(-15, 15), rng.uniform(0.9, 1.1), rng.uniform(-15, 15)])
        positions[u], rotations[u] = _pose(rng, root, rng.uniform(-180, 180))
        if all_tracked:
            continue
        lost = rng.choice(_OFTEN_LOST, size=rng.integers(1, 4), replace=False)
        pconf[u, lost] = 0.0
        rconf[u, lost] = 0.0
        rconf[u, rng.random(N_JOINTS) < 1 / 3] = 0.0
    return Frame.from_arrays(cell, timestamp, sequence, ids, positions, rotations, pconf, rconf)


def make_worst_case_frame(
    n_users: int,
    seed: int = 0,
    timestamp: float = FRAME_TIME,
    sequence: int = 2_000_000_123,
    cell: str = "node-with-a-rather-long-name",
) -> Frame:
    """The longest text a frame can need: every joint tracked, every number as wide as it gets.

    Positions are negative with two integer digits and many decimals, every quaternion
    component is negative and non-round, confidences are 0.37; user ids are wide too.
    """
    rng = np.random.default_rng(seed)
    ids = np.arange(n_users, dtype=np.int64) - 9_000_000_000_000_000_000
    positions = -rng.uniform(10.0, 99.0, size=(n_users, N_JOINTS, 3)) - 0.000123
    rotations = -np.abs(rng.normal(0.5, 0.05, size=(n_users, N_JOINTS, 4))) - 0.0000123
    rotations /= np.linalg.norm(rotations, axis=-1, keepdims=True)
    conf = np.full((n_users, N_JOINTS), 0.37)
    return Frame.from_arrays(cell, timestamp, sequence, ids, positions, rotations, conf, conf)


# Reading the udp-json stream back, as a receiver would.


def _reject_constant(name: str) -> None:
    raise ValueError(f"non-standard JSON constant {name}")


def decode(datagram: bytes) -> dict:
    """Parse strictly: UTF-8, and NaN/Infinity are errors rather than floats."""
    return json.loads(datagram.decode("utf-8"), parse_constant=_reject_constant)


def reassemble(documents: list[dict]) -> dict[tuple[str, int], dict]:
    """Per (node, frame): header fields and, per person id, the joint arrays in joint order. Every frame
    must be whole but each node's newest, which a receiving window may have closed on mid-frame: that one
    is left out if a part is missing."""
    frames: dict[tuple[str, int], list[dict]] = {}
    newest: dict[str, int] = {}
    for doc in documents:
        frames.setdefault((doc["node"], doc["frame"]), []).append(doc)
        newest[doc["node"]] = max(newest.get(doc["node"], doc["frame"]), doc["frame"])
    result = {}
    for key, docs in frames.items():
        docs.sort(key=lambda d: d["part"][0])
        count = docs[0]["part"][1]
        whole = [d["part"] for d in docs] == [[k, count] for k in range(count)]
        if not whole and key[1] == newest[key[0]]:
            continue
        assert whole, f"frame {key}: parts {[d['part'] for d in docs]} of {count}"
        people: dict[int, dict[str, list]] = {}
        for doc in docs:
            for obj in doc["people"]:
                person = people.setdefault(obj["id"], {"next": 0, "position": [], "rotation": [],
                                                      "confidence": [], "rotation_confidence": []})
                first, n = obj["joints"]
                assert first == person["next"], "joint ranges of one person must be consecutive"
                person["next"] = first + n
                assert len(obj["position"]) == 3 * n and len(obj["rotation"]) == 4 * n
                assert len(obj["confidence"]) == n == len(obj["rotation_confidence"])
                for field in ("position", "rotation", "confidence", "rotation_confidence"):
                    person[field] += obj[field]
        assert all(p["next"] == N_JOINTS for p in people.values())
        result[key] = {"time": docs[0]["time"], "users": docs[0]["users"], "people": people}
    return result


def as_array(values: list, width: int) -> np.ndarray:
    return np.array([math.nan if v is None else v for v in values], dtype=np.float64).reshape(-1, width)


class LoopThread:
    """An asyncio event loop in a thread, for server adapters driven by plain blocking test clients."""

    def __init__(self) -> None:
        self.loop = asyncio.new_event_loop()
        self._thread = threading.Thread(target=self.loop.run_forever, daemon=True)
        self._thread.start()

    def call(self, fn, *args, timeout_s: float = 5.0):
        """Run fn(*args) on the loop (where adapters must be opened and fed) and return its result."""
        async def run():
            return fn(*args)
        return asyncio.run_coroutine_threadsafe(run(), self.loop).result(timeout_s)

    def settle(self, seconds: float = 0.05) -> None:
        """Let the loop process pending I/O for a moment."""
        asyncio.run_coroutine_threadsafe(asyncio.sleep(seconds), self.loop).result(seconds + 5.0)

    def wait_until(self, condition: Callable[[], bool], failure: Callable[[], str], rounds: int = 200) -> None:
        """Let the loop run, 20 ms at a time, until ``condition()`` holds; after ``rounds`` of it, fail the
        test with ``failure()``."""
        for _ in range(rounds):
            if condition():
                return
            self.settle(0.02)
        pytest.fail(failure())

    def close(self) -> None:
        self.loop.call_soon_threadsafe(self.loop.stop)
        self._thread.join(timeout=5.0)
        self.loop.close()
