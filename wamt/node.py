"""The node: keeps the latest frame of each cell, decides when to merge, and merges.

Local and networked cells are the same to a node: frames arrive through :meth:`Node.submit`, already
in the cell's own coordinates, and are brought into the node's world frame with the cell's calibration.
"""

from __future__ import annotations

import math
import time
from collections.abc import Collection
from dataclasses import dataclass, field
from typing import Mapping

import numpy as np

from . import merge, quaternion
from .calibration import Transform, transform_frame
from .compiled import Kernel
from .errors import FrameError
from .fusion_config import DEFAULT_STRATEGY
from .identity import Assignment, IdentityTracker, Sensors
from .joints import joint_index
from .merge import ProfilingStrategy, Strategy, Views
from .pose import Frame, Sightings
from .sensor import SensorModel
from .table import CellCodes, KeyedTable

__all__ = ["Node", "NodeStats"]

DEADLINE_PERIODS = 1.5
_VIEW_AXIS = np.array([0.0, 0.0, 1.0])
_TORSO = joint_index("torso")
# A tracker drops someone at its view's edge for a frame or two; someone who walked out of it is gone.
_EDGE_DROPOUT_S = 0.1
# Where a view ends is known only as well as the cell's calibration: a degree off is common, and a person
# predicted just outside a view may well be inside it.
_VIEW_EDGE_SLACK_DEG = 1.0
VALID_PERIODS = 2.0


@dataclass
class NodeStats:
    """Counters for the status line."""

    merges: int = 0
    merge_seconds: float = 0.0
    last_users: int = 0
    rejected: int = 0

    def take(self) -> tuple[int, float]:
        """Merges and mean merge seconds since the last call, then reset them."""
        merges, seconds = self.merges, self.merge_seconds
        self.merges, self.merge_seconds = 0, 0.0
        return merges, seconds / merges if merges else 0.0


@dataclass
class _Latest:
    frame: Frame
    received: float
    tracking: bool  # the frame has users


