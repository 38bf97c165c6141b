"""NiTE 2 user tracker output -> canonical frames: the one pure step between NiTE and wamt.

Input objects follow NiTE 2's documented types (``NiteUserData``: id, state, skeleton with
``state`` and 15 ``NiteSkeletonJoint`` s of position in millimetres, positionConfidence, orientation
x, y, z, w and orientationConfidence, in ``NiteJointType`` order). NiTE's coordinates are OpenNI's
(right-handed, Y up, +Z into the scene), the sensor frame of a cell. NiTE's orientation identity is
the T-pose facing the sensor (towards -Z), so rotations are turned half a turn about +Y into the
canonical rest pose, which faces +Z.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .. import quaternion as quat
from ..joint_maps import NITE2, convert
from ..pose import Frame

__all__ = ["NiteUsers", "nite_users_to_frame", "SKELETON_TRACKED", "USER_NEW", "USER_LOST"]

#: NiteSkeletonState NITE_SKELETON_TRACKED; NiteUserState NEW and LOST (a bit field in NiTE).
SKELETON_TRACKED = 2
USER_NEW = 3
USER_LOST = 4
_N_NITE_JOINTS = 15
#: Canonical rest = NiTE identity turned half a turn about +Y: q_canonical = q_nite * _FACE_AWAY.
_FACE_AWAY = np.array([0.0, 1.0, 0.0, 0.0])


@dataclass(frozen=True)
class NiteUsers:
    """The frame of the users NiTE tracks a skeleton for, and the ids that appeared and left."""

    frame: Frame
    appeared: tuple[int, ...]
    lost: tuple[int, ...]


def _joint_arrays(users: Sequence[Any]) -> tuple[np.ndarray, ...]:
    # NiTE hands out ctypes structures; copying 15 fields per user is the boundary's only loop.
    joints = [u.skeleton.joints for u in users]
    pos = np.array([[(j.position.x, j.position.y, j.position.z) for j in js] for js in joints], dtype=np.float64)
    rot = np.array([[(j.orientation.x, j.orientation.y, j.orientation.z, j.orientation.w) for j in js]
                    for js in joints], dtype=np.float64)
    pconf = np.array([[j.positionConfidence for j in js] for js in joints], dtype=np.float64)
    rconf = np.array([[j.orientationConfidence for j in js] for js in joints], dtype=np.float64)
    shape = (len(users), _N_NITE_JOINTS)
    return (pos.reshape(shape + (3,)), rot.reshape(shape + (4,)), pconf.reshape(shape), rconf.reshape(shape))


def nite_users_to_frame(cell: str, timestamp: float, sequence: int, users: Sequence[Any]) -> NiteUsers:
    """Convert one NiTE user tracker frame's users; only users with a tracked skeleton become poses."""
    appeared = tuple(int(u.id) for u in users if u.state == USER_NEW)
    lost = tuple(int(u.id) for u in users if u.state == USER_LOST)
    tracked = [u for u in users if u.state != USER_LOST and u.skeleton.state == SKELETON_TRACKED]
    if not tracked:
        return NiteUsers(Frame.empty(cell, timestamp, sequence), appeared, lost)
    pos_mm, rot, pconf, rconf = _joint_arrays(tracked)
    # A zero quaternion is NiTE's "no orientation": not a rotation at all.
    rconf = np.where(np.linalg.norm(rot, axis=-1) > 0.5, rconf, 0.0)
    positions = convert(NITE2, pos_mm / 1000.0, None, pconf)
    rotations = convert(NITE2, pos_mm / 1000.0, quat.multiply(rot, _FACE_AWAY), rconf)
    frame = Frame.from_arrays(
        cell, timestamp, sequence, np.array([int(u.id) for u in tracked], dtype=np.int64),
        positions.positions, rotations.rotations, positions.confidence, rotations.rotation_confidence,
    )
    return NiteUsers(frame, appeared, lost)
