"""VMT (Virtual Motion Tracker for SteamVR): the body trackers of one avatar as virtual trackers.

One ``/VMT/Room/Unity`` message per tracked joint: int index, int enable (1: tracker), float
time offset (0), then position x y z (metres) and rotation qx qy qz qw, in Unity's frame relative
to the humanoid T-pose. Specified in docs/vrchat.md (section VMT).
"""

from __future__ import annotations

import numpy as np

from wamt.joints import joint_index
from wamt.pose import Frame

from .avatar import PersonPicker, unity_pose
from .osc_packing import bundle, element_head, pack_format
from .vrchat import TRACKERS

__all__ = ["VmtEncoder", "DEFAULT_PORT", "JOINTS"]

DEFAULT_PORT = 39570

#: Joint of each VMT tracker index 0..7: VRChat's body trackers in their order (no head: the HMD is it).
JOINTS: tuple[str, ...] = tuple(joint for tracker, joint in TRACKERS if tracker != "head")

_JOINTS = np.array([joint_index(j) for j in JOINTS])
_HEAD = element_head("/VMT/Room/Unity", "ii" + "f" * 8)
_ARGS = pack_format("iif7f")
_ENABLE_TRACKER = 1


class VmtEncoder:
    """Turns frames into one bundle each, a message per tracker whose pose the frame tracks."""

    def __init__(self, person: int = 0) -> None:
        self._picker = PersonPicker("osc:profile=vmt", person)

    def encode(self, frame: Frame) -> list[bytes]:
        user = self._picker.pick(frame)
        elements: list[bytes] = []
        if user is not None:
            pose = unity_pose(frame, user)
            values = np.concatenate((pose.positions[_JOINTS], pose.rotations[_JOINTS]), axis=-1)
            for index in np.flatnonzero(np.isfinite(values).all(axis=-1)).tolist():
                elements.append(_HEAD + _ARGS.pack(index, _ENABLE_TRACKER, 0.0, *values[index]))
        return [bundle(frame.timestamp, elements)]
