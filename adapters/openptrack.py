"""OpenPTrack's UDP JSON messages, so that existing OpenPTrack clients read wamt's people.

Pose tracks (``pose_tracks``: id, height, orientation, age and named joints with x, y, z and
confidence) in OpenPTrack's world frame (ROS: right-handed, Z up, metres), and a heartbeat
(``frame_id: "heartbeat"``, ``alive_IDs``, ``max_ID``) every 0.25 s of frame time. Unlike
OpenPTrack itself: one complete JSON document per datagram of at most 1472 bytes, numbers only
(no "nan"), every joint always present (confidence 0 when untracked). Specified in docs/openptrack.md.
"""

from __future__ import annotations

import json
import math

import numpy as np

from wamt.errors import AdapterError
from wamt.joints import joint_index
from wamt.pose import Frame
from wamt.quaternion import rotate

from .axes import AXES

__all__ = ["OpenPTrackEncoder", "JOINTS", "HEARTBEAT_PERIOD_S", "DEFAULT_PORT", "MAX_DATAGRAM"]

DEFAULT_PORT = 21234
MAX_DATAGRAM = 1472
HEARTBEAT_PERIOD_S = 0.25

#: OpenPTrack's joint names and the canonical joint each one reads.
JOINTS: tuple[tuple[str, str], ...] = (
    ("HEAD", "head"),
    ("NECK", "neck"),
    ("RIGHT_SHOULDER", "right_shoulder"),
    ("RIGHT_ELBOW", "right_elbow"),
    ("RIGHT_WRIST", "right_wrist"),
    ("LEFT_SHOULDER", "left_shoulder"),
    ("LEFT_ELBOW", "left_elbow"),
    ("LEFT_WRIST", "left_wrist"),
    ("RIGHT_HIP", "right_hip"),
    ("RIGHT_KNEE", "right_knee"),
    ("RIGHT_ANKLE", "right_ankle"),
    ("LEFT_HIP", "left_hip"),
    ("LEFT_KNEE", "left_knee"),
    ("LEFT_ANKLE", "left_ankle"),
    ("CHEST", "torso"),
)
_INDEX = np.array([joint_index(j) for _, j in JOINTS])
_WAIST = joint_index("waist")
_Z_UP = AXES["z-up"]
_FORWARD = np.array([0.0, 0.0, 1.0])
_COMPACT = {"separators": (",", ":"), "allow_nan": False}


def _header(seq: int, timestamp: float, frame_id: str) -> dict:
    sec = math.floor(timestamp)
    return {"seq": seq, "stamp": {"sec": sec, "nsec": min(999_999_999, round((timestamp - sec) * 1e9))},
            "frame_id": frame_id}


def _orientation_rad(frame: Frame, user: int) -> float:
    """Heading of the waist about OpenPTrack's Z axis (0 facing +X), or 0 when not tracked."""
    forward = _Z_UP.positions(rotate(frame.rotations[user, _WAIST], _FORWARD))
    return 0.0 if not np.isfinite(forward).all() else round(math.atan2(forward[1], forward[0]), 4)


class OpenPTrackEncoder:
    """Turns frames into pose-track datagrams, with a heartbeat datagram every 0.25 s of frame time."""

    def __init__(self) -> None:
        self._first_seen: dict[int, float] = {}
        self._next_heartbeat = -math.inf
        self._heartbeats = 0
        self._max_id = 0

    def encode(self, frame: Frame) -> list[bytes]:
        ids = frame.user_ids.tolist()
        self._first_seen = {i: self._first_seen.get(i, frame.timestamp) for i in ids}
        self._max_id = max([self._max_id, *ids])
        header = json.dumps(_header(frame.sequence, frame.timestamp, "world"), **_COMPACT)
        tracks = [json.dumps(self._track(frame, u, i), **_COMPACT) for u, i in enumerate(ids)]
        datagrams = _pack(header, tracks)
        if frame.timestamp >= self._next_heartbeat:
            datagrams.append(self._heartbeat(frame.timestamp, ids))
            # On a fixed grid of frame time, restarted after a pause, so beats do not drift.
            late = frame.timestamp >= self._next_heartbeat + HEARTBEAT_PERIOD_S
            self._next_heartbeat = (frame.timestamp if late else self._next_heartbeat) + HEARTBEAT_PERIOD_S
        return datagrams

    def _track(self, frame: Frame, user: int, user_id: int) -> dict:
        positions = np.round(_Z_UP.positions(frame.positions[user, _INDEX]), 3)
        confidence = np.round(frame.position_confidence[user, _INDEX], 2)
        tracked = confidence > 0
        # Untracked joints are sent at the origin with confidence 0 rather than dropped or NaN.
        positions = np.where(tracked[:, None], positions, 0.0).tolist()
        heights = frame.positions[user, frame.position_confidence[user] > 0, 1]
        return {
            "id": user_id,
            "height": round(float(heights.max()), 3) if heights.size else 0.0,
            "orientation": _orientation_rad(frame, user),
            "age": round(frame.timestamp - self._first_seen[user_id], 3),
            "joints": {
                name: {"x": p[0], "y": p[1], "z": p[2], "confidence": c}
                for (name, _), p, c in zip(JOINTS, positions, confidence.tolist())
            },
        }

    def _heartbeat(self, timestamp: float, ids: list[int]) -> bytes:
        doc = {"header": _header(self._heartbeats, timestamp, "heartbeat"), "alive_IDs": ids,
               "max_ID": self._max_id}
        self._heartbeats += 1
        return json.dumps(doc, **_COMPACT).encode("ascii")


def _pack(header: str, tracks: list[str]) -> list[bytes]:
    """Greedily pack tracks into documents '{"header":...,"pose_tracks":[...]}' of <= MAX_DATAGRAM bytes."""
    start = f'{{"header":{header},"pose_tracks":['
    room = MAX_DATAGRAM - len(start) - len("]}")
    documents: list[list[str]] = [[]]
    used = 0
    for track in tracks:
        if len(track) > room:
            raise AdapterError(
                f"udp-json:profile=openptrack: a pose track of {len(track)} bytes cannot fit a datagram"
            )
        if documents[-1] and used + 1 + len(track) > room:
            documents.append([])
            used = 0
        used += len(track) + (1 if documents[-1] else 0)
        documents[-1].append(track)
    return [(start + ",".join(doc) + "]}").encode("ascii") for doc in documents]
