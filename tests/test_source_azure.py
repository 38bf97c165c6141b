"""Azure Kinect Body Tracking import (the offline processor sample's JSON): units, axes, confidence
levels, timestamps, every kind of malformed document, and the way into replay."""

from __future__ import annotations

import copy
import json
import math

import numpy as np
import pytest

from wamt import merge
from wamt import quaternion as q
from wamt.cli import main
from wamt.errors import FrameError, SourceError
from wamt.export import fuse_recording
from wamt.joint_maps import AZURE_KINECT
from wamt.joints import JOINT_NAMES, joint_index
from wamt.recording import read_header
from wamt.sources.azure import AZURE_DEFAULT_RATE_HZ, import_azure, read_azure

AZURE = AZURE_KINECT.source_names
START_USEC = 1_566_722  # device time of a first frame; recordings do not start at 0


def body(body_id: int = 1, z_mm: float = 2000.0) -> dict:
    """A body as the sample writes it: positions in mm, orientations w x y z, levels MEDIUM."""
    return {
        "body_id": body_id,
        "joint_positions": [[10.0 * j, -5.0 * j, z_mm + j] for j in range(32)],
        "joint_orientations": [[1.0, 0.0, 0.0, 0.0] for _ in range(32)],
        "confidence_level": [2] * 32,
    }


def document(*frames: list[dict], interval_usec: int = 33_333) -> dict:
    """The sample's document: calibration and joint names it writes besides the frames, then the frames."""
    return {
        "k4abt_sdk_version": "1.1.2",
        "source_file": "take.mkv",
        "camera_calibration": {"rotation": [1, 0, 0, 0, 1, 0, 0, 0, 1], "translation": [-32.0, -2.0, 4.0],
                               "fx": 605.0, "fy": 605.0, "cx": 639.0, "cy": 366.0},
        "joint_names": list(AZURE),
        "bone_list": [["SPINE_CHEST", "SPINE_NAVEL"]],
        "frames": [
            {"timestamp_usec": START_USEC + k * interval_usec, "frame_id": k, "num_bodies": len(bodies),
             "bodies": bodies}
            for k, bodies in enumerate(frames)
        ],
    }


def write(tmp_path, doc, name: str = "master.json"):
    path = tmp_path / name
    path.write_text(doc if isinstance(doc, str) else json.dumps(doc, indent=4))
    return path


def test_millimetres_in_the_depth_camera_frame_become_metres_in_the_cell_frame(tmp_path):
    (frame,) = read_azure(write(tmp_path, document([body()])), "master")
    head = joint_index("head")
    x, y, z = body()["joint_positions"][AZURE.index("HEAD")]
    # The depth camera has +X right and +Y down; a cell +X left and +Y up: half a turn about +Z.
    np.testing.assert_allclose(frame.positions[0, head], [-x / 1000, -y / 1000, z / 1000])
    assert frame.user_ids.tolist() == [1] and frame.cell == "master"
    np.testing.assert_allclose(frame.rotations[0, head], [0.0, 0.0, 1.0, 0.0])


def test_orientations_are_reordered_to_xyzw_and_turned_with_the_frame(tmp_path):
    b = body()
    angle = 0.4  # about the camera's +Y (down), which is the cell's -Y
    b["joint_orientations"][AZURE.index("NECK")] = [math.cos(angle / 2), 0.0, math.sin(angle / 2), 0.0]
    (frame,) = read_azure(write(tmp_path, document([b])), "master")
    neck = frame.rotations[0, joint_index("neck")]
    expected = q.multiply([0.0, 0.0, 1.0, 0.0], [0.0, math.sin(angle / 2), 0.0, math.cos(angle / 2)])
    np.testing.assert_allclose(neck, expected, atol=1e-12)
    # The joint's own axes land where the camera saw them, mapped into the cell frame.
    axes = np.eye(3)
    seen = q.rotate(np.array([0.0, math.sin(angle / 2), 0.0, math.cos(angle / 2)]), axes)
    np.testing.assert_allclose(q.rotate(neck, axes), seen * [-1.0, -1.0, 1.0], atol=1e-12)