@dataclass
class Node:
    """Merges the cells named in ``world_from_cell`` into one frame per period (1 / rate_hz s)."""

    name: str
    world_from_cell: Mapping[str, Transform]
    rate_hz: float
    strategy: Strategy = field(default_factory=lambda: merge.strategy(DEFAULT_STRATEGY))
    sensors: Mapping[str, SensorModel] = field(default_factory=dict)
    identities: IdentityTracker = field(default_factory=IdentityTracker)
    stats: NodeStats = field(default_factory=NodeStats)
    _latest: dict[str, _Latest] = field(default_factory=dict)
    _last_merge: float = -math.inf
    _last_as_of: float = -math.inf  # the time the last merge showed the world at
    _started: float | None = None
    _sequence: int = 0
    _sensor_sources: tuple[tuple[Transform, ...], tuple[SensorModel | None, ...]] = ((), ())
    _sensors: _SensorRows = field(default_factory=lambda: _SensorRows.of((), ()))
    # The cells that last saw each person (key: global id), as bits 1 << (cell code % 64), where they saw the
    # torso then (world metres, the mean of their views), whether one of them saw it clearly (not inferred),
    # and when.
    _last_seen_by: KeyedTable = field(default_factory=lambda: KeyedTable(
        {"cells": np.int64(0), "torso_m": np.full(3, np.nan), "torso_clear": False, "at_s": -math.inf}))
    _codes: CellCodes = field(default_factory=CellCodes)
    # Who was who in the last merge: person ids (P,), the views' cells, their user ids (P, V).
    _pairs: tuple[np.ndarray, tuple[str, ...], np.ndarray] = field(
        default_factory=lambda: (np.zeros(0, np.int64), (), np.zeros((0, 0), np.int64)))

    @property
    def period_s(self) -> float:
        return 1.0 / self.rate_hz

    def submit(self, frame: Frame, now: float) -> Frame | None:
        """Take a cell's frame; return the merged frame if every tracking cell has now delivered, or if this
        cell has people to report again before the others delivered: then a period has passed, and a late
        cell (a stalled link, a slow child) must not hold its news back until the deadline."""
        if frame.cell not in self.world_from_cell:
            self.stats.rejected += 1
            raise FrameError(f"node {self.name}: frame from unknown cell {frame.cell!r}")
        world = transform_frame(frame, self.world_from_cell[frame.cell])
        tracking = world.user_ids.shape[0] > 0
        previous = self._latest.get(frame.cell)
        # Only news is urgent: a cell that sees nobody merging early would just age everyone else's data.
        overdue = tracking and previous is not None and previous.received > self._last_merge
        self._latest[frame.cell] = _Latest(world, now, tracking)
        if self._started is None:
            self._started = now
        if overdue or self._all_delivered(now):
            return self._merge(now)
        return None

    def poll(self, now: float) -> Frame | None:
        """Merge whatever is valid once the deadline (1.5 periods after the last merge) has passed."""
        deadline = self.next_deadline()
        if deadline is not None and now >= deadline:
            return self._merge(now)
        return None

    def next_deadline(self) -> float | None:
        """When :meth:`poll` will next merge, or None before the first frame."""
        if self._started is None:
            return None
        return max(self._last_merge, self._started) + DEADLINE_PERIODS * self.period_s

    def profiles_for(self, cells: Collection[str]) -> dict[str, dict[int, np.ndarray]]:
        """The skeleton profiles the strategy has learned, for each of ``cells`` (nodes below) keyed by
        that cell's own id of the person, as of the last merge: what to hand down the tree."""
        if not isinstance(self.strategy, ProfilingStrategy):
            return {}
        learned = self.strategy.skeleton_profiles()
        people, view_cells, local_ids = self._pairs
        handed: dict[str, dict[int, np.ndarray]] = {}
        for v, cell in enumerate(view_cells):
            if cell not in cells:
                continue
            for p in np.flatnonzero(local_ids[:, v] >= 0):
                if int(people[p]) in learned:
                    handed.setdefault(cell, {})[int(local_ids[p, v])] = learned[int(people[p])]
        return handed

    def adopt_profiles(self, profiles: Mapping[int, np.ndarray]) -> int:
        """Hold this node's people (by its own ids) to skeleton profiles learned above it; how many of
        them the strategy tracks (none if it keeps no profiles)."""
        if not isinstance(self.strategy, ProfilingStrategy):
            return 0
        return self.strategy.adopt_profiles(profiles)

    def alive_cells(self, now: float) -> list[str]:
        """Cells whose latest frame is still valid (at most two periods old)."""
        horizon = self._valid_since(now)
        return [c for c, latest in self._latest.items() if latest.received >= horizon]

    def _valid_since(self, now: float) -> float:
        """The oldest arrival time of a frame still valid at ``now``."""
        return now - VALID_PERIODS * self.period_s

    def _all_delivered(self, now: float) -> bool:
        """Whether every valid cell that tracks someone (every valid cell, if none does) has delivered since
        the last merge; right after start-up, cells that have not spoken yet are waited for as well."""
        # A cell counts as delivered strictly after the last merge: a frame that arrives at the very instant
        # of a merge, after it, belongs to the next round, so cells read together stay in the same round.
        started = now if self._started is None else self._started
        unheard = not self.world_from_cell.keys() <= self._latest.keys()
        if unheard and now < started + VALID_PERIODS * self.period_s:
            return False
        horizon, merged = self._valid_since(now), self._last_merge
        alive = [latest for latest in self._latest.values() if latest.received >= horizon]
        tracking = [latest for latest in alive if latest.tracking] or alive
        return all(latest.received > merged for latest in tracking)

    def _merge(self, now: float) -> Frame:
        started = time.perf_counter()
        horizon = self._valid_since(now)
        valid = [latest for latest in self._latest.values() if latest.received >= horizon]
        frames = [latest.frame for latest in valid if latest.tracking]
        silent = tuple(c for c, latest in self._latest.items() if latest.received < horizon)
        merged = self._merge_frames(frames, silent, now, self._as_of(frames, valid, now))
        self._last_merge, self._last_as_of = now, merged.timestamp
        self._sequence += 1
        self.stats.merges += 1
        self.stats.merge_seconds += time.perf_counter() - started
        self.stats.last_users = merged.n_users
        return merged

    def _as_of(self, frames: list[Frame], valid: list[_Latest], now: float) -> float:
        """The time a merge at ``now`` shows the world at: that of its newest sighting (frames: those that
        track someone); with none, the last merge's advanced by the time since, up to the newest valid
        frame."""
        if frames:
            return max(f.timestamp for f in frames)
        # Not the time of the merge: a frame that shows nobody stamped so would claim a moment no sensor has
        # seen yet, and the sighting that comes in next, older than that, would seem to go back in time. Nor
        # the newest frame's alone: people kept in the merge while unseen would then leap from one sensor's
        # clock to another's (each lags by its own latency).
        newest = max((latest.frame.timestamp for latest in valid), default=now)
        if math.isfinite(self._last_as_of):
            return min(newest, self._last_as_of + (now - self._last_merge))
        return newest

    def _merge_frames(self, frames: list[Frame], silent: tuple[str, ...], now: float, as_of: float) -> Frame:
        """Merge ``frames`` at ``now``; ``silent``: the cells whose latest frame is no longer valid; as_of: the
        time the merge shows the world at (:meth:`_as_of`)."""
        sightings = Sightings.of_frames(frames)
        sensors = self._sensor_rows(sightings.cells)
        answer = self.identities.assign(sightings, now, sensors.sensors)
        ids = answer.ids
        people = _distinct(np.concatenate((ids, self._still_here(answer, silent, now))))
        if people.size == 0:
            self._pairs = (people, (), np.zeros((0, 0), np.int64))
            return Frame.empty(self.name, as_of, self._sequence)
        views = self._gather(sightings, ids, people, sensors, as_of)
        self._pairs = (people, views.view_cells, views.local_ids)
        self._remember_cells(views, answer.unseen, now)
        m = self.strategy(views)
        placed = m.position_confidence.max(axis=1) > 0
        # People not yet confirmed are merged but not output: a strategy's filters and decisions then have a
        # frame's history behind them at the first frame it shows (where someone walks, which a mirror
        # decision goes by).
        if not answer.confirmed.all():
            placed &= ~_members(people, ids[~answer.confirmed])
        if not placed.any():
            return Frame.empty(self.name, as_of, self._sequence)
        if placed.all():
            placed = slice(None)
        return Frame(
            cell=self.name,
            timestamp=as_of,
            sequence=self._sequence,
            user_ids=people[placed],
            positions=m.positions[placed],
            rotations=m.rotations[placed],
            position_confidence=m.position_confidence[placed],
            rotation_confidence=m.rotation_confidence[placed],
            weights=m.weights[placed],
        )

    def _still_here(self, answer: Assignment, silent: tuple[str, ...], now: float) -> np.ndarray:
        """The people no cell saw in this merge at ``now`` whom it keeps (ids); ``silent``: the cells whose
        latest frame is no longer valid."""
        # A tracker drops people for a moment now and then (at the edge of its view, handing over), and a
        # link stalls (a lost packet costs TCP a retransmission): people not seen but predicted inside a
        # sensor's view (at the height of their torso), or hidden behind someone's body, or last seen by a
        # cell that has gone silent, stay in the merge, and a strategy that can predict them (wamt bridges
        # short gaps) keeps them in the output.
        # Whoever walked out of every view goes, and does not come back by being predicted into a view that
        # shows nobody there: they are not there (they turned, or stopped). So, after a tracker's moment, does
        # someone whose torso the trackers last inferred at a view's edge, not hidden: they were walking out
        # of it, and a prediction inside it is the inward drift of a half-seen body's centre.
        if answer.unseen.size == 0:  # mostly: everyone is in view
            return answer.unseen
        covered = self._covered(self._at_torso_height(answer.unseen, answer.unseen_centres))
        covered &= _members(answer.unseen, self._pairs[0])
        if covered.any():
            covered[covered] = ~self._left_at_an_edge(answer.unseen[covered], now)
        return answer.unseen[covered | answer.hidden | self._silenced(answer.unseen, silent)]

    def _gather(self, sightings: Sightings, ids: np.ndarray, people: np.ndarray, sensors: _SensorRows,
                as_of: float) -> Views:
        """Arrange the sighted users (ids: the person each is) as (people, views, joints, ...) with
        confidence 0 where unseen; sensors: :meth:`_sensor_rows` of the views; as_of: the merge's time."""
        n_people, n_views = people.size, sightings.n_views
        # The user in each (person, view) place, -1 for none: the tracker matches a person at most once per
        # view, so no two users share a place.
        user = np.full((n_people, n_views), -1, dtype=np.intp)
        user[np.searchsorted(people, ids), sightings.view] = np.arange(ids.size)
        shape = (n_people, n_views, sightings.positions.shape[1])
        positions, rotations = np.empty((*shape, 3)), np.empty((*shape, 4))
        pconf, rconf, weights = np.empty(shape), np.empty(shape), np.empty(shape)
        local_ids = np.empty(shape[:2], dtype=np.int64)
        _arrange(user, sightings.positions, sightings.rotations, sightings.position_confidence,
                 sightings.rotation_confidence, sightings.weights, sightings.user_ids,
                 positions, rotations, pconf, rconf, weights, local_ids)
        return Views(
            positions, rotations, pconf, rconf, weights,
            person_ids=people, view_cells=sightings.cells, local_ids=local_ids,
            view_times=sightings.timestamps,
            sensor_positions=sensors.sensors.positions,
            sensor_axes=sensors.sensors.axes,
            noise_m=sensors.noise_m,
            noise_per_m2=sensors.noise_per_m2,
            time=as_of,
        )

    def _silenced(self, unseen: np.ndarray, silent: tuple[str, ...]) -> np.ndarray:
        """(k,) whether each of the ``unseen`` people was last seen by one of the ``silent`` cells."""
        if not silent or unseen.size == 0:
            return np.zeros(unseen.size, dtype=bool)
        silent_bits = np.bitwise_or.reduce(_cell_bits(self._codes(silent)))
        rows = self._last_seen_by.find(unseen)
        known = rows >= 0
        if not known.any():
            return known
        last = np.where(known, self._last_seen_by.columns["cells"][np.maximum(rows, 0)], 0)
        return (last & silent_bits) != 0

    def _at_torso_height(self, people: np.ndarray, centres: np.ndarray) -> np.ndarray:
        """(k, 3) the predicted body centres (k, 3) of ``people`` (ids) raised or lowered to their torso's
        height when last seen. Close to a sensor, its view holds the torso of someone standing there but not
        the centre of their body (the mean of torso, waist, neck and hips): that is below the view."""
        rows = self._last_seen_by.find(people)
        height = np.where(rows >= 0, self._last_seen_by.columns["torso_m"][np.maximum(rows, 0), 1], np.nan)
        raised = centres.copy()
        raised[:, 1] = np.where(np.isfinite(height), height, centres[:, 1])
        return raised

    def _left_at_an_edge(self, people: np.ndarray, now: float) -> np.ndarray:
        """(k,) whether the views last saw each of ``people`` (ids), more than _EDGE_DROPOUT_S before ``now``,
        with their torso inferred, not clear, within a tracker's inferring margin of a view's edge (or
        nowhere)."""
        rows = self._last_seen_by.find(people)
        known, rows = rows >= 0, np.maximum(rows, 0)
        columns = self._last_seen_by.columns
        inferred = known & ~columns["torso_clear"][rows] & (now - columns["at_s"][rows] > _EDGE_DROPOUT_S)
        if inferred.any():
            inferred[inferred] = ~self._covered(columns["torso_m"][rows[inferred]], inset=True)
        return inferred

    def _remember_cells(self, views: Views, unseen: np.ndarray, now: float) -> None:
        """Note the cells that saw each person of this merge at ``now``, and how; forget people no longer
        tracked."""
        table = self._last_seen_by
        if len(table) > views.person_ids.size + unseen.size:
            table.keep(_members(table.keys, views.person_ids) | _members(table.keys, unseen))
        seeing = np.where(views.local_ids >= 0, _cell_bits(self._codes(views.view_cells)), 0)
        cells = np.bitwise_or.reduce(seeing, axis=1) if seeing.shape[1] else np.zeros(seeing.shape[0], np.int64)
        seen = cells != 0
        rows = table.rows(views.person_ids[seen])  # first: adding rows replaces the columns
        table.columns["cells"][rows] = cells[seen]
        table.columns["torso_m"][rows] = views.joint_mean_m(_TORSO)[seen]
        table.columns["torso_clear"][rows] = (views.position_confidence[seen, :, _TORSO] >= 1.0).any(axis=1)
        table.columns["at_s"][rows] = now

    def _covered(self, points: np.ndarray, inset: bool = False) -> np.ndarray:
        """(k,) whether world points (k, 3) lie in the view of a cell whose sensor model is known, as far as
        its calibration tells; inset: by more than the margin where its tracker infers joints."""
        covered = np.zeros(points.shape[0], dtype=bool)
        if points.shape[0] == 0:
            return covered
        for cell, model in self.sensors.items():
            if cell in self.world_from_cell:
                in_cell = self.world_from_cell[cell].inverse().apply_points(points)
                covered |= model.covers(in_cell, -model.inferred_margin_deg if inset else _VIEW_EDGE_SLACK_DEG)
        return covered

    def _sensor_rows(self, cells: tuple[str, ...]) -> _SensorRows:
        """Each cell's sensor in world coordinates."""
        transforms = tuple(map(self.world_from_cell.__getitem__, cells))
        models = tuple(map(self.sensors.get, cells))
        # The same cells mostly merge round after round, but the calibration can be replaced while the
        # node runs (state from the parent): the rows hold for the very transforms and models they came from.
        if (transforms, models) != self._sensor_sources:
            self._sensor_sources, self._sensors = (transforms, models), _SensorRows.of(transforms, models)
        return self._sensors


