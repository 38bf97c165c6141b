"""VRChat's OSC trackers: eight body trackers and the head, for one avatar, as OSC bundles.

``/tracking/trackers/<1..8>/position`` and ``.../rotation`` and ``/tracking/trackers/head/...``,
three floats each: Unity world metres (left-handed, Y up) and Euler angles in degrees that Unity
applies in the order Z, X, Y. Specified in docs/vrchat.md.
"""

from __future__ import annotations

import numpy as np

from wamt import quaternion as q
from wamt.joints import joint_index
from wamt.pose import Frame

from .avatar import PersonPicker, unity_pose
from .osc_packing import bundle, element_head

__all__ = ["VrchatEncoder", "TRACKERS", "DEFAULT_PORT", "euler_zxy_degrees"]

DEFAULT_PORT = 9000

#: (tracker, canonical joint): VRChat's body trackers and the head used to align OSC space.
TRACKERS: tuple[tuple[str, str], ...] = (
    ("1", "waist"),
    ("2", "torso"),
    ("3", "left_ankle"),
    ("4", "right_ankle"),
    ("5", "left_knee"),
    ("6", "right_knee"),
    ("7", "left_elbow"),
    ("8", "right_elbow"),
    ("head", "head"),
)

_JOINTS = np.array([joint_index(j) for _, j in TRACKERS])
_HEADS = tuple(
    tuple(element_head(f"/tracking/trackers/{t}/{what}", "fff") for what in ("position", "rotation"))
    for t, _ in TRACKERS
)
_VALUE_BYTES = 3 * 4


def euler_zxy_degrees(rotations: np.ndarray) -> np.ndarray:
    """(..., 4) quaternions -> (..., 3) Euler angles (x, y, z) in degrees with R = Ry Rx Rz.

    This is Unity's convention (``Quaternion.Euler``): turn about Z, then X, then Y.
    """
    m = q.to_matrix(rotations)
    x = np.arcsin(np.clip(-m[..., 1, 2], -1.0, 1.0))
    y = np.arctan2(m[..., 0, 2], m[..., 2, 2])
    z = np.arctan2(m[..., 1, 0], m[..., 1, 1])
    return np.degrees(np.stack((x, y, z), axis=-1))


class VrchatEncoder:
    """Turns frames into one bundle each with the trackers the frame tracks for the followed person."""

    def __init__(self, person: int = 0) -> None:
        self._picker = PersonPicker("osc:profile=vrchat", person)

    def encode(self, frame: Frame) -> list[bytes]:
        user = self._picker.pick(frame)
        elements: list[bytes] = []
        if user is not None:
            pose = unity_pose(frame, user)
            positions = pose.positions[_JOINTS]
            angles = euler_zxy_degrees(pose.rotations[_JOINTS])
            for values, which in ((positions, 0), (angles, 1)):
                raw = values.astype(">f4").tobytes()
                tracked = np.flatnonzero(np.isfinite(values).all(axis=-1)).tolist()
                elements += [_HEADS[t][which] + raw[t * _VALUE_BYTES:(t + 1) * _VALUE_BYTES] for t in tracked]
        return [bundle(frame.timestamp, elements)]
