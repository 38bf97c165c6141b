"""The VMC protocol (Virtual Motion Capture), performer side: one avatar as OSC bundles.

Every frame is one bundle, timetag = the frame time: ``/VMC/Ext/OK``, ``/VMC/Ext/T``,
``/VMC/Ext/Root/Pos`` and one ``/VMC/Ext/Bone/Pos`` per bone whose values the frame tracks.
Bones carry Unity ``HumanBodyBones`` names and **local** transforms: position and rotation
relative to the parent bone, rotations relative to the humanoid T-pose, in Unity's frame
(left-handed, Y up, metres). Specified in docs/vmc.md.
"""

from __future__ import annotations

import numpy as np

from wamt import quaternion as q
from wamt.joints import joint_index
from wamt.pose import Frame

from .avatar import PersonPicker, unity_pose
from .osc_packing import bundle, element_head, pack_format

__all__ = ["VmcEncoder", "BONES", "DEFAULT_PORT"]

DEFAULT_PORT = 39539

#: (HumanBodyBones name, canonical joint at the bone's origin, parent bone or None), parents first.
#: Chest and UpperChest are not driven: receivers keep them at rest, so Neck and the shoulders are
#: expressed relative to Spine.
BONES: tuple[tuple[str, str, str | None], ...] = (
    ("Hips", "waist", None),
    ("Spine", "torso", "Hips"),
    ("Neck", "neck", "Spine"),
    ("Head", "head", "Neck"),
    *(
        bone
        for side, Side in (("left", "Left"), ("right", "Right"))
        for bone in (
            (f"{Side}Shoulder", f"{side}_collar", "Spine"),
            (f"{Side}UpperArm", f"{side}_shoulder", f"{Side}Shoulder"),
            (f"{Side}LowerArm", f"{side}_elbow", f"{Side}UpperArm"),
            (f"{Side}Hand", f"{side}_wrist", f"{Side}LowerArm"),
            (f"{Side}UpperLeg", f"{side}_hip", "Hips"),
            (f"{Side}LowerLeg", f"{side}_knee", f"{Side}UpperLeg"),
            (f"{Side}Foot", f"{side}_ankle", f"{Side}LowerLeg"),
            (f"{Side}Toes", f"{side}_foot", f"{Side}Foot"),
        )
    ),
)

_NAMES = [name for name, _, _ in BONES]
#: (bones,) canonical joint of each bone and of its parent bone (-1: the avatar root).
_JOINTS = np.array([joint_index(j) for _, j, _ in BONES])
_PARENT_JOINTS = np.array([-1 if p is None else _JOINTS[_NAMES.index(p)] for _, _, p in BONES])

_OK = element_head("/VMC/Ext/OK", "iiii")
_OK_ARGS = pack_format("iiii")
_TIME = element_head("/VMC/Ext/T", "f")
_TIME_ARGS = pack_format("f")
_ROOT = element_head("/VMC/Ext/Root/Pos", "sfffffff", ("root",)) + pack_format("7f").pack(0, 0, 0, 0, 0, 0, 1)
_BONE_HEADS = tuple(element_head("/VMC/Ext/Bone/Pos", "sfffffff", (name,)) for name in _NAMES)
_BONE_BYTES = 7 * 4
# /VMC/Ext/OK: loaded, calibration state 3 (calibrated), calibration mode 0 (normal), tracking.
_LOADED, _CALIBRATED, _NORMAL_MODE = 1, 3, 0


def local_bones(positions: np.ndarray, rotations: np.ndarray) -> np.ndarray:
    """(bones, 7) local px py pz qx qy qz qw of every bone from (joints, 3|4) Unity-frame globals.

    A bone's local position is its origin seen from its parent bone, its local rotation the
    parent's rotation undone; Hips are relative to the avatar root, which stays at the origin.
    """
    parent_rot = np.where((_PARENT_JOINTS < 0)[:, None], q.IDENTITY, rotations[_PARENT_JOINTS])
    parent_pos = np.where((_PARENT_JOINTS < 0)[:, None], 0.0, positions[_PARENT_JOINTS])
    inverse = q.conjugate(parent_rot)
    local_pos = q.rotate(inverse, positions[_JOINTS] - parent_pos)
    local_rot = q.multiply(inverse, rotations[_JOINTS])
    return np.concatenate((local_pos, local_rot), axis=-1)


class VmcEncoder:
    """Turns frames into one VMC bundle each, for the followed person (see :class:`PersonPicker`)."""

    def __init__(self, person: int = 0) -> None:
        self._picker = PersonPicker("osc:profile=vmc", person)
        self._start: float | None = None

    def encode(self, frame: Frame) -> list[bytes]:
        if self._start is None:
            self._start = frame.timestamp
        user = self._picker.pick(frame)
        elements = [
            _OK + _OK_ARGS.pack(_LOADED, _CALIBRATED, _NORMAL_MODE, 0 if user is None else 1),
            # Seconds since the first frame: a float32 cannot hold Unix time to the frame.
            _TIME + _TIME_ARGS.pack(frame.timestamp - self._start),
            _ROOT,
        ]
        if user is not None:
            pose = unity_pose(frame, user)
            values = local_bones(pose.positions, pose.rotations)
            tracked = np.flatnonzero(np.isfinite(values).all(axis=-1))
            raw = values.astype(">f4").tobytes()
            elements += [_BONE_HEADS[b] + raw[b * _BONE_BYTES:(b + 1) * _BONE_BYTES] for b in tracked.tolist()]
        return [bundle(frame.timestamp, elements)]
