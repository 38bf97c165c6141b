"""A capsule body model and line-of-sight tests: which joints a sensor cannot see.

Every bone (joint to parent) is a capsule of a fixed radius. A joint is hidden when the line from the
sensor to it passes through a capsule of any person's body well before it reaches the joint; the
bones that end at the joint itself are ignored, since the joint lies inside them.
"""

from __future__ import annotations

import numpy as np

from .joints import JOINT_NAMES, N_JOINTS, PARENTS

__all__ = ["BONE_CHILDREN", "BONE_RADII_M", "hidden_joints"]

#: (bones,) the child joint of every bone; its parent is PARENTS[child].
BONE_CHILDREN: np.ndarray = np.flatnonzero(PARENTS >= 0)

# Keyed by the bone's child joint: "torso" is the belly (waist to torso), "neck" the chest (torso to
# neck), "head" the neck and head (neck to head).
_RADIUS_BY_CHILD = {
    "head": 0.09, "neck": 0.14, "torso": 0.13, "left_collar": 0.06, "left_shoulder": 0.06,
    "left_elbow": 0.05, "left_wrist": 0.04, "left_hand": 0.035, "left_fingertip": 0.03,
    "left_hip": 0.10, "left_knee": 0.07, "left_ankle": 0.05, "left_foot": 0.04,
}

#: (bones,) metres: capsule radius of each bone, for an adult (left and right alike).
BONE_RADII_M: np.ndarray = np.array(
    [_RADIUS_BY_CHILD[JOINT_NAMES[c].replace("right_", "left_")] for c in BONE_CHILDREN]
)

# A sight line stops this far short of its joint, so that the flesh around a joint does not hide it.
_STOP_SHORT_M = 0.12

# (joints, bones) True where the bone ends at the joint: such bones never hide that joint.
_INCIDENT = (BONE_CHILDREN[None, :] == np.arange(N_JOINTS)[:, None]) | (
    PARENTS[BONE_CHILDREN][None, :] == np.arange(N_JOINTS)[:, None]
)


def hidden_joints(positions_s: np.ndarray) -> np.ndarray:
    """(people, joints) bool: joints hidden from a sensor at the origin of positions_s (people, joints, 3).

    Works in the sensor's image: a capsule hides a joint when, seen from the sensor, the joint lies
    within the capsule's apparent radius of its axis and that part of the capsule is nearer. Joints
    behind the sensor (depth <= 0) and NaN joints are reported as not hidden.
    """
    n_people = positions_s.shape[0]
    hidden = np.zeros((n_people, N_JOINTS), dtype=bool)
    if n_people == 0:
        return hidden
    depth = np.maximum(positions_s[..., 2], 1e-3)
    image = positions_s[..., :2] / depth[..., None]
    reach = BONE_RADII_M.max() / depth.min(axis=1)
    low = np.nanmin(image, axis=1) - reach[:, None]
    high = np.nanmax(image, axis=1) + reach[:, None]
    # Only people whose images overlap can hide one another.
    overlap = np.all((low[:, None] <= high[None, :]) & (low[None, :] <= high[:, None]), axis=-1)
    target, blocker = np.nonzero(overlap)
    blocked = _blocked(image[target], depth[target], image[blocker], depth[blocker])
    blocked &= ~((target == blocker)[:, None, None] & _INCIDENT[None])
    np.logical_or.at(hidden, target, blocked.any(axis=2))
    return hidden & (positions_s[..., 2] > 0)


def _blocked(
    joint_uv: np.ndarray, joint_depth: np.ndarray, body_uv: np.ndarray, body_depth: np.ndarray
) -> np.ndarray:
    """(pairs, joints, bones) bool: which bones of each pair's body hide which of its target's joints.

    joint_uv, body_uv: (pairs, J, 2) image coordinates; joint_depth, body_depth: (pairs, J) metres.
    """
    a_uv, b_uv = body_uv[:, PARENTS[BONE_CHILDREN]], body_uv[:, BONE_CHILDREN]
    a_depth, b_depth = body_depth[:, PARENTS[BONE_CHILDREN]], body_depth[:, BONE_CHILDREN]
    axis = (b_uv - a_uv)[:, None]
    length2 = np.maximum(np.einsum("pjbk,pjbk->pjb", axis, axis), 1e-12)
    rel = joint_uv[:, :, None, :] - a_uv[:, None]
    t = np.clip(np.einsum("pjbk,pjbk->pjb", rel, axis) / length2, 0.0, 1.0)
    offset = rel - axis * t[..., None]
    capsule_depth = a_depth[:, None] + (b_depth - a_depth)[:, None] * t
    radius = BONE_RADII_M / capsule_depth
    return (np.einsum("pjbk,pjbk->pjb", offset, offset) < radius * radius) & (
        capsule_depth < joint_depth[:, :, None] - _STOP_SHORT_M
    )
