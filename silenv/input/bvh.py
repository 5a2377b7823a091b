"""Biovision BVH motion capture files: reading them, and posing their skeletons (forward kinematics).

:func:`read_bvh` reads a BVH file (one ``ROOT``; joints with any subset of the six channels, each joint its
own rotation order); :func:`forward_kinematics` poses its skeleton at the recorded frames or at any times
between them. Retargeting to a scene's DOFs is :mod:`silenv.input.mocap`'s.

BVH reading. A joint's rotation channels, in the order listed, are intrinsic rotations (``Zrotation
Xrotation Yrotation`` is ``Rz Rx Ry``), in degrees. Its position channels replace the matching coordinates
of its ``OFFSET`` (the usual reading for a root; the offsets of the roots here are zero anyway). A joint
without rotation channels does not turn relative to its parent. ``Frames: N`` is taken at its word: more
frame lines than N are ignored with a warning (``boxing_toes.bvh`` says 3069 and holds 3070), fewer are an
error. Malformed files raise :class:`~silenv.core.exceptions.InputError` naming the file, the line and what to
fix.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from silenv.core.exceptions import InputError, OptionError, SilenvWarning

__all__ = ["BvhClip", "read_bvh", "forward_kinematics", "local_motion", "compose_chain"]


# --- reading ------------------------------------------------------------------------------------------------
_POSITIONS = ("Xposition", "Yposition", "Zposition")
_ROTATIONS = ("Xrotation", "Yrotation", "Zrotation")


@dataclass(frozen=True)
class BvhClip:
    """A BVH file's skeleton and motion, as written (file units, degrees, the file's axes).

    ``names`` the joints in file order (a parent before its children); ``parents`` ``(n_joints,)`` the index
    of each joint's parent, -1 for the root; ``offsets`` ``(n_joints, 3)`` each joint's ``OFFSET`` from its
    parent; ``channels`` each joint's channel names (``"Xposition"`` ... ``"Zrotation"``, as listed);
    ``frame_time`` seconds between frames; ``motion`` ``(n_frames, n_channels)`` one row per frame, the
    joints' channels in file order; ``end_sites`` the ``End Site`` offset of each joint that has one;
    ``source`` the file's path.
    """

    names: tuple[str, ...]
    parents: np.ndarray
    offsets: np.ndarray
    channels: tuple[tuple[str, ...], ...]
    frame_time: float
    motion: np.ndarray
    end_sites: dict[str, np.ndarray]
    source: str

    @property
    def n_frames(self) -> int:
        return int(self.motion.shape[0])

    @property
    def duration(self) -> float:
        """Seconds from the first frame to the last."""
        return (self.n_frames - 1) * self.frame_time

    def index(self, name: str) -> int:
        """The index of joint ``name``; InputError naming the joints if there is none."""
        try:
            return self.names.index(name)
        except ValueError:
            raise InputError(f"{self.source} has no joint {name!r}; its joints are: {', '.join(self.names)}"
                             ) from None


def read_bvh(path: str | Path) -> BvhClip:
    """Read a Biovision BVH file (text: ``HIERARCHY`` with one ``ROOT``, then ``MOTION``).

    Raises :class:`~silenv.core.exceptions.InputError` for a file that cannot be read or is malformed, naming the
    file, the line and what is wrong. Channel names are accepted in any letter case.
    """
    source = str(path)
    try:
        text = Path(path).read_text(encoding="latin-1")  # BVH is ASCII; latin-1 decodes any stray byte
    except OSError as exc:
        raise InputError(f"cannot read the BVH file {source}: {exc.strerror or exc}; check the path") from None
    lines = text.splitlines()
    motion_at = next((i for i, line in enumerate(lines) if line.split()[:1] == ["MOTION"]), None)
    if motion_at is None:
        raise InputError(f"{source} has no MOTION line: a BVH file is a HIERARCHY section, then a line MOTION, "
                         "'Frames: N', 'Frame Time: seconds' and one line of channel values per frame")
    hierarchy = _Hierarchy(source, lines[:motion_at])
    hierarchy.parse()
    n_channels = sum(len(c) for c in hierarchy.channels)
    if n_channels == 0:
        raise InputError(f"{source}: no joint has CHANNELS, so the file holds no motion; add a CHANNELS line")
    frame_time, motion = _parse_motion(source, lines, motion_at, n_channels)
    return BvhClip(names=tuple(hierarchy.names), parents=np.asarray(hierarchy.parents, dtype=np.int64),
                   offsets=np.asarray(hierarchy.offsets, dtype=np.float64).reshape(-1, 3),
                   channels=tuple(hierarchy.channels), frame_time=frame_time, motion=motion,
                   end_sites=hierarchy.end_sites, source=source)


class _Hierarchy:
    """Recursive-descent reader of a HIERARCHY section's words, which keeps their line numbers for errors."""

    def __init__(self, source: str, lines: Sequence[str]):
        self.source = source
        self.words = [(word, number) for number, line in enumerate(lines, 1) for word in line.split()]
        self.at = 0
        self.last_line = len(lines)
        self.names: list[str] = []
        self.parents: list[int] = []
        self.offsets: list[list[float]] = []
        self.channels: list[tuple[str, ...]] = []
        self.end_sites: dict[str, np.ndarray] = {}

    def error(self, line: int, what: str) -> InputError:
        return InputError(f"{self.source}, line {line}: {what}")

    def take(self, expected: str | None = None, what: str = "") -> tuple[str, int]:
        """The next word and its line; InputError if the section ends or the word is not ``expected``."""
        if self.at >= len(self.words):
            raise InputError(f"{self.source}: the HIERARCHY section ends (line {self.last_line}, before MOTION) "
                             f"where {what} was expected; the file is cut short or a '}}' is missing")
        word, line = self.words[self.at]
        self.at += 1
        if expected is not None and word != expected:
            raise self.error(line, f"expected {expected!r} {what}, found {word!r}")
        return word, line

    def numbers(self, count: int, what: str) -> list[float]:
        out = []
        for _ in range(count):
            word, line = self.take(what=what)
            try:
                value = float(word)
            except ValueError:
                raise self.error(line, f"{what} must be {count} numbers, found {word!r}") from None
            if not math.isfinite(value):
                raise self.error(line, f"{what} must be finite numbers, found {word!r}")
            out.append(value)
        return out

    def parse(self) -> None:
        self.take("HIERARCHY", "as the first word of a BVH file")
        self.take("ROOT", "after HIERARCHY (the first joint is the ROOT)")
        name, _ = self.take(what="the root joint's name")
        self.joint(name, -1)
        if self.at < len(self.words):
            word, line = self.words[self.at]
            raise self.error(line, f"found {word!r} after the root joint's closing '}}'; silenv reads one ROOT "
                                   "per file, followed by MOTION")

    def joint(self, name: str, parent: int) -> None:
        _, line = self.take("{", f"after the joint name {name!r}")
        if name in self.names:
            raise self.error(line, f"a second joint is named {name!r}; give every joint its own name")
        index = len(self.names)
        self.names.append(name)
        self.parents.append(parent)
        self.offsets.append([])
        self.channels.append(())
        while True:
            word, line = self.take(what=f"OFFSET, CHANNELS, JOINT, End Site or '}}' in joint {name!r}")
            if word == "OFFSET":
                self.offsets[index] = self.numbers(3, f"the OFFSET of joint {name!r}")
            elif word == "CHANNELS":
                self.channels[index] = self.channel_list(name)
            elif word == "JOINT":
                child, _ = self.take(what="a joint name after JOINT")
                self.joint(child, index)
            elif word == "End":
                self.end_site(name)
            elif word == "}":
                break
            else:
                raise self.error(line, f"unexpected {word!r} in joint {name!r}; a joint holds OFFSET x y z, "
                                       "CHANNELS n names..., JOINT blocks, an End Site block and its closing '}'")
        if not self.offsets[index]:
            raise self.error(line, f"joint {name!r} has no OFFSET; add 'OFFSET x y z' after its '{{'")

    def channel_list(self, joint: str) -> tuple[str, ...]:
        word, line = self.take(what=f"the channel count of joint {joint!r}")
        if not word.isdigit():
            raise self.error(line, f"CHANNELS of joint {joint!r} must start with a whole number, found {word!r}")
        names: list[str] = []
        for _ in range(int(word)):
            word, line = self.take(what=f"a channel name of joint {joint!r}")
            canonical = word[:1].upper() + word[1:].lower()
            if canonical not in _POSITIONS + _ROTATIONS:
                raise self.error(line, f"unknown channel {word!r} in joint {joint!r}: channels are Xposition, "
                                       "Yposition, Zposition, Xrotation, Yrotation, Zrotation; check that the "
                                       "CHANNELS count matches the names that follow it")
            if canonical in names:
                raise self.error(line, f"joint {joint!r} lists channel {canonical} twice")
            names.append(canonical)
        return tuple(names)

    def end_site(self, joint: str) -> None:
        _, line = self.take("Site", "after End")
        if joint in self.end_sites:
            raise self.error(line, f"joint {joint!r} has a second End Site; a joint has at most one")
        self.take("{", "after End Site")
        self.take("OFFSET", f"in the End Site of joint {joint!r}")
        offset = self.numbers(3, f"the End Site OFFSET of joint {joint!r}")
        self.take("}", f"closing the End Site of joint {joint!r}")
        self.end_sites[joint] = np.asarray(offset, dtype=np.float64)


