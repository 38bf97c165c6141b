"""Forward kinematics of a joint tree, vectorised over frames.

A joint's local rotation turns the segments that start at it relative to its parent; all-identity
local rotations give the rest pose. The global rotation of a joint maps the rest pose onto the
current orientation of its segment, in the coordinates of the root's frame.
"""

from __future__ import annotations

import numpy as np

from . import quaternion as quat
from .errors import ConfigError

__all__ = ["topological_order", "depths", "forward_kinematics"]


def topological_order(parents: np.ndarray) -> np.ndarray:
    """(joints,) int: joint indices ordered so that every parent precedes its children.

    ``parents[j]`` is the parent of joint ``j`` or -1 for a root. Raises ConfigError on an index
    out of range or a cycle.
    """
    return np.argsort(depths(parents), kind="stable")


def depths(parents: np.ndarray) -> np.ndarray:
    """(joints,) int: how many bones lie between each joint and its root (see :func:`topological_order`
    for ``parents`` and the errors)."""
    par = np.asarray(parents)
    if par.ndim != 1 or not np.issubdtype(par.dtype, np.integer):
        raise ConfigError(f"parents must be a 1-D integer array, got {par!r}")
    n = par.shape[0]
    bad = np.flatnonzero((par < -1) | (par >= n) | (par == np.arange(n)))
    if bad.size:
        raise ConfigError(
            f"parents: joint {int(bad[0])} has parent {int(par[bad[0]])}, "
            f"expected -1 or another joint index in [0, {n})"
        )
    depth = np.where(par < 0, 0, -1)
    # Each pass settles the joints one level further from a root; a cycle never settles.
    for _ in range(n):
        pending = depth < 0
        if not pending.any():
            break
        ready = pending & (depth[np.where(par < 0, 0, par)] >= 0) & (par >= 0)
        depth[ready] = depth[par[ready]] + 1
    if (depth < 0).any():
        raise ConfigError(f"parents: joints {np.flatnonzero(depth < 0).tolist()} form a cycle")
    return depth


def forward_kinematics(
    parents: np.ndarray,
    offsets: np.ndarray,
    local_rotations: np.ndarray,
    root_positions: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """World positions and global rotations of every joint.

    parents: (joints,) int, -1 for a root. offsets: (joints, 3) or (..., joints, 3) float64, each
    joint's offset from its parent in the parent's rest frame (a root's offset adds to its position).
    local_rotations: (..., joints, 4) unit quaternions (x, y, z, w). root_positions: (..., 3).
    Returns positions (..., joints, 3) in the units of the offsets and global rotations (..., joints, 4).
    """
    order = topological_order(parents)
    par = np.asarray(parents)
    local = np.asarray(local_rotations, dtype=np.float64)
    off = np.asarray(offsets, dtype=np.float64)
    root = np.asarray(root_positions, dtype=np.float64)
    n = par.shape[0]
    if local.shape[-2:] != (n, 4) or off.shape[-2:] != (n, 3) or root.shape[-1:] != (3,):
        raise ConfigError(
            f"forward_kinematics: expected offsets (..., {n}, 3), local rotations (..., {n}, 4) and "
            f"root positions (..., 3), got {off.shape}, {local.shape} and {root.shape}"
        )
    lead = np.broadcast_shapes(local.shape[:-2], off.shape[:-2], root.shape[:-1])
    positions = np.empty(lead + (n, 3))
    rotations = np.empty(lead + (n, 4))
    for j in order:
        p = par[j]
        if p < 0:
            rotations[..., j, :] = local[..., j, :]
            positions[..., j, :] = root + off[..., j, :]
        else:
            rotations[..., j, :] = quat.multiply(rotations[..., p, :], local[..., j, :])
            positions[..., j, :] = positions[..., p, :] + quat.rotate(
                rotations[..., p, :], off[..., j, :]
            )
    return positions, rotations
