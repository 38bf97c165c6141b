"""Biovision hierarchy (BVH) motion files: parsing and forward kinematics of every frame.

Channels of a joint apply in the order the file lists them: ``CHANNELS 3 Zrotation Yrotation
Xrotation`` means R = Rz * Ry * Rx (intrinsic, the order of scipy's uppercase ``from_euler``).
A joint's translation is its OFFSET plus its position channels (a missing axis adds nothing).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import quaternion as quat
from .errors import ConfigError
from .kinematics import forward_kinematics

__all__ = ["CMU_SCALE_M", "BvhClip", "parse_bvh", "load_bvh", "local_rotations", "world_pose"]

#: Metres per unit of the CMU motion capture BVH files: (1 / 0.45) inches.
CMU_SCALE_M = (1.0 / 0.45) * 2.54 / 100.0

_CHANNEL_AXES = {"x": 0, "y": 1, "z": 2}
_CHANNELS = frozenset(f"{a}{kind}" for a in "XYZ" for kind in ("position", "rotation"))


@dataclass(frozen=True, eq=False)
class BvhClip:
    """A parsed BVH file; end sites are joints named ``<Parent>_end`` with no channels.

    parents: (joints,) int, -1 for the root; offsets: (joints, 3) float64 in file units;
    channels: per joint the channel names in file order; motion: (frames, channels) float64, the
    channel values of each frame (file units and degrees) in file order; scale_m: metres per unit.
    """

    source: str
    joint_names: tuple[str, ...]
    parents: np.ndarray
    offsets: np.ndarray
    channels: tuple[tuple[str, ...], ...]
    frame_time_s: float
    motion: np.ndarray
    scale_m: float

    @property
    def n_frames(self) -> int:
        return int(self.motion.shape[0])

    @property
    def duration_s(self) -> float:
        """Time of the last frame after the first."""
        return max(self.n_frames - 1, 0) * self.frame_time_s


class _Tokens:
    """Whitespace-separated words of the hierarchy with their 1-based line numbers."""

    def __init__(self, source: str, words: list[tuple[str, int]], last_line: int) -> None:
        self.source = source
        self._words = words
        self._pos = 0
        self._last_line = last_line

    def fail(self, expected: str, line: int | None = None) -> ConfigError:
        word, at = self.peek()
        got = "end of file" if word is None else repr(word)
        return ConfigError(f"{self.source}:{line or at}: expected {expected}, got {got}")

    def peek(self) -> tuple[str | None, int]:
        if self._pos < len(self._words):
            return self._words[self._pos]
        return None, self._last_line

    def take(self, expected: str) -> tuple[str, int]:
        word, line = self.peek()
        if word is None:
            raise self.fail(expected)
        self._pos += 1
        return word, line

    def expect(self, keyword: str) -> int:
        word, line = self.peek()
        if word is None or word.upper() != keyword.upper():
            raise self.fail(repr(keyword))
        self._pos += 1
        return line

    def number(self, expected: str, kind: type = float) -> float:
        word, line = self.take(expected)
        try:
            return kind(word)
        except ValueError:
            self._pos -= 1
            raise self.fail(expected, line) from None


@dataclass
class _Skeleton:
    names: list[str]
    parents: list[int]
    offsets: list[tuple[float, float, float]]
    channels: list[tuple[str, ...]]


def _parse_joint(tok: _Tokens, sk: _Skeleton, name: str, parent: int) -> None:
    index = len(sk.names)
    sk.names.append(name)
    sk.parents.append(parent)
    tok.expect("{")
    tok.expect("OFFSET")
    sk.offsets.append(tuple(tok.number("an OFFSET coordinate") for _ in range(3)))
    chans: tuple[str, ...] = ()
    if (tok.peek()[0] or "").upper() == "CHANNELS":
        tok.expect("CHANNELS")
        count = int(tok.number("the number of channels", int))
        chans = tuple(_channel(tok) for _ in range(count))
    sk.channels.append(chans)
    while True:
        word, _ = tok.peek()
        key = (word or "").upper()
        if key == "}":
            tok.expect("}")
            return
        if key == "JOINT":
            tok.expect("JOINT")
            _parse_joint(tok, sk, tok.take("a joint name")[0], index)
        elif key == "END":
            tok.expect("End")
            tok.expect("Site")
            _parse_end_site(tok, sk, index)
        else:
            raise tok.fail("'JOINT', 'End Site' or '}'")


def _channel(tok: _Tokens) -> str:
    word, line = tok.take("a channel name")
    canonical = word[:1].upper() + word[1:].lower()
    if canonical not in _CHANNELS:
        raise ConfigError(
            f"{tok.source}:{line}: expected a channel name (X/Y/Z + position/rotation), got {word!r}"
        )
    return canonical


def _parse_end_site(tok: _Tokens, sk: _Skeleton, parent: int) -> None:
    base = f"{sk.names[parent]}_end"
    name, k = base, 2
    while name in sk.names:
        name, k = f"{base}{k}", k + 1
    sk.names.append(name)
    sk.parents.append(parent)
    tok.expect("{")
    tok.expect("OFFSET")
    sk.offsets.append(tuple(tok.number("an OFFSET coordinate") for _ in range(3)))
    sk.channels.append(())
    tok.expect("}")


def _header_words(lines: list[str]) -> tuple[list[tuple[str, int]], int]:
    """Words up to and including the ``Frame Time`` line, and the index of the first data line."""
    words: list[tuple[str, int]] = []
    for i, line in enumerate(lines):
        is_frame_line = line.strip().upper().startswith("FRAME")
        # "Frames:994" occurs; joint names may hold colons ("mixamorig:Hips"), so split only here.
        words.extend((w, i + 1) for w in (line.replace(":", ": ") if is_frame_line else line).split())
        if line.strip().upper().startswith("FRAME TIME"):
            return words, i + 1
    return words, len(lines)


def _parse_motion(tok: _Tokens, lines: list[str], first: int, n_channels: int) -> tuple[float, np.ndarray]:
    tok.expect("MOTION")
    tok.expect("Frames:")
    n_frames = int(tok.number("the number of frames", int))
    tok.expect("Frame")
    tok.expect("Time:")
    frame_time = float(tok.number("the frame time in seconds"))
    if n_frames < 0 or not frame_time > 0:
        raise ConfigError(
            f"{tok.source}: expected Frames >= 0 and Frame Time > 0, got {n_frames}, {frame_time}"
        )
    rows = [(i + 1, line.split()) for i, line in enumerate(lines[first:], start=first) if line.strip()]
    if len(rows) != n_frames:
        at = rows[n_frames][0] if len(rows) > n_frames else len(lines)
        raise ConfigError(
            f"{tok.source}:{at}: expected {n_frames} frame lines as 'Frames:' says, got {len(rows)}"
        )
    motion = np.empty((n_frames, n_channels))
    for k, (line_no, values) in enumerate(rows):
        if len(values) != n_channels:
            raise ConfigError(
                f"{tok.source}:{line_no}: expected {n_channels} channel values, got {len(values)}"
            )
        try:
            motion[k] = np.array(values, dtype=np.float64)
        except ValueError as err:
            raise ConfigError(f"{tok.source}:{line_no}: expected numbers, got {err}") from err
    return frame_time, motion


def parse_bvh(text: str, source: str = "<bvh>", scale_m: float = CMU_SCALE_M) -> BvhClip:
    """Parse BVH text; ``source`` names it in errors; ``scale_m`` is metres per file unit."""
    if not scale_m > 0:
        raise ConfigError(f"{source}: scale_m must be > 0, got {scale_m}")
    lines = text.splitlines()
    words, first_data = _header_words(lines)
    tok = _Tokens(source, words, len(lines))
    tok.expect("HIERARCHY")
    tok.expect("ROOT")
    sk = _Skeleton([], [], [], [])
    _parse_joint(tok, sk, tok.take("the root joint name")[0], -1)
    frame_time, motion = _parse_motion(tok, lines, first_data, sum(map(len, sk.channels)))
    return BvhClip(
        source=source,
        joint_names=tuple(sk.names),
        parents=np.array(sk.parents, dtype=np.intp),
        offsets=np.array(sk.offsets, dtype=np.float64),
        channels=tuple(sk.channels),
        frame_time_s=frame_time,
        motion=motion,
        scale_m=float(scale_m),
    )


def load_bvh(path: Path | str, scale_m: float = CMU_SCALE_M) -> BvhClip:
    """Read a BVH file; ``scale_m`` metres per unit defaults to the CMU database's unit."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8", errors="replace")
    except OSError as err:
        raise ConfigError(f"{p}: cannot read BVH file: {err.strerror or err}") from err
    return parse_bvh(text, source=str(p), scale_m=scale_m)