def _parse_motion(source: str, lines: Sequence[str], motion_at: int, n_channels: int) -> tuple[float, np.ndarray]:
    """``(frame_time, motion (n_frames, n_channels))`` from the lines after ``MOTION`` (line ``motion_at + 1``)."""
    rows = [(number, line.split()) for number, line in enumerate(lines[motion_at + 1:], motion_at + 2)
            if line.strip()]
    if len(rows) < 2:
        raise InputError(f"{source}: MOTION (line {motion_at + 1}) must be followed by 'Frames: N', "
                         "'Frame Time: seconds' and the frames")
    (frames_line, frames_words), (time_line, time_words) = rows[0], rows[1]
    if len(frames_words) != 2 or frames_words[0] != "Frames:" or not frames_words[1].isdigit():
        raise InputError(f"{source}, line {frames_line}: expected 'Frames: N' with N the number of frames, "
                         f"found {' '.join(frames_words)!r}")
    n_frames = int(frames_words[1])
    try:
        frame_time = float(time_words[2]) if len(time_words) == 3 and time_words[:2] == ["Frame", "Time:"] else 0.0
    except ValueError:
        frame_time = 0.0
    if not (math.isfinite(frame_time) and frame_time > 0):
        raise InputError(f"{source}, line {time_line}: expected 'Frame Time: T' with T the seconds between frames "
                         f"(a positive number), found {' '.join(time_words)!r}")
    data = rows[2:]
    if n_frames == 0 or len(data) < n_frames:
        raise InputError(f"{source}: 'Frames: {n_frames}' (line {frames_line}) but {len(data)} lines of frame data "
                         "follow; a clip needs at least one frame, and the count must not exceed the lines")
    if len(data) > n_frames:
        warnings.warn(f"{source}: 'Frames: {n_frames}' (line {frames_line}) but {len(data)} lines of frame data "
                      f"follow; reading the first {n_frames} and ignoring the rest, from line {data[n_frames][0]}",
                      SilenvWarning, stacklevel=3)
        data = data[:n_frames]
    for number, words in data:
        if len(words) != n_channels:
            raise InputError(f"{source}, line {number}: {len(words)} values, but the HIERARCHY declares "
                             f"{n_channels} channels; a frame line holds one value per channel, in joint order")
    try:
        motion = np.array([word for _, words in data for word in words], dtype=np.float64)
    except ValueError:
        for number, words in data:
            for word in words:
                try:
                    float(word)
                except ValueError:
                    raise InputError(f"{source}, line {number}: {word!r} is not a number; frame lines hold "
                                     "channel values only") from None
        raise
    motion = motion.reshape(n_frames, n_channels)
    bad = np.flatnonzero(~np.isfinite(motion).all(axis=1))
    if bad.size:
        raise InputError(f"{source}, line {data[int(bad[0])][0]}: NaN or infinite channel value; frame values must "
                         "be finite numbers")
    return frame_time, motion


