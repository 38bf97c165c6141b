"""NTU RGB+D .skeleton import: the format as documented, every kind of malformed file, and a synthetic
two-camera performance imported, recorded and fused back into one person."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from wamt import merge
from wamt import quaternion as q
from wamt.cli import main
from wamt.errors import FrameError, SourceError
from wamt.export import fuse_recording
from wamt.joint_maps import KINECT_V2
from wamt.joints import JOINT_NAMES, N_JOINTS, PARENTS, REST_OFFSETS_M, joint_index
from wamt.recording import read_header, read_records
from wamt.rig import load_rig
from wamt.sources.ntu import NTU_RATE_HZ, import_ntu, read_ntu

KINECT = KINECT_V2.source_names
BODY_ID = 72057594037931101  # Kinect v2 body ids are this wide
_ZERO_ORIENTATION = ("Head", "HandTipLeft", "ThumbLeft", "HandTipRight", "ThumbRight", "FootLeft", "FootRight")


def joint_lines(positions: np.ndarray, wxyz: np.ndarray, states: np.ndarray) -> list[str]:
    """25 joint lines: x y z, made-up depth and colour pixels, orientation w x y z, trackingState."""
    return [
        f"{x:.6f} {y:.6f} {z:.6f} 250.1 200.2 1000.3 500.4 {w:.6f} {qx:.6f} {qy:.6f} {qz:.6f} {s}"
        for (x, y, z), (w, qx, qy, qz), s in zip(positions, wxyz, states)
    ]


def ntu_text(frames: list[list[tuple[int, list[str]]]]) -> str:
    """A .skeleton file: per frame a list of (body id, its 25 joint lines)."""
    lines = [str(len(frames))]
    for bodies in frames:
        lines.append(str(len(bodies)))
        for body_id, joints in bodies:
            lines += [f"{body_id} 0 1 1 1 1 0 -0.4226183 0.1332959 2", str(len(joints)), *joints]
    return "\n".join(lines) + "\n"


def still_body(z: float = 2.5, state: int = 2) -> list[str]:
    """A body standing z metres in front of the camera, every joint in state ``state``."""
    positions = np.column_stack([np.linspace(-0.3, 0.3, 25), np.linspace(-0.9, 0.7, 25), np.full(25, z)])
    wxyz = np.tile([1.0, 0.0, 0.0, 0.0], (25, 1))
    return joint_lines(positions, wxyz, np.full(25, state))


def write(tmp_path, text: str, name: str = "S001C001P001R001A001.skeleton"):
    path = tmp_path / name
    path.write_text(text)
    return path


# The format


def test_joints_map_to_the_canonical_skeleton_with_tracking_states_as_confidence(tmp_path):
    positions = np.column_stack([np.arange(25) * 0.01, np.arange(25) * 0.02, 2.0 + np.arange(25) * 0.001])
    angle = 0.3
    wxyz = np.tile([math.cos(angle / 2), 0.0, math.sin(angle / 2), 0.0], (25, 1))
    wxyz[KINECT.index("FootLeft")] = 0.0
    states = np.full(25, 2)
    states[KINECT.index("ElbowLeft")] = 1
    states[KINECT.index("KneeRight")] = 0
    path = write(tmp_path, ntu_text([[(BODY_ID, joint_lines(positions, wxyz, states))]]))
    (frame,) = read_ntu(path, "C001")
    assert frame.cell == "C001" and frame.user_ids.tolist() == [1]
    conf = dict(zip(JOINT_NAMES, frame.position_confidence[0]))
    assert conf["left_elbow"] == 0.5 and conf["right_knee"] == 0.0 and conf["head"] == 1.0
    assert conf["left_collar"] == 0.0  # Kinect v2 has no collar joints
    head = joint_index("head")
    np.testing.assert_allclose(frame.positions[0, head], positions[KINECT.index("Head")], atol=1e-6)
    assert np.isnan(frame.positions[0, joint_index("right_knee")]).all()
    # w x y z in the file, x y z w in a frame
    torso = frame.rotations[0, joint_index("torso")]
    np.testing.assert_allclose(torso, [0.0, math.sin(angle / 2), 0.0, math.cos(angle / 2)], atol=1e-6)
    assert frame.rotation_confidence[0, joint_index("left_foot")] == 0.0  # the zero quaternion: none
    assert frame.rotation_confidence[0, joint_index("left_elbow")] == 0.5


def test_frames_are_30_hz_from_the_frame_index_and_bodies_number_users_by_first_sight(tmp_path):
    frames = [[(BODY_ID, still_body())], [], [(BODY_ID + 7, still_body(3.0)), (BODY_ID, still_body())]]
    (first, empty, third) = read_ntu(write(tmp_path, ntu_text(frames)), "C001")
    assert [first.timestamp, empty.timestamp, third.timestamp] == [0.0, 1 / NTU_RATE_HZ, 2 / NTU_RATE_HZ]
    assert [first.sequence, empty.sequence, third.sequence] == [0, 1, 2]
    assert empty.is_empty
    assert third.user_ids.tolist() == [2, 1]


def test_the_cameras_of_one_performance_become_cells_named_after_them(tmp_path):
    text = ntu_text([[(BODY_ID, still_body())]])
    paths = [write(tmp_path, text, f"S003C00{c}P002R001A013.skeleton") for c in (3, 1, 2)]
    imported = import_ntu(paths)
    assert imported.name == "S003P002R001A013" and imported.rate_hz == NTU_RATE_HZ
    assert list(imported.frames) == ["C001", "C002", "C003"]


# Malformed files: every error names the file and the line


_GOOD = ntu_text([[(BODY_ID, still_body())], [(BODY_ID, still_body())]])
# Lines (1-based): 1 frame count, 2 body count, 3 body line, 4 joint count, 5-29 joints, 30 the next frame.
_LINES = _GOOD.splitlines()


def _replace(line: int, text: str) -> str:
    lines = list(_LINES)
    lines[line - 1] = text
    return "\n".join(lines) + "\n"


MALFORMED = {
    "empty file": ("", "truncated: the file ends after line 0; expected the frame count"),
    "frame count not a number": (_replace(1, "two"), "line 1: expected the frame count"),
    "negative frame count": (_replace(1, "-2"), "line 1: expected the frame count"),
    "truncated in a joint": ("\n".join(_LINES[:40]) + "\n", "truncated: the file ends after line 40; "
                             "expected a joint of body 0 of frame 1"),
    "truncated mid-line": ("\n".join(_LINES[:40]) + "\n0.1 0.2", "line 41: a joint of body 0 of frame 1: "
                           "expected 12 fields, got 2"),
    "frame count too large": (_replace(1, "3"), "truncated: the file ends after line 57; "
                              "expected the body count of frame 2"),
    "frame count too small": (_replace(1, "1"), "line 30: content after the last frame"),
    "more bodies than Kinect tracks": (_replace(2, "7"), "line 2: expected the body count of frame 0 "
                                       "(an integer 0..6)"),
    "body count too large": (_replace(2, "2"), "line 30: the line of body 1 of frame 0: "
                             "expected 10 fields, got 1"),
    "body line too short": (_replace(3, "72057594037931101 0 1 1"), "line 3: the line of body 0 of frame 0: "
                            "expected 10 fields, got 4"),
    "body id not an integer": (_replace(3, "7.5 0 1 1 1 1 0 -0.42 0.13 2"),
                               "line 3: the line of body 0 of frame 0: bodyID '7.5' is not a non-negative"),
    "joint count not 25": (_replace(4, "24"), "line 4: body 0 of frame 0 has 24 joints; Kinect v2 bodies have 25"),
    "joint line too long": (_replace(7, _LINES[6] + " 0"), "line 7: a joint of body 0 of frame 0: "
                            "expected 12 fields, got 13"),
    "not a number": (_replace(8, _LINES[7].replace("2.500000", "2,5")), "line 8: a joint of body 0 of frame 0: "
                     "field 3 '2,5' is not a number"),
    "NaN": (_replace(9, _LINES[8].replace("2.500000", "nan")), "line 9: a joint of body 0 of frame 0: "
            "field 3 is 'nan'; expected a finite number"),
    "infinity": (_replace(9, _LINES[8].replace("2.500000", "inf")), "line 9: a joint of body 0 of frame 0: "
                 "field 3 is 'inf'; expected a finite number"),
    "tracking state 3": (_replace(10, _LINES[9][:-1] + "3"), "line 10: trackingState 3; expected 0, 1 or 2"),
    "orientation not a unit quaternion": (
        _replace(11, _LINES[10].replace("1.000000 0.000000", "0.900000 0.000000")),
        "line 11: orientation of norm 0.900000 is not a unit quaternion",
    ),
    "the same body twice in a frame": (
        ntu_text([[(BODY_ID, still_body()), (BODY_ID, still_body())]]),
        "line 30: frame 0 has body 72057594037931101 twice",
    ),
}


@pytest.mark.parametrize("case", MALFORMED)
def test_malformed_files_raise_errors_naming_file_and_line(tmp_path, case):
    text, message = MALFORMED[case]
    path = write(tmp_path, text)
    with pytest.raises(FrameError) as err:
        read_ntu(path, "C001")
    assert str(err.value).startswith(f"{path}: ")
    assert message in str(err.value)


def test_the_good_file_behind_the_malformed_ones_reads(tmp_path):
    assert len(read_ntu(write(tmp_path, _GOOD), "C001")) == 2


def test_binary_garbage_and_missing_files_are_refused(tmp_path):
    path = tmp_path / "S001C001P001R001A001.skeleton"
    path.write_bytes(b"\x89PNG\r\n\x1a\n\xff")
    with pytest.raises(FrameError, match="not an NTU .skeleton text file"):
        read_ntu(path, "C001")
    with pytest.raises(SourceError, match="cannot read"):
        read_ntu(tmp_path / "missing.skeleton", "C001")


@pytest.mark.parametrize("names, message", [
    ((), "no NTU .skeleton files given"),
    (("walk.skeleton",), "not an NTU RGB+D file name"),
    (("S001C001P001R001A001.skeleton", "S001C002P001R001A002.skeleton"), "files of different performances"),
    (("S001C001P001R001A001.skeleton", "sub/S001C001P001R001A001.skeleton"), "camera C001 is given twice"),
])
def test_files_that_are_not_the_cameras_of_one_performance_are_refused(tmp_path, names, message):
    (tmp_path / "sub").mkdir()
    paths = [write(tmp_path, ntu_text([]), name) for name in names]
    with pytest.raises(SourceError, match=re.escape(message)):
        import_ntu(paths)


# A synthetic performance seen by two cameras, imported and fused


RIG = """
[rig]
name = "ntu-two"
rate_hz = 30
master = "C001"