@dataclass(frozen=True)
class _SensorRows:
    """One sensor per view, world coordinates (see :class:`Sensors`), and its noise model: noise_m,
    noise_per_m2 (views,); NaN for a cell with no sensor model. One contiguous array each, as the merge's
    kernels take them: nothing writes them."""

    sensors: Sensors
    noise_m: np.ndarray
    noise_per_m2: np.ndarray

    @classmethod
    def of(cls, transforms: tuple[Transform, ...], models: tuple[SensorModel | None, ...]) -> _SensorRows:
        if not transforms:
            none = np.zeros(0)
            return cls(Sensors(np.zeros((0, 3)), np.zeros((0, 3)), none, none), none, none)
        has_model = np.array([m is not None for m in models])
        numbers = np.array([(m.noise_m, m.noise_per_m2, m.range_max_m, m.fov_h_deg) if m is not None
                            else (np.nan,) * 4 for m in models])
        positions = np.stack([t.translation for t in transforms])
        axes = quaternion.rotate(np.stack([t.rotation for t in transforms]), _VIEW_AXIS)
        positions[~has_model] = axes[~has_model] = np.nan
        noise_m, noise_per_m2, range_m, fov_h_deg = map(np.ascontiguousarray, numbers.T)
        return cls(Sensors(positions, axes, range_m, fov_h_deg), noise_m, noise_per_m2)


