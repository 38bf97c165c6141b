"""The one person an avatar protocol (VMC, VRChat, VMT) drives, and its pose in Unity's terms.

Avatar protocols carry a single body. The adapter follows one global person id for as long as
that person is in the frames, and picks the ``person``-th person of the frame (frame order) again
only when the followed one has gone, so the avatar does not jump between people.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from wamt import quaternion as q
from wamt.errors import AdapterError
from wamt.pose import Frame

from .axes import UNITY, UNITY_REST_TURN

__all__ = ["PersonPicker", "UnityPose", "unity_pose"]


class PersonPicker:
    """Chooses the user index of the followed person in each frame, or None when nobody fits."""

    def __init__(self, adapter: str, person: int) -> None:
        if person < 0:
            raise AdapterError(f"{adapter}: person={person} must be >= 0 (0 is the first person of a frame)")
        self._person = person
        self._followed: int | None = None

    def pick(self, frame: Frame) -> int | None:
        ids = frame.user_ids
        if self._followed is not None:
            found = np.flatnonzero(ids == self._followed)
            if found.size:
                return int(found[0])
        if self._person >= ids.shape[0]:
            self._followed = None
            return None
        self._followed = int(ids[self._person])
        return self._person


@dataclass(frozen=True, eq=False)
class UnityPose:
    """One person in Unity's frame. positions: (joints, 3) metres, left-handed, Y up.

    rotations: (joints, 4) quaternions (x, y, z, w) relative to a Unity humanoid's T-pose (facing
    Unity's +Z); NaN where the frame does not track the value.
    """

    positions: np.ndarray
    rotations: np.ndarray


def unity_pose(frame: Frame, user: int) -> UnityPose:
    """The pose of user ``user`` of the frame as a Unity avatar would hold it."""
    rotations = q.multiply(UNITY.rotations(frame.rotations[user]), UNITY_REST_TURN)
    return UnityPose(UNITY.positions(frame.positions[user]), rotations)
