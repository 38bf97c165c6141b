"""BVH parsing, channel order and world poses, on a small file written here and on CMU's 131_01."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from wamt import quaternion as quat
from wamt.bvh import CMU_SCALE_M, load_bvh, local_rotations, parse_bvh, world_pose
from wamt.errors import ConfigError

# Mixed channel orders, tabs and spaces, CRLF and LF line ends, braces on their own or shared lines.
SMALL = (
    "HIERARCHY\r\n"
    "ROOT Hips\r\n"
    "{\r\n"
    "\tOFFSET 0.0 0.0 0.0\r\n"
    "\tCHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation \r\n"
    "\tJOINT Chest\n"
    "  {\n"
    "OFFSET 0 2 0\n"
    "CHANNELS 3 Zrotation Xrotation Yrotation\n"
    "      End Site\n"
    "      { OFFSET 0 1 0 }\n"
    "  }\n"
    "\tJOINT LeftLeg\n"
    "\t{\n"
    "\t\tOFFSET 1 0 0\n"
    "\t\tCHANNELS 1 Yrotation\n"
    "\t\tEnd Site\n"
    "\t\t{\n"
    "\t\t\tOFFSET 0 -3 0\n"
    "\t\t}\n"
    "\t}\n"
    "}\n"
    "MOTION\n"
    "Frames: 2\n"
    "Frame Time: .5\n"
    "1 2 3 0 0 0 0 0 0 0\n"
    "\n"
    "0 0 0 0 90 0 10 20 30 0\n"
)




def test_hierarchy_names_parents_offsets_and_channels_are_parsed():
    clip = parse_bvh(SMALL, scale_m=1.0)
    assert clip.joint_names == ("Hips", "Chest", "Chest_end", "LeftLeg", "LeftLeg_end")
    assert clip.parents.tolist() == [-1, 0, 1, 0, 3]
    np.testing.assert_array_equal(clip.offsets[4], [0.0, -3.0, 0.0])
    assert clip.channels[1] == ("Zrotation", "Xrotation", "Yrotation")
    assert clip.channels[3] == ("Yrotation",)
    assert clip.channels[2] == ()
    assert clip.n_frames == 2 and clip.frame_time_s == 0.5 and clip.duration_s == 0.5
    assert clip.motion.shape == (2, 10)


def test_channel_order_composes_intrinsically_like_scipy_uppercase_euler():
    clip = parse_bvh(SMALL)
    rot = local_rotations(clip)
    expected = Rotation.from_euler("ZXY", [10, 20, 30], degrees=True).as_quat()
    np.testing.assert_allclose(rot[1, 1] * np.sign(rot[1, 1] @ expected), expected, atol=1e-12)
    root = Rotation.from_euler("ZYX", [0, 90, 0], degrees=True).as_quat()
    np.testing.assert_allclose(rot[1, 0] * np.sign(rot[1, 0] @ root), root, atol=1e-12)
    np.testing.assert_allclose(rot[0, 3], quat.IDENTITY)


def test_world_pose_applies_root_translation_rotation_and_scale():
    clip = parse_bvh(SMALL, scale_m=0.5)
    pos, rot = world_pose(clip)
    np.testing.assert_allclose(pos[0, 0], [0.5, 1.0, 1.5])
    np.testing.assert_allclose(pos[0, 2], [0.5, 2.5, 1.5])
    # Frame 1: the root turns 90 deg about Y, so the leg's +X offset points to -Z.
    np.testing.assert_allclose(pos[1, 3], [0.0, 0.0, -0.5], atol=1e-12)
    np.testing.assert_allclose(pos[1, 4], [0.0, -1.5, -0.5], atol=1e-12)
    np.testing.assert_allclose(rot[1, 4], rot[1, 3])


def test_cmu_scale_is_documented_unit():
    assert CMU_SCALE_M == pytest.approx(0.056444, abs=1e-6)


@pytest.mark.parametrize(
    ("broken", "fixed", "line", "expected"),
    [
        ("OFFSET 0 2 0\n", "OFFSET 0 two 0\n", 8, "OFFSET coordinate"),
        ("CHANNELS 3 Zrotation Xrotation", "CHANNELS 3 Zrotation Xturn", 9, "channel name"),
        ("      End Site\n", "      Ending Site\n", 10, "'JOINT', 'End Site' or '}'"),
        ("0 0 0 0 90 0 10 20 30 0\n", "0 0 0 0 90 0 10 20 30\n", 28, "10 channel values"),
        ("Frames: 2\n", "Frames: 3\n", 28, "3 frame lines"),
        ("Frame Time: .5\n", "Frame Time: soon\n", 25, "frame time"),
    ],
)
def test_malformed_files_name_the_file_and_line(broken, fixed, line, expected):
    assert broken in SMALL
    with pytest.raises(ConfigError) as info:
        parse_bvh(SMALL.replace(broken, fixed), source="walk.bvh")
    assert f"walk.bvh:{line}:" in str(info.value)
    assert expected in str(info.value)


def test_missing_file_raises_config_error_naming_it(tmp_path):
    with pytest.raises(ConfigError, match="nothing.bvh"):
        load_bvh(tmp_path / "nothing.bvh")


def test_file_on_disk_is_read_with_its_path_in_errors(tmp_path):
    path = tmp_path / "cut.bvh"
    path.write_text(SMALL.split("MOTION")[0])
    with pytest.raises(ConfigError, match=r"cut.bvh:\d+: expected 'MOTION'"):
        load_bvh(path)


def test_cmu_walk_has_994_frames_at_120_hz(motion_dir):
    clip = load_bvh(motion_dir / "131_01.bvh")
    assert clip.n_frames == 994
    assert clip.frame_time_s == pytest.approx(1 / 120, rel=1e-4)
    assert len(clip.joint_names) == 38 and clip.motion.shape == (994, 96)


def test_cmu_walker_is_person_sized_and_walks_several_metres(motion_dir):
    clip = load_bvh(motion_dir / "131_01.bvh")
    pos, rot = world_pose(clip)
    names = list(clip.joint_names)
    top = pos[:, names.index("Head_end"), 1]
    toes = pos[:, [names.index("LeftToe_end"), names.index("RightToe_end")], 1].min(axis=1)
    # The head end site sits a little below the crown, so its height is under the stature.
    assert 1.3 < float(np.max(top - toes)) < 1.9
    assert np.all(top > pos[:, names.index("Hips"), 1])
    assert abs(float(toes.min())) < 0.1
    root = pos[:, 0]
    assert np.linalg.norm(root[-1, [0, 2]] - root[0, [0, 2]]) > 2.0
    np.testing.assert_allclose(np.linalg.norm(rot, axis=-1), 1.0, atol=1e-9)