@Kernel
def _arrange(user, positions, rotations, pconf, rconf, weights, user_ids,
             out_pos, out_rot, out_pconf, out_rconf, out_weights, out_ids):
    """The users' values (users, ...) into their places (people, views, ...) given by user (people, views),
    -1 for none: there NaN positions and rotations, confidence and weight 0 and local id -1."""
    n_people, n_views, n_joints = out_pconf.shape
    for p in range(n_people):
        for v in range(n_views):
            u = user[p, v]
            out_ids[p, v] = -1 if u < 0 else user_ids[u]
            for j in range(n_joints):
                if u < 0:
                    for axis in range(3):
                        out_pos[p, v, j, axis] = np.nan
                    for axis in range(4):
                        out_rot[p, v, j, axis] = np.nan
                    out_pconf[p, v, j] = out_rconf[p, v, j] = out_weights[p, v, j] = 0.0
                else:
                    for axis in range(3):
                        out_pos[p, v, j, axis] = positions[u, j, axis]
                    for axis in range(4):
                        out_rot[p, v, j, axis] = rotations[u, j, axis]
                    out_pconf[p, v, j], out_rconf[p, v, j] = pconf[u, j], rconf[u, j]
                    out_weights[p, v, j] = weights[u, j]


def _distinct(values: np.ndarray) -> np.ndarray:
    """The distinct ``values`` (n,) in order: np.unique without the generality it pays for."""
    ordered = np.sort(values)
    first = np.ones(ordered.size, dtype=bool)
    first[1:] = ordered[1:] != ordered[:-1]
    return ordered[first]


def _members(values: np.ndarray, of: np.ndarray) -> np.ndarray:
    """(n,) whether each of ``values`` is one of ``of``: for a merge's few ids, comparing every pair costs
    a fifth of what np.isin's sorting does."""
    return (values[:, None] == of[None, :]).any(axis=1)


def _cell_bits(codes: np.ndarray) -> np.ndarray:
    """One bit per cell code; codes 64 apart share a bit, which at worst keeps someone predicted a while
    longer."""
    return np.left_shift(np.int64(1), codes % 64)
