"""Mapping tables from the skeletons of trackers and motion files onto the canonical 24 joints.

A canonical joint comes from one source joint or is the mean of several (MediaPipe's neck is the
mean of its shoulders); joints a source lacks stay unmapped (NaN, confidence 0 after conversion).
Only joints are mapped here: orientation conventions of the sources (NiTE's identity faces the
sensor, Kinect and k4abt joint frames have their own axes, ...) are NOT converted, so a converted
rotation is the source's rotation of that joint as it came.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from .errors import ConfigError, FrameError
from .joints import JOINT_NAMES, N_JOINTS

__all__ = [
    "JointMap",
    "Converted",
    "make_joint_map",
    "convert",
    "NITE2",
    "KINECT_V2",
    "AZURE_KINECT",
    "MEDIAPIPE_POSE",
    "cmu_bvh_map",
]


@dataclass(frozen=True, eq=False)
class JointMap:
    """How the joints of a source skeleton give the canonical joints.

    sources: per canonical joint (in JOINT_NAMES order) the indices into ``source_names`` that are
    averaged for it; empty means unmapped. Derived: ``matrix`` (24, n_source) float64 averaging
    weights, ``members`` (24, k) int (rows padded by repeating a member), ``mapped`` (24,) bool,
    ``single`` (24,) int, the one source of joints mapped from exactly one (0 elsewhere), and
    ``has_rotation`` (24,) bool marking those.
    """

    name: str
    source_names: tuple[str, ...]
    sources: tuple[tuple[int, ...], ...]
    matrix: np.ndarray = field(init=False, repr=False)
    members: np.ndarray = field(init=False, repr=False)
    mapped: np.ndarray = field(init=False, repr=False)
    single: np.ndarray = field(init=False, repr=False)
    has_rotation: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        n_src = len(self.source_names)
        if len(self.sources) != N_JOINTS:
            raise ConfigError(f"joint map {self.name}: expected {N_JOINTS} entries, got {len(self.sources)}")
        if any(not 0 <= i < n_src for row in self.sources for i in row):
            raise ConfigError(f"joint map {self.name}: a source index is outside [0, {n_src})")
        width = max(1, max(len(row) for row in self.sources))
        matrix = np.zeros((N_JOINTS, n_src))
        members = np.zeros((N_JOINTS, width), dtype=np.intp)
        for j, row in enumerate(self.sources):
            if row:
                matrix[j, list(row)] = 1.0 / len(row)
                members[j] = (list(row) * width)[:width]
        counts = np.array([len(row) for row in self.sources])
        single = np.where(counts == 1, members[:, 0], 0)
        for name, value in (("matrix", matrix), ("members", members), ("mapped", counts > 0),
                            ("single", single), ("has_rotation", counts == 1)):
            value.setflags(write=False)
            object.__setattr__(self, name, value)

    @property
    def table(self) -> dict[str, tuple[str, ...]]:
        """Canonical joint name -> source joint names, for the mapped joints."""
        return {
            JOINT_NAMES[j]: tuple(self.source_names[i] for i in row)
            for j, row in enumerate(self.sources)
            if row
        }


class Converted(NamedTuple):
    """A pose over the canonical joints: positions (..., 24, 3), rotations (..., 24, 4),
    position confidence (..., 24) and rotation confidence (..., 24)."""

    positions: np.ndarray
    rotations: np.ndarray
    confidence: np.ndarray
    rotation_confidence: np.ndarray


def make_joint_map(
    name: str, source_names: Sequence[str], table: Mapping[str, str | Sequence[str]]
) -> JointMap:
    """A JointMap from canonical joint name -> source joint name, or names to average."""
    index = {s: i for i, s in enumerate(source_names)}
    unknown = [k for k in table if k not in JOINT_NAMES]
    if unknown:
        raise ConfigError(f"joint map {name}: unknown canonical joints {unknown}; joints are {JOINT_NAMES}")
    rows: list[tuple[int, ...]] = []
    for joint in JOINT_NAMES:
        entry = table.get(joint, ())
        names = (entry,) if isinstance(entry, str) else tuple(entry)
        missing = [s for s in names if s not in index]
        if missing:
            raise ConfigError(f"joint map {name}: {joint} maps from {missing}, not joints of the source")
        rows.append(tuple(index[s] for s in names))
    return JointMap(name, tuple(source_names), tuple(rows))


def convert(
    joint_map: JointMap,
    positions: np.ndarray,
    rotations: np.ndarray | None,
    confidence: np.ndarray,
) -> Converted:
    """Source pose (..., n_src, 3), (..., n_src, 4) or None, confidence (..., n_src) -> canonical.

    An averaged joint's confidence is the least of its sources'; rotations come only from joints
    mapped from one source. Untracked or non-finite sources count as confidence 0; joints with
    confidence 0 get NaN values.
    """
    pos = np.asarray(positions, dtype=np.float64)
    conf = np.asarray(confidence, dtype=np.float64)
    n_src = len(joint_map.source_names)
    if pos.shape[-2:] != (n_src, 3) or conf.shape != pos.shape[:-1]:
        raise FrameError(
            f"{joint_map.name}: expected positions (..., {n_src}, 3) and confidence (..., {n_src}), "
            f"got {pos.shape} and {conf.shape}"
        )
    pos_ok = np.isfinite(pos).all(axis=-1) & (conf > 0)
    # NaN times a zero weight is NaN, so untracked sources are zeroed before averaging.
    clean = np.where(pos_ok[..., None], pos, 0.0)
    out_pos = np.einsum("js,...sc->...jc", joint_map.matrix, clean)
    src_conf = np.where(pos_ok, conf, 0.0)
    out_conf = np.where(joint_map.mapped, np.take(src_conf, joint_map.members, axis=-1).min(axis=-1), 0.0)
    out_pos[out_conf <= 0] = np.nan
    rot_conf_src = np.zeros_like(conf)
    rot = np.full(conf.shape[:-1] + (N_JOINTS, 4), np.nan)
    if rotations is not None:
        src_rot = np.asarray(rotations, dtype=np.float64)
        if src_rot.shape != pos.shape[:-1] + (4,):
            raise FrameError(
                f"{joint_map.name}: expected rotations {pos.shape[:-1] + (4,)}, got {src_rot.shape}"
            )
        rot_conf_src = np.where(np.isfinite(src_rot).all(axis=-1) & (conf > 0), conf, 0.0)
        rot = np.take(src_rot, joint_map.single, axis=-2)
    rot_conf = np.where(joint_map.has_rotation, np.take(rot_conf_src, joint_map.single, axis=-1), 0.0)
    rot[rot_conf <= 0] = np.nan
    return Converted(out_pos, rot, out_conf, rot_conf)


def _fill(template: str, side: str) -> str:
    words = ("Left", "left", "LEFT", "L", "l") if side == "left" else ("Right", "right", "RIGHT", "R", "r")
    return template.format(**dict(zip(("S", "s", "U", "c", "l"), words)))


def _both_sides(table: Mapping[str, str | Sequence[str]]) -> dict[str, str | tuple[str, ...]]:
    """Expand ``{side}_x`` entries for both sides; in their templates {S}, {s}, {U} become
    Left/left/LEFT (Right/...), {c} becomes L (R) and {l} becomes l (r)."""
    out: dict[str, str | tuple[str, ...]] = {}
    for joint, entry in table.items():
        sides = ("left", "right") if joint.startswith("{side}") else ("",)
        for side in sides:
            key = joint.format(side=side) if side else joint
            if isinstance(entry, str):
                out[key] = _fill(entry, side) if side else entry
            else:
                out[key] = tuple(_fill(e, side) if side else e for e in entry)
    return out


_NITE2_NAMES = (
    "HEAD", "NECK", "LEFT_SHOULDER", "RIGHT_SHOULDER", "LEFT_ELBOW", "RIGHT_ELBOW", "LEFT_HAND",
    "RIGHT_HAND", "TORSO", "LEFT_HIP", "RIGHT_HIP", "LEFT_KNEE", "RIGHT_KNEE", "LEFT_FOOT", "RIGHT_FOOT",
)
# NiTE names its joints after OpenNI's, which the canonical skeleton keeps; it has no pelvis, so the
# waist is the middle of the hips (as for MediaPipe).
NITE2: JointMap = make_joint_map("nite2", _NITE2_NAMES, _both_sides({
    "head": "HEAD", "neck": "NECK", "torso": "TORSO", "waist": ("LEFT_HIP", "RIGHT_HIP"),
    "{side}_shoulder": "{U}_SHOULDER", "{side}_elbow": "{U}_ELBOW", "{side}_hand": "{U}_HAND",
    "{side}_hip": "{U}_HIP", "{side}_knee": "{U}_KNEE", "{side}_foot": "{U}_FOOT",
}))

_KINECT_V2_NAMES = (
    "SpineBase", "SpineMid", "Neck", "Head", "ShoulderLeft", "ElbowLeft", "WristLeft", "HandLeft",
    "ShoulderRight", "ElbowRight", "WristRight", "HandRight", "HipLeft", "KneeLeft", "AnkleLeft",
    "FootLeft", "HipRight", "KneeRight", "AnkleRight", "FootRight", "SpineShoulder", "HandTipLeft",
    "ThumbLeft", "HandTipRight", "ThumbRight",
)
# The canonical neck sits between the shoulders, which is Kinect's SpineShoulder (its Neck is higher).
KINECT_V2: JointMap = make_joint_map("kinect-v2", _KINECT_V2_NAMES, _both_sides({
    "head": "Head", "neck": "SpineShoulder", "torso": "SpineMid", "waist": "SpineBase",
    "{side}_shoulder": "Shoulder{S}", "{side}_elbow": "Elbow{S}", "{side}_wrist": "Wrist{S}",
    "{side}_hand": "Hand{S}", "{side}_fingertip": "HandTip{S}", "{side}_hip": "Hip{S}",
    "{side}_knee": "Knee{S}", "{side}_ankle": "Ankle{S}", "{side}_foot": "Foot{S}",
}))

_AZURE_KINECT_NAMES = (
    "PELVIS", "SPINE_NAVEL", "SPINE_CHEST", "NECK", "CLAVICLE_LEFT", "SHOULDER_LEFT", "ELBOW_LEFT",
    "WRIST_LEFT", "HAND_LEFT", "HANDTIP_LEFT", "THUMB_LEFT", "CLAVICLE_RIGHT", "SHOULDER_RIGHT",
    "ELBOW_RIGHT", "WRIST_RIGHT", "HAND_RIGHT", "HANDTIP_RIGHT", "THUMB_RIGHT", "HIP_LEFT", "KNEE_LEFT",
    "ANKLE_LEFT", "FOOT_LEFT", "HIP_RIGHT", "KNEE_RIGHT", "ANKLE_RIGHT", "FOOT_RIGHT", "HEAD", "NOSE",
    "EYE_LEFT", "EAR_LEFT", "EYE_RIGHT", "EAR_RIGHT",
)
AZURE_KINECT: JointMap = make_joint_map("azure-kinect", _AZURE_KINECT_NAMES, _both_sides({
    "head": "HEAD", "neck": "NECK", "torso": "SPINE_NAVEL", "waist": "PELVIS",
    "{side}_collar": "CLAVICLE_{U}", "{side}_shoulder": "SHOULDER_{U}", "{side}_elbow": "ELBOW_{U}",
    "{side}_wrist": "WRIST_{U}", "{side}_hand": "HAND_{U}", "{side}_fingertip": "HANDTIP_{U}",
    "{side}_hip": "HIP_{U}", "{side}_knee": "KNEE_{U}", "{side}_ankle": "ANKLE_{U}",
    "{side}_foot": "FOOT_{U}",
}))

_MEDIAPIPE_NAMES = (
    "nose", "left_eye_inner", "left_eye", "left_eye_outer", "right_eye_inner", "right_eye",
    "right_eye_outer", "left_ear", "right_ear", "mouth_left", "mouth_right", "left_shoulder",
    "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist", "left_pinky",
    "right_pinky", "left_index", "right_index", "left_thumb", "right_thumb", "left_hip", "right_hip",
    "left_knee", "right_knee", "left_ankle", "right_ankle", "left_heel", "right_heel",
    "left_foot_index", "right_foot_index",
)
# MediaPipe has landmarks, not a spine: the midline joints are means of paired landmarks.
MEDIAPIPE_POSE: JointMap = make_joint_map("mediapipe-pose", _MEDIAPIPE_NAMES, _both_sides({
    "head": ("left_ear", "right_ear"), "neck": ("left_shoulder", "right_shoulder"),
    "torso": ("left_shoulder", "right_shoulder", "left_hip", "right_hip"),
    "waist": ("left_hip", "right_hip"),
    "{side}_shoulder": "{s}_shoulder", "{side}_elbow": "{s}_elbow", "{side}_wrist": "{s}_wrist",
    "{side}_hand": ("{s}_pinky", "{s}_index"), "{side}_hip": "{s}_hip", "{side}_knee": "{s}_knee",
    "{side}_ankle": "{s}_ankle", "{side}_foot": "{s}_foot_index",
}))

# Candidate spellings in order of preference, joints in the order they claim names: a name is used
# once, so "LeftShoulder" is the shoulder of a file with LeftCollar and the collar of one with LeftArm
# (3ds Max versus MotionBuilder conversions of the CMU database).
_CMU_SPELLINGS = _both_sides({
    "waist": ("Hips", "Hip", "Pelvis", "Root"),
    "torso": ("Chest", "Spine", "Spine1", "Chest2", "lowerback"),
    "neck": ("Neck", "lowerneck", "Neck1", "upperneck"),
    "head": ("Head",),
    "{side}_shoulder": ("{S}Arm", "{S}Shoulder", "{S}UpArm", "{S}UpperArm"),
    "{side}_collar": ("{S}Collar", "{S}Clavicle", "{S}Shoulder"),
    "{side}_elbow": ("{S}Elbow", "{S}ForeArm", "{S}LowArm"),
    "{side}_wrist": ("{S}Wrist", "{S}Hand"),
    "{side}_hand": ("{c}Fingers", "{S}FingerBase", "{l}hand", "{S}Hand"),
    "{side}_fingertip": ("{c}Fingers_end", "{S}HandIndex1_end", "{S}HandIndex1"),
    "{side}_hip": ("{S}Hip", "{S}UpLeg", "{S}UpperLeg", "{S}Thigh"),
    "{side}_knee": ("{S}Knee", "{S}Leg", "{S}LowLeg", "{S}Shin"),
    "{side}_ankle": ("{S}Ankle", "{S}Foot"),
    "{side}_foot": ("{S}Toe", "{S}ToeBase", "{S}Toes"),
})
_CMU_CANDIDATES: dict[str, tuple[str, ...]] = {
    joint: (names,) if isinstance(names, str) else names for joint, names in _CMU_SPELLINGS.items()
}

_CMU_CORE = ("waist", "head") + tuple(
    f"{side}_{j}"
    for side in ("left", "right")
    for j in ("shoulder", "elbow", "wrist", "hip", "knee", "ankle")
)


def cmu_bvh_map(joint_names: Sequence[str]) -> JointMap:
    """The map of a CMU-style BVH skeleton, matching candidate spellings case-insensitively.

    Raises ConfigError when a core joint (waist, head, shoulders, elbows, wrists, hips, knees,
    ankles) has none of its spellings among ``joint_names``.
    """
    by_lower: dict[str, str] = {}
    for name in joint_names:
        by_lower.setdefault(name.lower(), name)
    used: set[str] = set()
    table: dict[str, str] = {}
    for joint, candidates in _CMU_CANDIDATES.items():
        found = [by_lower[c.lower()] for c in candidates if c.lower() in by_lower]
        free = [name for name in found if name not in used]
        if free:
            table[joint] = free[0]
            used.add(free[0])
    missing = [j for j in _CMU_CORE if j not in table]
    if missing:
        wanted = "; ".join(f"{j}: one of {', '.join(_CMU_CANDIDATES[j])}" for j in missing)
        raise ConfigError(f"BVH skeleton lacks core joints ({wanted}); it has {', '.join(joint_names)}")
    return make_joint_map("cmu-bvh", tuple(joint_names), table)