[[cell]]
name = "C001"
placement = { position = [0.0, 0.8, 0.0] }

[[cell]]
name = "C002"
placement = { position = [2.5, 0.8, 2.5], orientation = [-90.0, 5.0, 0.0] }
"""
N_FRAMES = 45
# Write precision (6 decimals: 0.5 um per axis) plus the recording's wire steps (0.1 mm: 0.05 mm per
# axis); a fused joint is a mean of views, so it is no further off than one view: sqrt(3) * 0.0505 mm.
POSITION_TOLERANCE_M = math.sqrt(3) * (0.5e-6 + 0.05e-3)
# Quaternion components are written to 0.5e-6 and sent as int16 steps of 1/32767 (half a step off at
# most); the angle between unit quaternions is at most 2 |dq| = 2 * 2 * (0.5e-6 + 0.5 / 32767) rad.
ANGLE_TOLERANCE_RAD = 4 * (0.5e-6 + 0.5 / 32767)


def _truth(k: int) -> tuple[np.ndarray, np.ndarray]:
    """World positions (24, 3) and rotations (24, 4) of the canonical joints at frame k: a person
    walking along +X at 1 m/s while turning, each joint bent differently."""
    t = k / NTU_RATE_HZ
    yaw = q.from_yaw_pitch_roll(np.array([40.0 * t, 0.0, 0.0]))
    positions = np.zeros((N_JOINTS, 3))
    for j in _parents_first():
        if PARENTS[j] >= 0:
            positions[j] = positions[PARENTS[j]] + REST_OFFSETS_M[j]
    root = np.array([-0.5 + t, 1.0, 2.5])
    positions = root + q.rotate(yaw, positions)
    bends = q.from_axis_angle(np.array([1.0, 0.0, 0.0]), 0.05 * np.arange(N_JOINTS) + 0.2 * t)
    return positions, q.multiply(yaw, bends)


def _parents_first() -> list[int]:
    order: list[int] = []
    while len(order) < N_JOINTS:
        order += [j for j in range(N_JOINTS) if j not in order and (PARENTS[j] < 0 or PARENTS[j] in order)]
    return order


def _kinect(positions: np.ndarray, rotations: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Kinect v2 joints (25, 3) and w x y z orientations (25, 4) from canonical ones; Kinect's own neck
    and thumbs, which wamt does not use, are put near the head and hands."""
    table = {source: joint_index(joint) for joint, (source,) in KINECT_V2.table.items()}
    rows = [table.get(name) for name in KINECT]
    extra = {"Neck": "head", "ThumbLeft": "left_hand", "ThumbRight": "right_hand"}
    rows = [joint_index(extra[n]) if r is None else r for n, r in zip(KINECT, rows)]
    kin_pos = positions[rows] + np.array([[0.0, -0.05, 0.0] if n in extra else [0.0, 0.0, 0.0] for n in KINECT])
    kin_rot = rotations[rows][:, [3, 0, 1, 2]]
    kin_rot[[KINECT.index(n) for n in _ZERO_ORIENTATION]] = 0.0
    return kin_pos, kin_rot


