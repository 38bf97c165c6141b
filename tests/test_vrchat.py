"""osc:profile=vrchat and osc:profile=vmt, read back by liblo's oscdump, and Unity's Euler order."""

from __future__ import annotations

import time

import numpy as np
import pytest
from oscpeer import OscDump, send_and_read

from frames import make_frame
from wamt import quaternion as q
from wamt.adapters.avatar import unity_pose
from wamt.adapters.osc import OscAdapter
from wamt.adapters.vmt import JOINTS as VMT_JOINTS
from wamt.adapters.vrchat import TRACKERS, euler_zxy_degrees
from wamt.joints import joint_index
from wamt.pose import Frame


def unity_euler(x_deg: float, y_deg: float, z_deg: float) -> np.ndarray:
    """Unity's Quaternion.Euler: about Z first, then X, then Y."""
    axis = np.eye(3)
    qx, qy, qz = (q.from_axis_angle(axis[i], np.radians(a)) for i, a in enumerate((x_deg, y_deg, z_deg)))
    return q.multiply(qy, q.multiply(qx, qz))


def test_euler_angles_compose_back_in_z_x_y_order() -> None:
    rng = np.random.default_rng(1)
    rotations = q.normalize(rng.normal(size=(200, 4)))
    for rotation, (x, y, z) in zip(rotations, euler_zxy_degrees(rotations)):
        assert q.angle_between(unity_euler(x, y, z), rotation) < 1e-6


@pytest.mark.peer
def test_vrchat_trackers_and_head_reach_oscdump_with_the_frame_timetag(oscdump: OscDump) -> None:
    frame = make_frame(3, seed=6, timestamp=time.time() - 0.3, all_tracked=True)
    lines = send_and_read(frame, oscdump, 2 * len(TRACKERS), profile="vrchat")
    pose = unity_pose(frame, 0)
    expected = {}
    for tracker, joint in TRACKERS:
        j = joint_index(joint)
        expected[f"/tracking/trackers/{tracker}/position"] = pose.positions[j]
        expected[f"/tracking/trackers/{tracker}/rotation"] = euler_zxy_degrees(pose.rotations[j])
    assert sorted(ln.address for ln in lines) == sorted(expected)
    for line in lines:
        assert line.types == "fff"
        assert abs(line.unix_time - frame.timestamp) < 1e-3
        np.testing.assert_allclose(line.args, expected[line.address], rtol=0, atol=2e-3, err_msg=line.address)
    hip = next(ln for ln in lines if ln.address == "/tracking/trackers/1/position")
    x, y, z = frame.positions[0, joint_index("waist")]
    np.testing.assert_allclose(hip.args, [x, y, -z], atol=1e-5)


@pytest.mark.peer
def test_vmt_trackers_reach_oscdump(oscdump: OscDump) -> None:
    frame = make_frame(1, seed=7, timestamp=time.time() - 0.3, all_tracked=True)
    lines = send_and_read(frame, oscdump, len(VMT_JOINTS), profile="vmt")
    pose = unity_pose(frame, 0)
    for index, (line, joint) in enumerate(zip(lines, VMT_JOINTS)):
        assert (line.address, line.types) == ("/VMT/Room/Unity", "iiffffffff")
        assert line.args[:3] == [index, 1, 0.0]
        j = joint_index(joint)
        np.testing.assert_allclose(line.args[3:], np.concatenate((pose.positions[j], pose.rotations[j])),
                                   rtol=0, atol=2e-6)
        assert abs(line.unix_time - frame.timestamp) < 1e-3


def test_untracked_trackers_are_not_sent() -> None:
    frame = make_frame(1, seed=4)
    (bundle,) = OscAdapter(profile="vrchat").encode(frame)
    for tracker, joint in TRACKERS:
        j = joint_index(joint)
        sent = f"/tracking/trackers/{tracker}/position".encode() in bundle
        assert sent == (frame.position_confidence[0, j] > 0)
    (empty,) = OscAdapter(profile="vmt").encode(Frame.empty("n", 1.0, 1))
    assert len(empty) == 16, "nobody: an empty bundle"


def test_profile_ports_and_unknown_profile() -> None:
    assert OscAdapter(profile="vrchat")._sender._port == 9000
    assert OscAdapter(profile="vmt")._sender._port == 39570
    with pytest.raises(Exception, match="unknown profile 'vmx'; choose one of: raw, vmc, vrchat, vmt"):
        OscAdapter(profile="vmx")
