"""The canonical skeleton: OpenNI's 24 joints in FAAST/VRPN station order.

Station ``i`` of a VRPN tracker is joint ``i`` here. Rotations of a joint describe the segment that
starts at it (``left_elbow`` turns the forearm), relative to the rest pose: a T-pose standing upright
(+Y), facing +Z, so that the person's left hand points to +X.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "JOINT_NAMES",
    "N_JOINTS",
    "PARENTS",
    "MIRROR",
    "SIDED",
    "ROOT",
    "joint_index",
    "REST_OFFSETS_M",
]

JOINT_NAMES: tuple[str, ...] = (
    "head",
    "neck",
    "torso",
    "waist",
    "left_collar",
    "left_shoulder",
    "left_elbow",
    "left_wrist",
    "left_hand",
    "left_fingertip",
    "right_collar",
    "right_shoulder",
    "right_elbow",
    "right_wrist",
    "right_hand",
    "right_fingertip",
    "left_hip",
    "left_knee",
    "left_ankle",
    "left_foot",
    "right_hip",
    "right_knee",
    "right_ankle",
    "right_foot",
)
N_JOINTS = len(JOINT_NAMES)
_INDEX = {name: i for i, name in enumerate(JOINT_NAMES)}

ROOT = _INDEX["waist"]

_PARENT_NAMES: dict[str, str | None] = {
    "head": "neck",
    "neck": "torso",
    "torso": "waist",
    "waist": None,
    "left_hip": "waist",
    "right_hip": "waist",
}
for _side in ("left", "right"):
    _chain = ("collar", "shoulder", "elbow", "wrist", "hand", "fingertip")
    _PARENT_NAMES[f"{_side}_collar"] = "neck"
    for _a, _b in zip(_chain, _chain[1:]):
        _PARENT_NAMES[f"{_side}_{_b}"] = f"{_side}_{_a}"
    _leg = ("hip", "knee", "ankle", "foot")
    for _a, _b in zip(_leg, _leg[1:]):
        _PARENT_NAMES[f"{_side}_{_b}"] = f"{_side}_{_a}"

#: (joints,) int: index of each joint's parent, -1 for the root (waist).
PARENTS: np.ndarray = np.array(
    [-1 if _PARENT_NAMES[n] is None else _INDEX[_PARENT_NAMES[n]] for n in JOINT_NAMES],
    dtype=np.intp,
)


def _mirror_name(name: str) -> str:
    if name.startswith("left_"):
        return "right_" + name[5:]
    if name.startswith("right_"):
        return "left_" + name[6:]
    return name


#: (joints,) int: index of the joint on the other side of the body (itself on the midline).
MIRROR: np.ndarray = np.array([_INDEX[_mirror_name(n)] for n in JOINT_NAMES], dtype=np.intp)
#: (20,) int: the joints off the midline (collars, arms and legs of both sides), whose labels a mirrored
#: view swaps.
SIDED: np.ndarray = np.flatnonzero(MIRROR != np.arange(len(JOINT_NAMES)))

# Offsets of each joint from its parent in the rest pose, metres, for a person 1.75 m tall
# (proportions after Winter's anthropometric segment table). Left side +X.
_REST_LEFT = {
    "head": (0.0, 0.20, 0.0),
    "neck": (0.0, 0.25, 0.0),
    "torso": (0.0, 0.20, 0.0),
    "waist": (0.0, 0.0, 0.0),
    "left_collar": (0.07, -0.03, 0.0),
    "left_shoulder": (0.12, 0.0, 0.0),
    "left_elbow": (0.29, 0.0, 0.0),
    "left_wrist": (0.25, 0.0, 0.0),
    "left_hand": (0.06, 0.0, 0.0),
    "left_fingertip": (0.10, 0.0, 0.0),
    "left_hip": (0.09, -0.07, 0.0),
    "left_knee": (0.0, -0.43, 0.0),
    "left_ankle": (0.0, -0.42, 0.0),
    "left_foot": (0.0, -0.06, 0.13),
}


def _rest_offset(name: str) -> tuple[float, float, float]:
    if name in _REST_LEFT:
        return _REST_LEFT[name]
    x, y, z = _REST_LEFT[_mirror_name(name)]
    return (-x, y, z)


#: (joints, 3) float64, metres: rest-pose (T-pose) offset of each joint from its parent.
REST_OFFSETS_M: np.ndarray = np.array([_rest_offset(n) for n in JOINT_NAMES], dtype=np.float64)
REST_OFFSETS_M.setflags(write=False)
PARENTS.setflags(write=False)
MIRROR.setflags(write=False)
SIDED.setflags(write=False)


def joint_index(name: str) -> int:
    """Index of a canonical joint by name; raises KeyError naming the valid names."""
    try:
        return _INDEX[name]
    except KeyError:
        raise KeyError(f"unknown joint {name!r}; joints are: {', '.join(JOINT_NAMES)}") from None