def test_confidence_levels_none_low_medium_high_become_0_half_1_1(tmp_path):
    b = body()
    for name, level in (("ELBOW_LEFT", 0), ("KNEE_LEFT", 1), ("HEAD", 2), ("PELVIS", 3)):
        b["confidence_level"][AZURE.index(name)] = level
    (frame,) = read_azure(write(tmp_path, document([b])), "master")
    conf = dict(zip(JOINT_NAMES, frame.position_confidence[0]))
    assert (conf["left_elbow"], conf["left_knee"], conf["head"], conf["waist"]) == (0.0, 0.5, 1.0, 1.0)
    assert np.isnan(frame.positions[0, joint_index("left_elbow")]).all()
    assert frame.rotation_confidence[0, joint_index("left_knee")] == 0.5


def test_timestamps_are_device_microseconds_and_empty_frames_stay_empty(tmp_path):
    frames = read_azure(write(tmp_path, document([body(3)], [], [body(3), body(8, 2500.0)])), "master")
    assert [f.timestamp for f in frames] == pytest.approx([(START_USEC + k * 33_333) / 1e6 for k in range(3)])
    assert [f.sequence for f in frames] == [0, 1, 2]
    assert frames[1].is_empty and frames[2].user_ids.tolist() == [3, 8]


def test_devices_become_cells_named_after_their_files_at_the_measured_rate(tmp_path):
    doc = document([body()], [body()], [], [body()], interval_usec=66_667)
    imported = import_azure([write(tmp_path, doc, "master.json"), write(tmp_path, doc, "sub 1.json")])
    assert list(imported.frames) == ["master", "sub-1"]
    assert imported.rate_hz == pytest.approx(15.0, rel=1e-4)
    assert import_azure([write(tmp_path, document([body()]), "one.json")]).rate_hz == AZURE_DEFAULT_RATE_HZ


def test_an_import_replays_and_exports_through_the_recording(tmp_path):
    path = write(tmp_path, document(*([body(5)] for _ in range(20))))
    out = tmp_path / "take.wamtrec"
    assert main(["import", str(out), "--azure", str(path)]) == 0
    assert read_header(out).rate_hz == pytest.approx(30.0, rel=1e-4)
    merged = fuse_recording(out, strategy=merge.strategy("paper"))
    # Every joint tracked: no flicker, the person is reported from the first merge on.
    assert len({f.timestamp for f in merged}) == 20
    assert all(f.n_users == 1 for f in merged)
    head = joint_index("head")
    x, y, z = body()["joint_positions"][AZURE.index("HEAD")]
    np.testing.assert_allclose(merged[5].positions[0, head], [-x / 1000, -y / 1000, z / 1000], atol=1e-4)
    assert main(["export", str(out), "--csv", str(tmp_path / "take.csv")]) == 0
    assert main(["replay", str(out), "--fast"]) == 0
    assert main(["import", str(out), "--azure", str(path)]) == 2  # never overwrites


# Malformed documents: every error names the file and the field (or line and column)


def _good() -> dict:
    return document([body(1)], [body(1), body(2)])


def _broken(change) -> dict:
    doc = copy.deepcopy(_good())
    change(doc)
    return doc


def _set(path: str, value):
    def change(doc):
        *parents, last = path.split("/")
        target = doc
        for p in parents:
            target = target[int(p)] if p.isdigit() else target[p]
        if value is _DELETE:
            del target[int(last) if last.isdigit() else last]
        else:
            target[int(last) if last.isdigit() else last] = value
    return change


_DELETE = object()
_JOINTS = "frames/1/bodies/0/joint_positions"

_TRUNCATED = json.dumps(_good(), indent=4)[:700]
try:
    json.loads(_TRUNCATED)
except json.JSONDecodeError as _err:
    _WHERE = f"line {_err.lineno} column {_err.colno}"

