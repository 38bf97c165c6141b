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
from .calibration import Transform, compose
from .joints import MIRROR, N_JOINTS, joint_index
from .motion import BvhMotion, GaitMotion, Motion
from .occlusion import hidden_joints
from .pose import Frame
from .rig import PersonConfig, Rig
from .sensor import SensorModel, sensor_model

__all__ = ["World", "SimulatedCell", "Simulation", "build_simulation", "observe", "facing_cosine"]

_TORSO = joint_index("torso")
_WAIST = joint_index("waist")
_LEFT_SIDE = np.array([joint_index(n) for n in ("left_hip", "left_shoulder")])
_RIGHT_SIDE = np.array([joint_index(n) for n in ("right_hip", "right_shoulder")])
_UP = np.array([0.0, 1.0, 0.0])
# NiTE drops a user when too little of the body is clearly in view.
MIN_SEEN_FRACTION = 0.3
# Facing cosines at which a tracker starts (mostly the back in view) and stops (side-on again)
# reporting a person mirrored.
MIRROR_ENTER_COSINE = -0.5
MIRROR_LEAVE_COSINE = 0.0
INFERRED_RANGE_MARGIN_M = 0.3
_RECENT_TIMES = 64


@dataclass(frozen=True)
class World:
    """Everyone in the scene; ground truth comes from their motions, whose time 0 is ``epoch_s``."""

    people: tuple[Motion, ...]
    epoch_s: float = 0.0
    # Sensors of one model read at the same instant see the same world: compute it once.
    _recent: dict[float, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict, compare=False)

    def ground_truth(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """World positions (people, joints, 3) metres and rotations (people, joints, 4) at time t_s."""
        if t_s in self._recent:
            return self._recent[t_s]
        if not self.people:
            truth = np.zeros((0, N_JOINTS, 3)), np.zeros((0, N_JOINTS, 4))
        else:
            poses = [m.pose_at(t_s - self.epoch_s) for m in self.people]
            truth = np.stack([p for p, _ in poses]), np.stack([q for _, q in poses])
        if len(self._recent) >= _RECENT_TIMES:
            self._recent.clear()
        self._recent[t_s] = truth
        return truth


def observe(
    model: SensorModel, positions_s: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Confidence (people, joints) and noise std (people, joints) metres of sensor-frame positions."""
    depth = positions_s[..., 2]
    safe = np.where(depth > 1e-6, depth, 1e-6)
    az = np.degrees(np.abs(np.arctan2(positions_s[..., 0], safe)))
    el = np.degrees(np.abs(np.arctan2(positions_s[..., 1], safe)))
    in_front = depth > 1e-6
    near_range = (depth >= model.range_min_m - INFERRED_RANGE_MARGIN_M) & (
        depth <= model.range_max_m + INFERRED_RANGE_MARGIN_M
    )
    near_fov = (az <= model.fov_h_deg / 2 + model.inferred_margin_deg) & (
        el <= model.fov_v_deg / 2 + model.inferred_margin_deg
    )
    seen = model.covers(positions_s)
    inferred = in_front & near_range & near_fov & ~seen
    confidence = np.where(seen, 1.0, np.where(inferred, 0.5, 0.0))
    sigma = model.noise_m + model.noise_per_m2 * depth**2
    sigma = np.where(inferred, sigma * model.inferred_noise_factor, sigma)
    return confidence, sigma


@dataclass
class SimulatedCell:
    """One simulated sensor with its skeleton tracker, placed at ``world_from_sensor`` (the truth).

    It fails the way consumer trackers do: joints hidden behind a body are inferred, a person seen from
    behind is reported mirrored, frames show the world ``latency_s`` ago, stamped by a clock that is
    ``clock_offset_s`` off, and ``drop_rate`` of them never arrive.
    """

    name: str
    model: SensorModel
    world_from_sensor: Transform
    world: World
    rng: np.random.Generator
    rate_hz: float
    latency_s: float = 0.0
    drop_rate: float = 0.0
    clock_offset_s: float = 0.0
    _sequence: int = 0
    _user_ids: dict[int, int] = field(default_factory=dict)
    _biases_m: dict[int, np.ndarray] = field(default_factory=dict)
    _mirrored: dict[int, bool] = field(default_factory=dict)
    _next_user: int = 1
    _sensor_from_world: Transform = field(init=False)

    def __post_init__(self) -> None:
        self._sensor_from_world = self.world_from_sensor.inverse()

    def read(self, now: float) -> Frame | None:
        """The frame this sensor delivers at time ``now``, or None when it is lost."""
        self._sequence += 1
        if self.rng.random() < self.drop_rate:
            return None
        captured = now - self.latency_s
        stamped = captured + self.clock_offset_s + self.rng.normal() * self.model.frame_jitter_s
        truth_p, truth_q = self.world.ground_truth(captured)
        pos = self._sensor_from_world.apply_points(truth_p)
        rot = self._sensor_from_world.apply_rotations(truth_q)
        conf, sigma = observe(self.model, pos)
        # Only people in view can hide anyone from this sensor.
        in_view = np.flatnonzero((conf > 0).any(axis=1))
        hidden = np.zeros(conf.shape, dtype=bool)
        hidden[in_view] = hidden_joints(pos[in_view]) & (conf[in_view] > 0)
        conf = np.where(hidden, 0.5, conf)
        sigma = np.where(hidden & (sigma > 0), sigma * self.model.inferred_noise_factor, sigma)
        tracked = (conf[:, _TORSO] > 0) & ((conf == 1.0).mean(axis=1) >= MIN_SEEN_FRACTION)
        people = np.flatnonzero(tracked)
        self._update_user_ids(people)
        if people.size == 0:
            return Frame.empty(self.name, stamped, self._sequence)
        users = [self._user_ids[int(i)] for i in people]
        pos, rot, conf, sigma = self._mirror_back_facing(
            users, truth_p[people], pos[people], rot[people], conf[people], sigma[people]
        )
        bias = np.stack([self._biases_m[u] for u in users])
        noisy_p = pos + bias + self.rng.normal(size=pos.shape) * sigma[..., None]
        noisy_q = self._rotation_noise(rot, conf)
        ok = conf > 0
        return Frame(
            cell=self.name,
            timestamp=stamped,
            sequence=self._sequence,
            user_ids=np.array(users, dtype=np.int64),
            positions=np.where(ok[..., None], noisy_p, np.nan),
            rotations=np.where(ok[..., None], noisy_q, np.nan),
            position_confidence=conf,
            rotation_confidence=conf.copy(),
            weights=ok.astype(np.float64),
        )

    def _mirror_back_facing(
        self, users: list[int], world_p: np.ndarray, pos: np.ndarray, rot: np.ndarray, conf: np.ndarray,
        sigma: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Swap left and right of people who turn their back on the sensor, as NiTE and the Kinect SDKs do.

        Such a tracker takes the back for the front: it labels the right hand left, and believes the
        body turned half a turn about the vertical. ``world_p`` (people, J, 3) are the true positions
        of the reported ``users``.
        """
        back = self._update_mirroring(users, world_p)
        if not back.any():
            return pos, rot, conf, sigma
        up_s = quaternion.rotate(self._sensor_from_world.rotation, _UP)
        half_turn = quaternion.from_axis_angle(up_s, np.pi)
        mirrored = (pos[:, MIRROR], quaternion.multiply(half_turn, rot[:, MIRROR]), conf[:, MIRROR],
                    sigma[:, MIRROR])
        return tuple(np.where(back.reshape((-1,) + (1,) * (a.ndim - 1)), m, a)
                     for a, m in zip((pos, rot, conf, sigma), mirrored))

    def _update_mirroring(self, users: list[int], world_p: np.ndarray) -> np.ndarray:
        """(people,) bool: which reported people the tracker now sees mirrored.

        A tracker flips to the mirrored reading once it sees mostly the back, and flips back only once
        the person turns at least side-on to it again: it keeps its reading while in between.
        """
        cosine = facing_cosine(world_p, self.world_from_sensor.translation)
        was = np.array([self._mirrored.get(u, False) for u in users], dtype=bool)
        now = np.where(was, cosine < MIRROR_LEAVE_COSINE, cosine < MIRROR_ENTER_COSINE)
        self._mirrored = dict(zip(users, now.tolist()))
        return now

    def _rotation_noise(self, rotations: np.ndarray, conf: np.ndarray) -> np.ndarray:
        sigma = np.radians(self.model.rotation_noise_deg) * np.where(
            conf < 1.0, self.model.inferred_noise_factor, 1.0
        )
        vec = self.rng.normal(size=rotations.shape[:-1] + (3,)) * sigma[..., None]
        angle = np.linalg.norm(vec, axis=-1)
        axis = vec / np.maximum(angle, 1e-12)[..., None]
        return quaternion.multiply(quaternion.from_axis_angle(axis, angle), rotations)

    def _update_user_ids(self, people: np.ndarray) -> None:
        # Like NiTE: a user keeps its id (and its tracker's systematic joint offsets) while tracked,
        # and gets a new id when found again.
        visible = {int(i) for i in people}
        self._user_ids = {i: u for i, u in self._user_ids.items() if i in visible}
        self._biases_m = {u: b for u, b in self._biases_m.items() if u in self._user_ids.values()}
        for i in sorted(visible - self._user_ids.keys()):
            self._user_ids[i] = self._next_user
            self._biases_m[self._next_user] = self.rng.normal(size=(N_JOINTS, 3)) * self.model.bias_m
            self._next_user += 1


def facing_cosine(positions_w: np.ndarray, sensor_position_w: np.ndarray) -> np.ndarray:
    """(people,) cosine of the floor angle between where each person faces and where the sensor is:
    1 facing it, 0 side-on, -1 back to it; positions_w (people, J, 3) world metres."""
    across = (positions_w[:, _LEFT_SIDE] - positions_w[:, _RIGHT_SIDE]).mean(axis=1)
    # across x up, on the floor: (x, z) -> (-z, x)
    facing = np.stack((-across[:, 2], across[:, 0]), axis=-1)
    toward = (sensor_position_w - positions_w[:, _WAIST])[:, [0, 2]]
    norms = np.linalg.norm(facing, axis=-1) * np.linalg.norm(toward, axis=-1)
    return np.sum(facing * toward, axis=-1) / np.maximum(norms, 1e-9)


@dataclass(frozen=True)
class Simulation:
    """A rig brought to life: the world with its people and one simulated cell per configured cell."""

    world: World
    cells: tuple[SimulatedCell, ...]


def build_simulation(
    rig: Rig,
    epoch_s: float,
    rate_hz: float | None = None,
    calibration_error: tuple[float, float] = (0.0, 0.0),
) -> Simulation:
    """Simulate every cell of ``rig`` with motion time 0 at ``epoch_s``.

    Sensors stand where the rig's calibration puts them, except that every cell but the master is
    really off by a random rigid error of ``calibration_error`` = (metres per axis, degrees) standard
    deviation: the node merges with the calibration, the sensors see from the truth.
    """
    world = World(tuple(_motion(p) for p in rig.people), epoch_s)
    placements = rig.world_from_cell()
    seeds = np.random.SeedSequence(rig.seed).spawn(len(rig.cells))
    cells = []
    for config, seed in zip(rig.cells, seeds):
        if config.source != "simulated":
            continue
        rng = np.random.default_rng(seed)
        model = sensor_model(config.model)
        error = Transform.identity() if config.name == rig.master else _rigid_error(rng, *calibration_error)
        cells.append(
            SimulatedCell(
                name=config.name,
                model=model,
                world_from_sensor=compose(placements[config.name], error),
                world=world,
                rng=rng,
                rate_hz=rate_hz or rig.rate_hz,
                latency_s=model.latency_s if config.latency_ms is None else config.latency_ms / 1000,
                drop_rate=model.drop_rate if config.drop_rate is None else config.drop_rate,
                clock_offset_s=config.clock_offset_ms / 1000,
            )
        )
    return Simulation(world, tuple(cells))


def _rigid_error(rng: np.random.Generator, sigma_m: float, sigma_deg: float) -> Transform:
    vec = rng.normal(size=3) * np.radians(sigma_deg)
    angle = float(np.linalg.norm(vec))
    axis = vec / angle if angle > 0 else np.array([0.0, 1.0, 0.0])
    return Transform(quaternion.from_axis_angle(axis, angle), rng.normal(size=3) * sigma_m)


def _motion(person: PersonConfig) -> Motion:
    if person.bvh_path is None:
        return GaitMotion(person.path_m, person.speed_m_s, person.height_m)
    clip = load_bvh(person.bvh_path, scale_m=person.bvh_scale_m)
    # Holding the last pose rather than looping: a loop would teleport the person back to the start.
    return BvhMotion(clip, person.origin_xz_m, person.heading_deg, loop=False)
