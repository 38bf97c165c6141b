"""Rigid transforms between coordinate frames and the chains that place every cell in the world.

Frames are right-handed, Y up, metres (OpenNI style). A sensor with identity orientation looks along
+Z of its reference frame, with +Y up and +X to the sensor's left as seen from behind it.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from . import quaternion as quat
from .errors import ConfigError
from .pose import Frame

__all__ = ["Transform", "compose", "transform_frame", "resolve_chain"]

_UNIT_TOLERANCE = 1e-6


@dataclass(frozen=True, eq=False)
class Transform:
    """Maps points of a child frame into its parent frame: ``p_parent = R p_child + t``.

    rotation: (4,) float64 unit quaternion (x, y, z, w), R.
    translation: (3,) float64, metres, t: the child's origin in parent coordinates.
    """

    rotation: np.ndarray
    translation: np.ndarray

    def __post_init__(self) -> None:
        rotation = np.array(self.rotation, dtype=np.float64)
        translation = np.array(self.translation, dtype=np.float64)
        if rotation.shape != (4,) or not np.all(np.isfinite(rotation)):
            raise ValueError(f"rotation must be a finite (4,) quaternion, got {rotation!r}")
        if translation.shape != (3,) or not np.all(np.isfinite(translation)):
            raise ValueError(f"translation must be a finite (3,) vector, got {translation!r}")
        norm = float(np.linalg.norm(rotation))
        if abs(norm - 1.0) > _UNIT_TOLERANCE:
            raise ValueError(f"rotation must be a unit quaternion, got norm {norm}")
        # Renormalise so that long compositions do not drift off the unit sphere.
        rotation /= norm
        rotation.setflags(write=False)
        translation.setflags(write=False)
        object.__setattr__(self, "rotation", rotation)
        object.__setattr__(self, "translation", translation)
        # Points and rotations are mapped on every frame of every cell: matrix products are several times
        # cheaper. R * q is linear in q: the columns of its matrix are R times the unit quaternions.
        object.__setattr__(self, "_matrix_t", quat.to_matrix(rotation).T.copy())
        object.__setattr__(self, "_product_t", quat.multiply(rotation, np.eye(4)))

    @classmethod
    def identity(cls) -> Transform:
        """The transform that changes nothing."""
        return cls(quat.IDENTITY, np.zeros(3))

    @classmethod
    def from_position_orientation(
        cls, position_m: Sequence[float], yaw_pitch_roll_deg: Sequence[float]
    ) -> Transform:
        """Place a child frame (a sensor) at position_m (3,) in its reference frame.

        yaw_pitch_roll_deg (3,): yaw about +Y, then pitch about the turned +X, then roll about the
        turned +Z. Yaw +90 turns the view direction +Z to +X; pitch +θ turns it towards -Y, so a
        sensor with positive pitch looks down.
        """
        rotation = quat.from_yaw_pitch_roll(np.asarray(yaw_pitch_roll_deg, dtype=np.float64))
        return cls(rotation, np.asarray(position_m, dtype=np.float64))

    def inverse(self) -> Transform:
        """child_from_parent: ``p_child = R^-1 (p_parent - t)``."""
        inv_rotation = quat.conjugate(self.rotation)
        return Transform(inv_rotation, -quat.rotate(inv_rotation, self.translation))

    def apply_points(self, points_m: np.ndarray) -> np.ndarray:
        """Map points (..., 3) metres from child to parent coordinates; NaN stays NaN."""
        return np.asarray(points_m, dtype=np.float64) @ self._matrix_t + self.translation

    def apply_rotations(self, rotations: np.ndarray) -> np.ndarray:
        """Map orientations (..., 4) xyzw from child to parent coordinates: q_parent = R * q."""
        return np.asarray(rotations, dtype=np.float64) @ self._product_t


def compose(a: Transform, b: Transform) -> Transform:
    """a after b: parent_from_grandchild = parent_from_child (a) ∘ child_from_grandchild (b)."""
    return Transform(
        quat.multiply(a.rotation, b.rotation),
        quat.rotate(a.rotation, b.translation) + a.translation,
    )


def transform_frame(frame: Frame, world_from_cell: Transform) -> Frame:
    """The same frame with every user's joint positions and rotations in world coordinates."""
    return dataclasses.replace(
        frame,
        positions=world_from_cell.apply_points(frame.positions),
        rotations=world_from_cell.apply_rotations(frame.rotations),
    )


def resolve_chain(
    links: Mapping[str, tuple[str | None, Transform]], master: str
) -> dict[str, Transform]:
    """world_from_cell for every cell, concatenating transforms along each chain to the master.

    links: cell name -> (reference, reference_from_cell); the reference is another cell's name, or
    None for the master only, whose transform is world_from_master.
    """
    _check_links(links, master)
    world_from: dict[str, Transform] = {master: links[master][1]}
    for start in links:
        chain = _chain_to_known(links, start, world_from)
        # chain runs from start towards the master; resolve it from the known end backwards.
        for name in reversed(chain):
            reference, reference_from_cell = links[name]
            world_from[name] = compose(world_from[str(reference)], reference_from_cell)
    return {name: world_from[name] for name in links}


def _check_links(links: Mapping[str, tuple[str | None, Transform]], master: str) -> None:
    known = ", ".join(links) or "(none)"
    if master not in links:
        raise ConfigError(f"master {master!r} is not a cell; cells are: {known}")
    if links[master][0] is not None:
        raise ConfigError(
            f"master {master!r} is placed relative to {links[master][0]!r}; "
            "expected the master to be placed in the world (no reference)"
        )
    for name, (reference, _) in links.items():
        if reference is None and name != master:
            raise ConfigError(
                f"cell {name!r} has no reference and is not the master {master!r}; "
                "expected a path of references to the master"
            )
        if reference is not None and reference not in links:
            raise ConfigError(
                f"cell {name!r} is placed relative to unknown cell {reference!r}; "
                f"known cells are: {known}"
            )


def _chain_to_known(
    links: Mapping[str, tuple[str | None, Transform]], start: str, known: Mapping[str, Transform]
) -> list[str]:
    """Cells from start up to (excluding) the first one already resolved; raises on a cycle."""
    chain: list[str] = []
    name: str | None = start
    # Only the master, which is always known, has no reference (see _check_links).
    while name is not None and name not in known:
        if name in chain:
            cycle = chain[chain.index(name):] + [name]
            raise ConfigError(
                f"placements form a cycle: {' -> '.join(cycle)}; "
                "expected every chain of references to end at the master"
            )
        chain.append(name)
        name = links[name][0]
    return chain