MALFORMED = {
    "truncated JSON": (_TRUNCATED, f"{_WHERE}: not JSON"),
    "NaN": (json.dumps(_good()).replace("2001.0", "NaN", 1), "not standard JSON (NaN is not a JSON number)"),
    "not an object": ([1, 2], 'expected a JSON object with a "frames" list, got a list'),
    "no frames": (_broken(_set("frames", _DELETE)), "frames: missing required key"),
    "frames not a list": (_broken(_set("frames", {})), "frames: expected a list, got an object"),
    "frame not an object": (_broken(_set("frames/1", 7)), "frames[1]: expected an object, got a number"),
    "no timestamp": (_broken(_set("frames/1/timestamp_usec", _DELETE)), "frames[1].timestamp_usec: missing"),
    "timestamp a string": (_broken(_set("frames/1/timestamp_usec", "1600000")), "frames[1].timestamp_usec: "
                           "expected device time in microseconds >= 0, got '1600000' (string)"),
    "negative timestamp": (_broken(_set("frames/0/timestamp_usec", -1)), "frames[0].timestamp_usec: expected"),
    "time going back": (_broken(_set("frames/1/timestamp_usec", START_USEC)), "frames[1]: timestamp_usec is "
                        "not after the previous frame's"),
    "bodies not a list": (_broken(_set("frames/0/bodies", None)), "frames[0].bodies: expected a list, got null"),
    "wrong body count": (_broken(_set("frames/1/num_bodies", 3)), "frames[1].num_bodies: expected the number "
                         "of bodies listed, 2, got 3"),
    "no body id": (_broken(_set("frames/1/bodies/1/body_id", _DELETE)), "frames[1].bodies[1].body_id: missing"),
    "body id a boolean": (_broken(_set("frames/1/bodies/1/body_id", True)), "frames[1].bodies[1].body_id: "
                          "expected an integer 0..4294967295, got true (boolean)"),
    "negative body id": (_broken(_set("frames/1/bodies/1/body_id", -4)), "frames[1].bodies[1].body_id: expected"),
    "repeated body id": (_broken(_set("frames/1/bodies/1/body_id", 1)),
                         "frames[1].bodies: body ids [1, 1] repeat"),
    "31 joints": (_broken(lambda d: d["frames"][1]["bodies"][0]["joint_positions"].pop()),
                  "frames[1].bodies[0].joint_positions: expected 32 entries (one per joint), got 31"),
    "two coordinates": (_broken(_set(_JOINTS + "/5", [1.0, 2.0])), "frames[1].bodies[0].joint_positions[5]: "
                        "expected 3 numbers [x, y, z] in millimetres for SHOULDER_LEFT"),
    "a number as text": (_broken(_set(_JOINTS + "/7/2", "2007.0")), "frames[1].bodies[0].joint_positions[7][2]: "
                         "expected a finite number"),
    "a huge number": (_broken(_set(_JOINTS + "/7/2", 10**400)), "joint_positions[7][2]: expected a finite number"),
    "no orientations": (_broken(_set("frames/0/bodies/0/joint_orientations", _DELETE)),
                        "frames[0].bodies[0].joint_orientations: missing"),
    "not a unit quaternion": (_broken(_set("frames/0/bodies/0/joint_orientations/3", [0.5, 0.0, 0.0, 0.0])),
                              "frames[0].bodies[0].joint_orientations[3]: orientation of NECK has norm 0.500000"),
    "confidence level 4": (_broken(_set("frames/0/bodies/0/confidence_level/9", 4)),
                           "frames[0].bodies[0].confidence_level[9]: expected a confidence level 0..3"),
    "confidence level as float": (_broken(_set("frames/0/bodies/0/confidence_level/9", 2.0)),
                                  "frames[0].bodies[0].confidence_level[9]: expected a confidence level"),
    "no confidence levels": (_broken(_set("frames/0/bodies/0/confidence_level", _DELETE)),
                             "frames[0].bodies[0].confidence_level: missing required key"),
}


@pytest.mark.parametrize("case", MALFORMED)
def test_malformed_documents_raise_errors_naming_file_and_field(tmp_path, case):
    doc, message = MALFORMED[case]
    path = write(tmp_path, doc if isinstance(doc, str) else json.dumps(doc))
    with pytest.raises(FrameError) as err:
        read_azure(path, "master")
    assert str(err.value).startswith(f"{path}: ")
    assert message in str(err.value)


def test_the_good_document_behind_the_malformed_ones_reads(tmp_path):
    assert len(read_azure(write(tmp_path, _good()), "master")) == 2


def test_unreadable_files_and_name_clashes_are_refused(tmp_path):
    with pytest.raises(SourceError, match="cannot read"):
        read_azure(tmp_path / "missing.json", "x")
    (tmp_path / "bad.json").write_bytes(b"\xff\xfe{}")
    with pytest.raises(FrameError, match="not UTF-8 JSON"):
        read_azure(tmp_path / "bad.json", "x")
    (tmp_path / "a").mkdir()
    same = [write(tmp_path, _good(), "take.json"), write(tmp_path / "a", _good(), "take.json")]
    with pytest.raises(SourceError, match="would both become cell 'take'"):
        import_azure(same)
    with pytest.raises(SourceError, match="no Azure Kinect JSON files given"):
        import_azure([])