def _camera_file(tmp_path, camera: str, cell_from_world, states: np.ndarray, body_id: int):
    frames = []
    for k in range(N_FRAMES):
        positions, rotations = _truth(k)
        pos, wxyz = _kinect(cell_from_world.apply_points(positions), cell_from_world.apply_rotations(rotations))
        nonzero = np.abs(wxyz).sum(axis=1) > 0
        wxyz[~nonzero] = 0.0
        wxyz[nonzero & (wxyz[:, 0] < 0)] *= -1  # Kinect writes w >= 0; the same rotation either way
        untracked = states == 0
        pos[untracked] = [0.0, 0.0, 0.0]  # what a sensor reports for a joint it lost
        frames.append([(body_id, joint_lines(pos, wxyz, states))])
    return write(tmp_path, ntu_text(frames), f"S001{camera}P001R001A001.skeleton")


def test_a_two_camera_performance_fuses_into_one_person_matching_the_truth(tmp_path):
    rig_path = tmp_path / "ntu-two.toml"
    rig_path.write_text(RIG)
    world = load_rig(rig_path).world_from_cell()
    states_1, states_2 = np.full(25, 2), np.full(25, 2)
    states_1[KINECT.index("KneeRight")] = 0  # only camera 2 sees the right knee
    states_2[KINECT.index("ElbowLeft")] = 1  # camera 2 only infers the left elbow; camera 1 sees it
    paths = [
        _camera_file(tmp_path, "C001", world["C001"].inverse(), states_1, BODY_ID),
        _camera_file(tmp_path, "C002", world["C002"].inverse(), states_2, BODY_ID + 3),
    ]
    out = tmp_path / "performance.wamtrec"
    assert main(["import", str(out), "--ntu", *map(str, paths)]) == 0
    assert set(read_header(out).world_from_cell) == {"C001", "C002"}
    assert len(list(read_records(out))) == 2 * N_FRAMES

    merged = fuse_recording(out, world, strategy=merge.strategy("paper"))
    # After the last frames the node merges once more at its deadline, from the same (still valid) frames.
    assert len({f.timestamp for f in merged}) == N_FRAMES
    # Clearly seen (IdentityParams.confirm_clear_share), the person is reported from the first merge on.
    start = merged[0].timestamp
    assert {tuple(f.user_ids.tolist()) for f in merged} == {(merged[0].user_ids[0],)}
    mapped = KINECT_V2.mapped
    for frame in merged:
        k = round((frame.timestamp - start) * NTU_RATE_HZ)
        positions, rotations = _truth(k)
        assert np.all(frame.position_confidence[0, mapped] == 1.0)
        assert np.all(frame.position_confidence[0, ~mapped] == 0.0)
        error = np.linalg.norm(frame.positions[0, mapped] - positions[mapped], axis=-1)
        assert error.max() <= POSITION_TOLERANCE_M
        has = frame.rotation_confidence[0] > 0
        angle = q.angle_between(frame.rotations[0, has], rotations[has])
        assert angle.max() <= ANGLE_TOLERANCE_RAD
    no_orientation = [joint_index(j) for j in ("head", "left_fingertip", "right_foot")]
    assert np.all(merged[0].rotation_confidence[0, no_orientation] == 0.0)