# --- forward kinematics -----------------------------------------------------------------------------------
def local_motion(clip: BvhClip) -> tuple[np.ndarray, np.ndarray]:
    """Each joint's rotation relative to its parent as quaternions ``(n_frames, n_joints, 4)`` and its
    translation from its parent ``(n_frames, n_joints, 3)``, at the recorded frames."""
    n, n_joints = clip.n_frames, len(clip.names)
    quats = np.zeros((n, n_joints, 4))
    quats[..., 3] = 1.0
    translations = np.repeat(clip.offsets[None], n, axis=0)
    column = 0
    for j, channels in enumerate(clip.channels):
        values = clip.motion[:, column:column + len(channels)]
        column += len(channels)
        rotation = [k for k, c in enumerate(channels) if c in _ROTATIONS]
        if rotation:
            order = "".join(channels[k][0] for k in rotation)  # upper case: intrinsic, in the listed order
            quats[:, j] = Rotation.from_euler(order, values[:, rotation], degrees=True).as_quat()
        for k, c in enumerate(channels):
            if c in _POSITIONS:
                translations[:, j, _POSITIONS.index(c)] = values[:, k]
    return quats, translations


def compose_chain(parents: np.ndarray, rotations: np.ndarray,
                  translations: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World positions ``(T, J, 3)`` and rotations ``(T, J, 3, 3)`` from local rotation matrices and
    translations; parents come before their children."""
    positions = np.empty(translations.shape)
    world = np.empty(rotations.shape)
    for j, parent in enumerate(parents):
        if parent < 0:
            world[:, j] = rotations[:, j]
            positions[:, j] = translations[:, j]
        else:
            world[:, j] = world[:, parent] @ rotations[:, j]
            positions[:, j] = positions[:, parent] + np.einsum("tab,tb->ta", world[:, parent], translations[:, j])
    return positions, world


def forward_kinematics(clip: BvhClip, times: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """World joint positions ``(T, n_joints, 3)`` (file units) and global rotation matrices
    ``(T, n_joints, 3, 3)``, in the file's axes, at every recorded frame or at ``times`` (seconds from the
    first frame, within the clip).

    Between frames, joint rotations are interpolated spherically (slerp) and translations linearly.
    End Sites are not included: an End Site lies at ``positions[:, j] + rotations[:, j] @ clip.end_sites[name]``.
    """
    quats, translations = local_motion(clip)
    if times is not None:
        t = np.asarray(times, dtype=np.float64).reshape(-1)
        tolerance = 1e-9 * max(clip.duration, 1.0)
        if not (np.all(np.isfinite(t)) and np.all(t >= -tolerance) and np.all(t <= clip.duration + tolerance)):
            raise OptionError(f"times must lie within the clip, from 0 to {clip.duration:g} s ({clip.source})")
        u = np.clip(t, 0.0, clip.duration) / clip.frame_time
        i0 = np.minimum(np.floor(u).astype(np.int64), clip.n_frames - 1)
        i1 = np.minimum(i0 + 1, clip.n_frames - 1)
        w = np.clip(u - i0, 0.0, 1.0)
        r0 = Rotation.from_quat(quats[i0].reshape(-1, 4))
        step = (r0.inv() * Rotation.from_quat(quats[i1].reshape(-1, 4))).as_rotvec()
        turned = r0 * Rotation.from_rotvec(step * np.repeat(w, len(clip.names))[:, None])
        quats = turned.as_quat().reshape(len(t), len(clip.names), 4)
        translations = translations[i0] * (1 - w)[:, None, None] + translations[i1] * w[:, None, None]
    matrices = Rotation.from_quat(quats.reshape(-1, 4)).as_matrix().reshape(*quats.shape[:2], 3, 3)
    return compose_chain(clip.parents, matrices, translations)
