"""osc:profile=vmc: bones read back by liblo's oscdump rebuild the fused skeleton to within 1 mm."""

from __future__ import annotations

import time

import numpy as np
import pytest
from oscpeer import OscDump, send_and_read

from frames import make_frame
from wamt import quaternion as q
from wamt.adapters.axes import UNITY, UNITY_REST_TURN
from wamt.adapters.osc import OscAdapter
from wamt.adapters.vmc import BONES
from wamt.joints import joint_index
from wamt.pose import Frame


def rebuild(bones: dict[str, list[float]]) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """World (Unity) position and rotation of each bone from the local transforms, parents first."""
    world: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for name, _, parent in BONES:
        local_pos, local_rot = np.array(bones[name][:3]), np.array(bones[name][3:])
        if parent is None:
            world[name] = (local_pos, local_rot)
        else:
            ppos, prot = world[parent]
            world[name] = (ppos + q.rotate(prot, local_pos), q.multiply(prot, local_rot))
    return world


@pytest.mark.peer
def test_bones_sent_rebuild_world_joints_within_a_millimetre(oscdump: OscDump) -> None:
    frame = make_frame(2, seed=11, timestamp=time.time() - 0.2, all_tracked=True)
    lines = send_and_read(frame, oscdump, 3 + len(BONES), profile="vmc")
    assert [ln.address for ln in lines[:3]] == ["/VMC/Ext/OK", "/VMC/Ext/T", "/VMC/Ext/Root/Pos"]
    assert lines[0].types == "iiii" and lines[0].args == [1, 3, 0, 1]
    assert lines[2].types == "sfffffff"
    assert all(abs(ln.unix_time - frame.timestamp) < 1e-3 for ln in lines), "timetag must be the frame time"
    bones = {}
    for line in lines[3:]:
        assert (line.address, line.types) == ("/VMC/Ext/Bone/Pos", "sfffffff")
        bones[line.args[0]] = line.args[1:]
    world = rebuild(bones)
    for name, joint, _ in BONES:
        j = joint_index(joint)
        pos, rot = world[name]
        np.testing.assert_allclose(UNITY.positions(pos), frame.positions[0, j], rtol=0, atol=1e-3, err_msg=name)
        # Undo the avatar's rest turn and the axis change: back to the fused rotation.
        fused = UNITY.rotations(q.multiply(rot, q.conjugate(UNITY_REST_TURN)))
        expected = frame.rotations[0, j] * np.sign(np.dot(fused, frame.rotations[0, j]))
        np.testing.assert_allclose(fused, expected, rtol=0, atol=2e-5, err_msg=name)


def test_rest_pose_sends_identity_local_rotations() -> None:
    frame = make_frame(1, seed=1, all_tracked=True)
    rest = np.broadcast_to(q.IDENTITY, frame.rotations.shape)
    frame = Frame.from_arrays("n", 1.0, 1, frame.user_ids, frame.positions, rest, frame.position_confidence)
    adapter = OscAdapter(profile="vmc")
    (bundle,) = adapter.encode(frame)
    at = bundle.index(b"LeftLowerArm\x00")
    values = np.frombuffer(bundle[at + 16 + 12:at + 16 + 28], dtype=">f4")
    np.testing.assert_allclose(values, [0, 0, 0, 1], atol=1e-7)


def test_bones_with_untracked_values_are_left_out_and_nobody_means_tracking_lost() -> None:
    adapter = OscAdapter(profile="vmc")
    frame = make_frame(1, seed=4)
    (bundle,) = adapter.encode(frame)
    assert b"/VMC/Ext/Bone/Pos" in bundle and not np.isnan(np.frombuffer(bundle[-28:], ">f4")).any()
    lost = [n for n, j, _ in BONES if frame.rotation_confidence[0, joint_index(j)] == 0]
    assert lost and all(f"{n}\x00".encode() not in bundle.split(b"/VMC/Ext/Bone/Pos")[-1] for n in lost[-1:])
    (empty,) = adapter.encode(Frame.empty("n", 2.0, 2))
    assert b"/VMC/Ext/Bone/Pos" not in empty
    at = empty.index(b"/VMC/Ext/OK")
    assert empty[at + 20:at + 36] == bytes.fromhex("00000001 00000003 00000000 00000000")


def test_followed_person_keeps_the_avatar_while_present() -> None:
    adapter = OscAdapter(profile="vmc")
    two = make_frame(2, seed=3, all_tracked=True)
    adapter.encode(two)
    swapped = Frame.from_arrays("n", 2.0, 2, two.user_ids[::-1].copy(), two.positions[::-1], two.rotations[::-1],
                                two.position_confidence)
    (a,) = adapter.encode(swapped)
    (b,) = OscAdapter(profile="vmc").encode(two)
    assert a[a.index(b"Hips\x00"):][:40] == b[b.index(b"Hips\x00"):][:40]


def test_default_port_is_vmc_s() -> None:
    assert OscAdapter(profile="vmc")._sender._port == 39539