def _channel_columns(clip: BvhClip) -> list[range]:
    starts = np.cumsum([0] + [len(c) for c in clip.channels])
    return [range(int(a), int(b)) for a, b in zip(starts[:-1], starts[1:])]


def local_rotations(clip: BvhClip) -> np.ndarray:
    """(frames, joints, 4) local rotations of every joint, channels composed in file order."""
    rot = np.tile(quat.IDENTITY, (clip.n_frames, len(clip.joint_names), 1))
    for j, (names, cols) in enumerate(zip(clip.channels, _channel_columns(clip))):
        for name, col in zip(names, cols):
            if name.endswith("rotation"):
                axis = np.eye(3)[_CHANNEL_AXES[name[0].lower()]]
                turn = quat.from_axis_angle(axis, np.radians(clip.motion[:, col]))
                rot[:, j] = quat.multiply(rot[:, j], turn)
    return rot


def _translations_m(clip: BvhClip) -> np.ndarray:
    """(frames, joints, 3) metres: each joint's offset plus its position channels."""
    trans = np.broadcast_to(clip.offsets, (clip.n_frames,) + clip.offsets.shape).copy()
    for j, (names, cols) in enumerate(zip(clip.channels, _channel_columns(clip))):
        for name, col in zip(names, cols):
            if name.endswith("position"):
                trans[:, j, _CHANNEL_AXES[name[0].lower()]] += clip.motion[:, col]
    return trans * clip.scale_m


def world_pose(clip: BvhClip) -> tuple[np.ndarray, np.ndarray]:
    """World positions (frames, joints, 3) metres and global rotations (frames, joints, 4)."""
    return forward_kinematics(
        clip.parents, _translations_m(clip), local_rotations(clip), np.zeros((clip.n_frames, 3))
    )
