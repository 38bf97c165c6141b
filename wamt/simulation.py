"""The simulated world: people moving through a rig, seen by simulated depth sensors.

A :class:`SimulatedCell` behaves like a real sensor with its skeleton tracker: it reports, in its own
OpenNI-style frame (right-handed, Y up, +Z into the scene), the joints it can see, with noise that grows
with depth and NiTE-like confidence (1 seen, 0.5 inferred just outside the view, 0 lost).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import quaternion
from .bvh import load_bvh
from .calibration import Transform
from .joints import N_JOINTS, joint_index
from .motion import BvhMotion, GaitMotion, Motion
from .pose import Frame
from .rig import PersonConfig, Rig
from .sensor import SensorModel, sensor_model

__all__ = ["World", "SimulatedCell", "Simulation", "build_simulation", "observe"]

_TORSO = joint_index("torso")
# NiTE drops a user when too little of the body is in view.
MIN_VISIBLE_FRACTION = 0.4
INFERRED_RANGE_MARGIN_M = 0.3


@dataclass(frozen=True)
class World:
    """Everyone in the scene; ground truth comes from their motions, whose time 0 is ``epoch_s``."""

    people: tuple[Motion, ...]
    epoch_s: float = 0.0

    def ground_truth(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """World positions (people, joints, 3) metres and rotations (people, joints, 4) at time t_s."""
        if not self.people:
            return np.zeros((0, N_JOINTS, 3)), np.zeros((0, N_JOINTS, 4))
        poses = [m.pose_at(t_s - self.epoch_s) for m in self.people]
        return np.stack([p for p, _ in poses]), np.stack([q for _, q in poses])


def observe(
    model: SensorModel, positions_s: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Confidence (people, joints) and noise std (people, joints) metres of sensor-frame positions."""
    depth = positions_s[..., 2]
    safe = np.where(depth > 1e-6, depth, 1e-6)
    az = np.degrees(np.abs(np.arctan2(positions_s[..., 0], safe)))
    el = np.degrees(np.abs(np.arctan2(positions_s[..., 1], safe)))
    in_front = depth > 1e-6
    in_range = (depth >= model.range_min_m) & (depth <= model.range_max_m)
    in_fov = (az <= model.fov_h_deg / 2) & (el <= model.fov_v_deg / 2)
    near_range = (depth >= model.range_min_m - INFERRED_RANGE_MARGIN_M) & (
        depth <= model.range_max_m + INFERRED_RANGE_MARGIN_M
    )
    near_fov = (az <= model.fov_h_deg / 2 + model.inferred_margin_deg) & (
        el <= model.fov_v_deg / 2 + model.inferred_margin_deg
    )
    seen = in_front & in_range & in_fov
    inferred = in_front & near_range & near_fov & ~seen
    confidence = np.where(seen, 1.0, np.where(inferred, 0.5, 0.0))
    sigma = model.noise_m + model.noise_per_m2 * depth**2
    sigma = np.where(inferred, sigma * model.inferred_noise_factor, sigma)
    return confidence, sigma


@dataclass
class SimulatedCell:
    """One simulated sensor with its skeleton tracker, placed at ``world_from_sensor`` (the truth)."""

    name: str
    model: SensorModel
    world_from_sensor: Transform
    world: World
    rng: np.random.Generator
    rate_hz: float
    _sequence: int = 0
    _user_ids: dict[int, int] = field(default_factory=dict)
    _next_user: int = 1

    def read(self, now: float) -> Frame:
        """The frame this sensor reports for the scene at time ``now``."""
        self._sequence += 1
        truth_p, truth_q = self.world.ground_truth(now)
        sensor_from_world = self.world_from_sensor.inverse()
        pos = sensor_from_world.apply_points(truth_p)
        rot = sensor_from_world.apply_rotations(truth_q)
        conf, sigma = observe(self.model, pos)
        tracked = (conf[:, _TORSO] > 0) & ((conf > 0).mean(axis=1) >= MIN_VISIBLE_FRACTION)
        people = np.flatnonzero(tracked)
        self._update_user_ids(people)
        if people.size == 0:
            return Frame.empty(self.name, now, self._sequence)
        conf, sigma = conf[people], sigma[people]
        noisy_p = pos[people] + self.rng.normal(size=pos[people].shape) * sigma[..., None]
        noisy_q = self._rotation_noise(rot[people], conf)
        ok = conf > 0
        return Frame(
            cell=self.name,
            timestamp=now,
            sequence=self._sequence,
            user_ids=np.array([self._user_ids[int(i)] for i in people], dtype=np.int64),
            positions=np.where(ok[..., None], noisy_p, np.nan),
            rotations=np.where(ok[..., None], noisy_q, np.nan),
            position_confidence=conf,
            rotation_confidence=conf.copy(),
            weights=ok.astype(np.float64),
        )

    def _rotation_noise(self, rotations: np.ndarray, conf: np.ndarray) -> np.ndarray:
        sigma = np.radians(self.model.rotation_noise_deg) * np.where(
            conf < 1.0, self.model.inferred_noise_factor, 1.0
        )
        vec = self.rng.normal(size=rotations.shape[:-1] + (3,)) * sigma[..., None]
        angle = np.linalg.norm(vec, axis=-1)
        axis = vec / np.maximum(angle, 1e-12)[..., None]
        return quaternion.multiply(quaternion.from_axis_angle(axis, angle), rotations)

    def _update_user_ids(self, people: np.ndarray) -> None:
        # Like NiTE: a user keeps its id while tracked and gets a new one when found again.
        visible = {int(i) for i in people}
        self._user_ids = {i: u for i, u in self._user_ids.items() if i in visible}
        for i in sorted(visible - self._user_ids.keys()):
            self._user_ids[i] = self._next_user
            self._next_user += 1


@dataclass(frozen=True)
class Simulation:
    """A rig brought to life: the world with its people and one simulated cell per configured cell."""

    world: World
    cells: tuple[SimulatedCell, ...]


def build_simulation(rig: Rig, epoch_s: float, rate_hz: float | None = None) -> Simulation:
    """Simulate every cell of ``rig``, placed where its calibration says, with motion time 0 at epoch_s."""
    world = World(tuple(_motion(p) for p in rig.people), epoch_s)
    placements = rig.world_from_cell()
    seeds = np.random.SeedSequence(rig.seed).spawn(len(rig.cells))
    cells = tuple(
        SimulatedCell(
            name=c.name,
            model=sensor_model(c.model),
            world_from_sensor=placements[c.name],
            world=world,
            rng=np.random.default_rng(seed),
            rate_hz=rate_hz or rig.rate_hz,
        )
        for c, seed in zip(rig.cells, seeds)
    )
    return Simulation(world, cells)


def _motion(person: PersonConfig) -> Motion:
    if person.bvh_path is None:
        return GaitMotion(person.path_m, person.speed_m_s, person.height_m)
    clip = load_bvh(person.bvh_path, scale_m=person.bvh_scale_m)
    return BvhMotion(clip, person.origin_xz_m, person.heading_deg)
