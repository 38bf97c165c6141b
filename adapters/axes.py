"""Axis conventions of receivers: the world frame (OpenNI: right-handed, Y up) re-expressed in theirs.

A convention is a signed permutation matrix M (det +1 or -1). Positions map as ``M @ p``; a
rotation R maps to ``M R M^T``, which for a unit quaternion keeps w and turns the vector part
into ``det(M) * M @ v`` (a quaternion's vector part is an axial vector, so a mirror flips it).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from wamt import quaternion as q
from wamt.errors import AdapterError

__all__ = ["Axes", "AXES", "axes_named", "UNITY", "UNITY_REST_TURN"]


@dataclass(frozen=True, eq=False)
class Axes:
    """One receiver's axis convention; ``matrix`` is (3, 3), world -> receiver."""

    name: str
    matrix: np.ndarray
    description: str

    def positions(self, p: np.ndarray) -> np.ndarray:
        """(..., 3) metres in the world frame -> the same points in this frame; NaN stays NaN."""
        return p @ self.matrix.T

    def rotations(self, r: np.ndarray) -> np.ndarray:
        """(..., 4) unit quaternions (x, y, z, w) in the world frame -> the same rotations here."""
        vector = (r[..., :3] @ self.matrix.T) * np.linalg.det(self.matrix)
        return np.concatenate((vector, r[..., 3:]), axis=-1)


def _axes(name: str, rows: list[list[float]], description: str) -> Axes:
    matrix = np.array(rows, dtype=np.float64)
    matrix.setflags(write=False)
    return Axes(name, matrix, description)


AXES: dict[str, Axes] = {
    axes.name: axes
    for axes in (
        _axes("openni", [[1, 0, 0], [0, 1, 0], [0, 0, 1]], "right-handed, Y up (the world frame, unchanged)"),
        _axes("unity", [[1, 0, 0], [0, 1, 0], [0, 0, -1]], "left-handed, Y up: z negated (Unity, VRChat)"),
        _axes("z-up", [[1, 0, 0], [0, 0, -1], [0, 1, 0]], "right-handed, Z up: (x, -z, y) (ROS, Blender)"),
    )
}

UNITY = AXES["unity"]

#: A Unity humanoid's rest pose faces +Z in Unity, which is -Z of the world: the world's rest pose
#: turned half a turn about Y. Right-multiplying a converted global rotation by it makes the
#: avatar's own T-pose the identity.
UNITY_REST_TURN = q.from_axis_angle(np.array([0.0, 1.0, 0.0]), np.pi)
UNITY_REST_TURN.setflags(write=False)


def axes_named(adapter: str, name: str) -> Axes:
    """The convention called ``name``, or an AdapterError listing the known ones."""
    try:
        return AXES[name]
    except KeyError:
        raise AdapterError(f"{adapter}: unknown axes {name!r}; choose one of: {', '.join(AXES)}") from None
