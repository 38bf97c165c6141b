"""Export: fused people as BVH (checked by parsing it back) and as a CSV table."""

from __future__ import annotations

import csv

import numpy as np
import pytest

from wamt import merge
from wamt.bvh import load_bvh, parse_bvh, world_pose
from wamt.calibration import Transform
from wamt.cli import main
from wamt.export import CSV_COLUMNS, bvh_text, fuse_recording, person_tracks
from wamt.joints import JOINT_NAMES, N_JOINTS
from wamt.motion import GaitMotion
from wamt.pose import Frame
from wamt.recording import RecordingHeader, RecordingWriter

RATE = 30.0


def _truth_recording(path, seconds: float = 2.0) -> GaitMotion:
    """One noiseless cell at the world origin watching a walker: fused = truth."""
    gait = GaitMotion([(-1.0, 2.5), (1.0, 2.5)], 1.0)
    with RecordingWriter(path, RecordingHeader("truth", RATE, {"eye": Transform.identity()})) as writer:
        for k in range(int(seconds * RATE)):
            t = 1_000.0 + k / RATE
            p, q = gait.pose_at(k / RATE)
            ones = np.ones((1, N_JOINTS))
            writer.write(Frame.from_arrays("eye", t, k, np.array([7]), p[None], q[None], ones), t)
    return gait


def _bvh_positions(text: str) -> np.ndarray:
    clip = parse_bvh(text, scale_m=1.0)
    positions, _ = world_pose(clip)
    return positions[:, [clip.joint_names.index(n) for n in JOINT_NAMES]]


def test_bvh_of_a_consistent_skeleton_reproduces_its_positions(tmp_path):
    path = tmp_path / "truth.wamtrec"
    _truth_recording(path)
    # The paper's merge passes the recorded skeleton through unchanged: the BVH writer alone is tested.
    tracks = person_tracks(fuse_recording(path, strategy=merge.strategy("paper")))
    assert len(tracks) == 1
    track = tracks[0]
    assert len(track.times) >= 55
    error = np.linalg.norm(_bvh_positions(bvh_text(track, 1 / RATE)) - track.positions, axis=-1)
    assert np.max(error) < 0.002


def test_bvh_of_a_simulated_rig_stays_near_the_fused_positions(tmp_path):
    path = tmp_path / "sim.wamtrec"
    assert main(["record", str(path), "--duration", "3", "--fast"]) == 0
    track = person_tracks(fuse_recording(path))[0]
    error = np.linalg.norm(_bvh_positions(bvh_text(track, 1 / RATE)) - track.positions, axis=-1)
    seen = track.confidence > 0
    # Fused bone lengths vary with sensor noise while BVH bones are rigid: centimetres, not metres.
    assert np.median(error[seen]) < 0.2


def test_export_verb_writes_one_bvh_per_person_that_parses(tmp_path):
    path = tmp_path / "truth.wamtrec"
    _truth_recording(path, seconds=1.0)
    assert main(["export", str(path), "--bvh", str(tmp_path / "walk.bvh")]) == 0
    clip = load_bvh(tmp_path / "walk-person1.bvh", scale_m=1.0)
    assert clip.frame_time_s == pytest.approx(1 / RATE)
    assert set(JOINT_NAMES) <= set(clip.joint_names)
    assert clip.n_frames >= 25


def test_export_verb_writes_a_csv_row_per_frame_person_and_joint(tmp_path):
    path = tmp_path / "truth.wamtrec"
    _truth_recording(path, seconds=1.0)
    out = tmp_path / "walk.csv"
    assert main(["export", str(path), "--csv", str(out)]) == 0
    with open(out, newline="") as f:
        rows = list(csv.reader(f))
    assert tuple(rows[0]) == CSV_COLUMNS
    body = rows[1:]
    assert len(body) % N_JOINTS == 0 and len(body) >= 25 * N_JOINTS
    assert [r[3] for r in body[:N_JOINTS]] == list(JOINT_NAMES)
    assert all(float(r[11]) == 1.0 for r in body)


def test_export_needs_exactly_one_target(tmp_path):
    with pytest.raises(SystemExit):
        main(["export", str(tmp_path / "x.wamtrec")])
