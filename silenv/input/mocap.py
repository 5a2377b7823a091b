"""Biovision BVH motion capture: reading, forward kinematics, and retargeting to the body scene's 28 DOF.

:func:`read_bvh` reads a BVH file (one ``ROOT``; joints with any subset of the six channels, each joint its
own rotation order); :func:`forward_kinematics` poses its skeleton at the recorded frames or at any times
between them; :func:`bvh_trajectory` turns a recording into DOF values of the ``body`` scene (or any scene
with its DOF names and hinge axes), resampled to a tracking rate, as a :class:`MotionTrajectory`.

BVH reading. A joint's rotation channels, in the order listed, are intrinsic rotations (``Zrotation
Xrotation Yrotation`` is ``Rz Rx Ry``), in degrees. Its position channels replace the matching coordinates
of its ``OFFSET`` (the usual reading for a root; the offsets of the roots here are zero anyway). A joint
without rotation channels does not turn relative to its parent. ``Frames: N`` is taken at its word: more
frame lines than N are ignored with a warning (``boxing_toes.bvh`` says 3069 and holds 3070), fewer are an
error. Malformed files raise :class:`~silenv.core.exceptions.InputError` naming the file, the line and what to
fix.

Skeletons understood by the retargeting (found by their joint names; ``_SKELETONS`` maps each):

================================  ========  =======================================================
variant                           metres /  trunk / head / arm / leg joints used
                                  unit
================================  ========  =======================================================
CMU cgspeed MotionBuilder         0.056444  LowerBack..Spine1, Neck..Head, LeftArm LeftForeArm
                                            LeftHand, LeftUpLeg LeftLeg LeftFoot (and Right...)
CMU cgspeed 3dsMax                0.056444  lowerback..Chest2, lowerneck..Head, LeftShoulder
                                            LeftElbow LeftWrist, LeftHip LeftKnee LeftAnkle
21 joints: Hips, Ab, Chest, ...   0.01      Ab..Chest, Neck..Head, LeftShoulder LeftElbow
(``boxing_toes.bvh``)                       LeftWrist, LeftHip LeftKnee LeftAnkle
================================  ========  =======================================================

CMU's unit is the CMU FAQ's; the 21-joint file states none, and its hip-to-ankle length of 86 units says
centimetres. Joints not listed (collars, toes, fingers, the extra spine and neck joints) are not fitted:
their rotations reach the model only through the segments they carry, so the collar bones fold into the
chest (the shoulder angles are the upper arm's rotation relative to the chest), and the spine and neck
chains fold into one trunk and one head segment. The BVH files here (CMU's and the boxing take) have Y
up, face +Z and have their left at +X in the rest pose; the model (``scenes/body.xml``) has z up, faces
-y and has its left at +x, so BVH (x, y, z) is model (x, -z, y).

Segment frames. Each model segment gets a frame that equals the model's own body frame at the zero pose:
z along the segment (up for the trunk and the head, down for the limbs), y backwards, x to the body's
left. It is built once from the BVH rest pose (every rotation zero): z from the rest bone (upper arm:
shoulder -> elbow; forearm: elbow -> wrist; thigh: hip -> knee; shank: knee -> ankle; trunk: first spine
joint -> first neck joint; head: first neck joint -> the head's End Site), y from the rest pose's
backward direction (up cross the hip line) made orthogonal to z, x = y cross z; the pelvis frame has z
up and x along the hip line (right hip -> left hip). That fixes the rest pose's twist: a limb in the
rest pose is untwisted relative to the model, e.g. a T-pose's arms are abducted 90 degrees with the palms
down. Frame by frame, a segment frame turns with the global rotation of the joint at the segment's
start (the trunk's with the last spine joint, which carries the neck and the shoulders; the head's with
the head joint).

DOFs, each from the relative rotation of two segment frames, decomposed in the model's own joint order
(a body's hinges about x, then y, then z of its frame, as MuJoCo applies them; the axis signs are read
from the model). With the body scene's axes and signs, positive values mean:

- ``trunk_flex`` bending forward, ``trunk_lat`` leaning to the left, ``trunk_rot`` turning to the left
  (trunk relative to the pelvis); ``head_*`` the same for the head relative to the trunk.
- ``<side>_shoulder_flex`` the arm forward, ``_abd`` sideways away from the body, ``_rot`` external
  (outward) rotation, relative to the trunk; ``<side>_elbow`` flexion.
- ``<side>_hip_flex`` the thigh forward, ``_abd`` outward, ``_rot`` external (toes out), relative to the
  pelvis; ``<side>_knee`` flexion.
- The elbow and knee are the angle between the two bones (never negative). The model's elbow and knee bend in one plane
  of the upper segment; wherever the joint bends by 20 degrees or more, the upper arm's (thigh's) twist
  about its own axis is turned so that the forearm (shank) lies in that plane, so the model's forearm and
  shank point where the recording's do; below 5 degrees the recording's twist is kept, in between the two
  are blended. What the recording's twist at the elbow, knee or wrist does beyond that is not kept.
- Of the two Euler solutions of a three-hinge joint, the one nearer the DOFs' bounds is taken. At a
  middle angle near +-90 degrees (e.g. an arm abducted to horizontal) the first and third angles trade
  off (gimbal lock): the rotation stays exact, the two angles can jump between frames.

Which BVH rotation becomes which DOF, for a segment as it lies in the rest pose (a joint rotation about
the BVH axis given, positive by the right-hand rule):

==========================  =====================================================================
segment                     BVH X (left)           BVH Y (up)              BVH Z (forward)
==========================  =====================================================================
hips                        root_rx                root_rz                 -root_ry
trunk, head                 ``*_flex``             ``*_rot``               -``*_lat``
hanging left arm, thigh     -shoulder/hip flex     shoulder/hip rot        shoulder/hip abd
hanging right arm, thigh    -shoulder/hip flex     -shoulder/hip rot       -shoulder/hip abd
forearm; shank              -elbow; knee           (not kept)              bend; its plane to ``*_rot``
==========================  =====================================================================

An arm that is sideways in the rest pose (a T-pose, as in the CMU MotionBuilder and the boxing
skeletons) starts at 90 degrees of abduction, and its axes are those of the hanging arm so abducted.

Global pose. Only motion relative to the trajectory's first frame (the recording at ``start``) is kept.
The first frame's heading (the pelvis frame's yaw about the vertical) is removed, so the body starts
facing the cameras (-y) as the scene's default pose does, and the world frame turns with it. The root
translation is the scene's default root position plus the hips' displacement since the first frame, in
that turned frame, in metres: a clip starts at the default position ((0, 0) horizontally and the default
pelvis height, 0.97 m, for the body), and the hips' rise and fall add to that height. The root rotation is
the turned pelvis frame as the pose space's extrinsic x-y-z Euler angles. The model keeps its own size
and proportions: only the angles and the hips' displacement (in metres, not rescaled) carry over, so the
model's feet need not touch the recording's floor.

Resampling: output frame ``k`` is the recording at ``start + k * speed / fps`` seconds. The BVH joint
rotations are interpolated spherically (slerp) and the position channels linearly *before* retargeting,
so no angle is interpolated across a wrap-around or a switch of Euler solution.

Bounds: values beyond the scene's bounds (for the body the root's +-1 m sideways, +-1.5 m forwards and
0.5-1.4 m up, and the joint ranges) are clipped; :attr:`MotionTrajectory.clipped` holds the fraction of
frames clipped per DOF and a warning names the DOFs clipped. A walk longer than 1.5 m stops at the bound.

Not handled: files with several ROOTs, rest poses that do not stand upright with the limbs down or
sideways, skeletons other than the three above (InputError names the joints missing).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from scipy.spatial.transform import Rotation

from silenv.core.checks import is_finite_number, is_whole
from silenv.core.exceptions import InputError, OptionError, SceneError, SilenvWarning
from silenv.model.pose_space import PoseSpace

if TYPE_CHECKING:
    from silenv.model.scene import Scene

__all__ = ["MotionTrajectory", "BvhClip", "read_bvh", "forward_kinematics", "bvh_trajectory"]


@dataclass(frozen=True)
class MotionTrajectory:
    """A scene's DOF trajectory converted from a recording of real motion (BVH here, Leap in :mod:`silenv.input.leap`).

    ``poses`` ``(frames, n_dof)`` float64, inside the scene's bounds (radians and metres), sampled at ``fps``
    frames per second; ``source`` the recording's path; ``clipped`` ``(n_dof,)`` the fraction of frames in
    which a DOF's converted value lay outside its bounds and was clipped to them.
    """

    poses: np.ndarray
    fps: float
    source: str
    clipped: np.ndarray

    @classmethod
    def within(cls, space: PoseSpace, poses: np.ndarray, fps: float, source: str) -> MotionTrajectory:
        """``poses`` clipped to ``space``'s bounds, the share of frames clipped per DOF kept and warned about."""
        outside = (poses < space.lower - 1e-9) | (poses > space.upper + 1e-9)
        clipped = outside.mean(axis=0)
        if np.any(clipped > 0):
            listed = ", ".join(f"{space.names[i]} {clipped[i]:.1%}" for i in np.flatnonzero(clipped))
            warnings.warn(f"{source}: values beyond the scene's bounds were clipped in this share of frames: "
                          f"{listed} (MotionTrajectory.clipped holds the fractions)", SilenvWarning, stacklevel=3)
        return cls(poses=space.clip(poses), fps=float(fps), source=source, clipped=clipped)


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
def _local_motion(clip: BvhClip) -> tuple[np.ndarray, np.ndarray]:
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


def _chain(parents: np.ndarray, rotations: np.ndarray, translations: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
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
    quats, translations = _local_motion(clip)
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
    return _chain(clip.parents, matrices, translations)


# --- skeleton variants and the model ------------------------------------------------------------------------
@dataclass(frozen=True)
class _Skeleton:
    """Which joints of one BVH skeleton variant stand for the model's segments."""

    name: str
    unit: float  # metres per file unit
    pelvis: str
    spine: str  # the spine's first joint: where the trunk's rest direction starts
    chest: str  # the joint carrying the neck and the shoulders: its rotation is the trunk's
    neck: str  # the neck's first joint: where the trunk's rest direction ends and the head's starts
    head: str  # its rotation is the head's; its End Site ends the head's rest direction
    arms: dict[str, tuple[str, str, str]]  # side -> (upper arm, forearm, wrist)
    legs: dict[str, tuple[str, str, str]]  # side -> (thigh, shank, ankle)

    @property
    def joints(self) -> list[str]:
        limbs = [j for chain in (*self.arms.values(), *self.legs.values()) for j in chain]
        return [self.pelvis, self.spine, self.chest, self.neck, self.head, *limbs]


_CMU_UNIT = 0.056444
_SKELETONS = (
    _Skeleton("CMU cgspeed MotionBuilder-friendly", _CMU_UNIT, "Hips", "LowerBack", "Spine1", "Neck", "Head",
              arms={"left": ("LeftArm", "LeftForeArm", "LeftHand"), "right": ("RightArm", "RightForeArm", "RightHand")},
              legs={"left": ("LeftUpLeg", "LeftLeg", "LeftFoot"), "right": ("RightUpLeg", "RightLeg", "RightFoot")}),
    _Skeleton("CMU cgspeed 3dsMax-friendly", _CMU_UNIT, "Hips", "lowerback", "Chest2", "lowerneck", "Head",
              arms={"left": ("LeftShoulder", "LeftElbow", "LeftWrist"),
                    "right": ("RightShoulder", "RightElbow", "RightWrist")},
              legs={"left": ("LeftHip", "LeftKnee", "LeftAnkle"), "right": ("RightHip", "RightKnee", "RightAnkle")}),
    _Skeleton("21-joint Hips/Ab/Chest (boxing_toes.bvh), centimetres", 0.01, "Hips", "Ab", "Chest", "Neck", "Head",
              arms={"left": ("LeftShoulder", "LeftElbow", "LeftWrist"),
                    "right": ("RightShoulder", "RightElbow", "RightWrist")},
              legs={"left": ("LeftHip", "LeftKnee", "LeftAnkle"), "right": ("RightHip", "RightKnee", "RightAnkle")}),
)

_BVH_TO_MODEL = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])  # BVH (x, y, z) -> model (x, -z, y)
_TWIST_FROM, _TWIST_FULL = math.radians(5.0), math.radians(20.0)  # elbow/knee bend where the twist fix starts, is full


def _skeleton_of(clip: BvhClip) -> _Skeleton:
    present = set(clip.names)
    for skeleton in _SKELETONS:
        if present.issuperset(skeleton.joints):
            if skeleton.head not in clip.end_sites:
                raise InputError(f"{clip.source}: joint {skeleton.head!r} has no End Site, which gives the head's "
                                 "direction; add one")
            return skeleton
    closest = min(_SKELETONS, key=lambda s: len(set(s.joints) - present))
    raise InputError(f"{clip.source}: the skeleton is none of those silenv retargets ("
                     f"{'; '.join(s.name for s in _SKELETONS)}); nearest is {closest.name}, which lacks joints "
                     f"{sorted(set(closest.joints) - present)}")


def _body_dofs() -> dict[str, list[str]]:
    """The DOFs retargeting fills, by model part, in the model's joint order."""
    dofs = {"root": [f"root_{a}" for a in ("tx", "ty", "tz", "rx", "ry", "rz")],
            "trunk": ["trunk_flex", "trunk_lat", "trunk_rot"], "head": ["head_flex", "head_lat", "head_rot"]}
    for side in ("left", "right"):
        dofs[f"{side}_arm"] = [f"{side}_shoulder_flex", f"{side}_shoulder_abd", f"{side}_shoulder_rot",
                               f"{side}_elbow"]
        dofs[f"{side}_leg"] = [f"{side}_hip_flex", f"{side}_hip_abd", f"{side}_hip_rot", f"{side}_knee"]
    return dofs


def _hinge_signs(scene: Scene, names: Sequence[str]) -> np.ndarray:
    """The sign of each hinge's axis; hinge ``i`` must turn about the ``i``-th axis (x, y, z) of an unrotated body."""
    model = scene.model
    signs = []
    for axis, name in enumerate(names):
        joint = model.joint(name)
        direction = np.asarray(joint.axis, dtype=np.float64)
        unit = np.eye(3)[axis]
        body_quat = model.body_quat[int(joint.bodyid[0])]
        if not (np.allclose(np.abs(direction), unit) and np.allclose(body_quat, [1, 0, 0, 0])):
            raise SceneError(f"joint {name!r} of scene {scene.name!r} turns about {direction.tolist()} in a body "
                             f"rotated by {body_quat.tolist()}; BVH retargeting needs it about {'xyz'[axis]} (either "
                             "sign) of an unrotated body, as in scenes/body.xml")
        signs.append(float(direction[axis]))
    return np.asarray(signs)


# --- rotations -------------------------------------------------------------------------------------------------
def _rot_z(angle: np.ndarray) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    out = np.zeros((*np.shape(angle), 3, 3))
    out[..., 0, 0], out[..., 0, 1], out[..., 1, 0], out[..., 1, 1], out[..., 2, 2] = c, -s, s, c, 1.0
    return out


def _yaw(rotations: np.ndarray) -> np.ndarray:
    """The angle about z of the rotation about z nearest to each rotation ``(..., 3, 3)``."""
    return np.arctan2(rotations[..., 1, 0] - rotations[..., 0, 1], rotations[..., 0, 0] + rotations[..., 1, 1])


def _wrap(angle: np.ndarray) -> np.ndarray:
    return (angle + np.pi) % (2 * np.pi) - np.pi


def _nearest_to_bounds(values: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Angles moved by whole turns to the value nearest their bounds, and the total distance outside them."""
    centre = (lower + upper) / 2
    moved = centre + _wrap(values - centre)
    outside = np.maximum(lower - moved, 0.0) + np.maximum(moved - upper, 0.0)
    return moved, outside.sum(axis=-1)


def _xyz_angles(rotations: np.ndarray, signs: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """DOF values ``(T, 3)`` of three hinges about ``signs[0] x``, ``signs[1] y``, ``signs[2] z`` applied in turn
    (``R = Rx(s0 q0) Ry(s1 q1) Rz(s2 q2)``) giving ``rotations (T, 3, 3)``; of the two solutions, the one
    nearer the bounds. At gimbal lock (middle angle +-90 degrees) the third angle is 0."""
    r = rotations
    b = np.arcsin(np.clip(r[:, 0, 2], -1.0, 1.0))
    locked = np.sqrt(np.maximum(1.0 - r[:, 0, 2] ** 2, 0.0)) < 1e-9
    a = np.where(locked, np.arctan2(r[:, 2, 1], r[:, 1, 1]), np.arctan2(-r[:, 1, 2], r[:, 2, 2]))
    c = np.where(locked, 0.0, np.arctan2(-r[:, 0, 1], r[:, 0, 0]))
    first, first_cost = _nearest_to_bounds(np.stack([a, b, c], axis=1) * signs, lower, upper)
    second, second_cost = _nearest_to_bounds(np.stack([a + np.pi, np.pi - b, c + np.pi], axis=1) * signs,
                                              lower, upper)
    return np.where((second_cost < first_cost - 1e-9)[:, None], second, first)


def _segment_frame(bone: np.ndarray, up: bool, back: np.ndarray, what: str, source: str) -> np.ndarray:
    """The rest frame (columns x, y, z) of a segment whose rest bone is ``bone`` (model axes): z along the bone
    (``up``) or against it, y the body's backward direction made orthogonal to z, x = y cross z."""
    length = float(np.linalg.norm(bone))
    if length < 1e-9:
        raise InputError(f"{source}: the {what} has zero length in the rest pose (two joints at one place), so it "
                         "gives no direction")
    z = bone / length * (1.0 if up else -1.0)
    y = back - (back @ z) * z
    if np.linalg.norm(y) < 0.3:
        raise InputError(f"{source}: the {what} points forwards or backwards in the rest pose; silenv needs a rest "
                         "pose standing upright with the limbs down or sideways (a T-pose is fine)")
    y /= np.linalg.norm(y)
    return np.stack([np.cross(y, z), y, z], axis=1)


def _limb(parent: np.ndarray, upper: np.ndarray, lower: np.ndarray, signs: np.ndarray, hinge_sign: float,
          low: np.ndarray, high: np.ndarray) -> np.ndarray:
    """Shoulder (hip) angles and elbow (knee) angle ``(T, 4)`` from the parent's, upper and lower segment frames.

    The hinge bends about ``hinge_sign x`` of the upper segment; the upper segment's twist is turned so the
    lower one lies in the hinge's plane (fully from a bend of ``_TWIST_FULL`` on, not at all below
    ``_TWIST_FROM``)."""
    direction = -np.einsum("tba,tb->ta", upper, lower[:, :, 2])  # lower bone (-z) in the upper frame
    bend = np.arccos(np.clip(-direction[:, 2], -1.0, 1.0))
    azimuth = np.arctan2(direction[:, 1], direction[:, 0])
    weight = np.clip((bend - _TWIST_FROM) / (_TWIST_FULL - _TWIST_FROM), 0.0, 1.0)
    upper = upper @ _rot_z(weight * _wrap(azimuth - hinge_sign * np.pi / 2))
    angles = _xyz_angles(np.swapaxes(parent, 1, 2) @ upper, signs, low, high)
    return np.column_stack([angles, bend])


# --- retargeting ------------------------------------------------------------------------------------------------
def _sample_times(clip: BvhClip, fps: float, start: float, frames: int | None, speed: float) -> np.ndarray:
    """The recording's times (seconds) of the output frames; OptionError naming a bad argument."""
    for label, value in (("fps", fps), ("speed", speed)):
        if not (is_finite_number(value) and value > 0):
            raise OptionError(f"{label} must be a positive number, got {value!r}")
    if not (is_finite_number(start) and start >= 0):
        raise OptionError(f"start must be a time in seconds of at least 0, got {start!r}")
    if start > clip.duration:
        raise OptionError(f"start={start:g} s is beyond the end of {clip.source}, which lasts {clip.duration:g} s")
    step = speed / fps
    available = int(math.floor((clip.duration - start) / step + 1e-9)) + 1
    if frames is None:
        frames = available
    elif not is_whole(frames) or frames < 1:
        raise OptionError(f"frames must be a whole number of at least 1 (or None for the rest of the clip), "
                          f"got {frames!r}")
    elif frames > available:
        raise OptionError(f"frames={frames} at fps={fps:g} and speed={speed:g} from start={start:g} s runs past the "
                          f"end of {clip.source} ({clip.duration:g} s): at most {available} frames fit")
    return start + np.arange(int(frames)) * step


def bvh_trajectory(scene: Scene, path: str | Path, fps: float = 25.0, start: float = 0.0, frames: int | None = None,
                   speed: float = 1.0) -> MotionTrajectory:
    """A BVH recording retargeted to the body scene's DOFs, sampled at ``fps`` (see the module docstring).

    ``start``: seconds into the recording of the first frame; ``frames``: how many frames (None: up to the
    recording's end); ``speed``: playback speed (2 plays the recording twice as fast, so each output frame
    steps ``speed / fps`` seconds through it). DOFs of the scene other than the body's 28 keep their default.

    Raises SceneError for a scene without the body's DOFs (names and hinge axes as in ``scenes/body.xml``),
    InputError for an unreadable file or an unknown skeleton, OptionError for bad fps, start, frames or speed.
    """
    space = scene.pose_space
    dofs = _body_dofs()
    missing = [n for names in dofs.values() for n in names if n not in space.names]
    if missing:
        raise SceneError(f"scene {scene.name!r} is not a body like the 'body' scene: it lacks the DOF(s) "
                         f"{', '.join(missing)} that BVH motion is retargeted to; use silenv.load_scene('body')")
    column = {name: space.index(name) for names in dofs.values() for name in names}
    bounds = {part: (space.lower[[column[n] for n in names]], space.upper[[column[n] for n in names]])
              for part, names in dofs.items()}
    signs = {part: _hinge_signs(scene, names[:3]) for part, names in dofs.items() if part != "root"}
    hinge = {part: _hinge_signs(scene, names[3:])[0] for part, names in dofs.items() if part.endswith(("arm", "leg"))}

    clip = read_bvh(path)
    skeleton = _skeleton_of(clip)
    times = _sample_times(clip, fps, start, frames, speed)
    positions, rotations = forward_kinematics(clip, times)
    j = {name: clip.index(name) for name in skeleton.joints}
    a = _BVH_TO_MODEL
    positions = positions @ a.T
    rotations = a @ rotations @ a.T
    identity = np.repeat(np.eye(3)[None], len(clip.names), axis=0)
    rest = _chain(clip.parents, identity[None], clip.offsets[None])[0][0] @ a.T

    hip_line = rest[j[skeleton.legs["left"][0]]] - rest[j[skeleton.legs["right"][0]]]
    if np.hypot(hip_line[0], hip_line[1]) < 1e-9:
        raise InputError(f"{clip.source}: the rest pose has the two hip joints at one place (or one above the "
                         "other), so it shows no left and right; its legs need their sideways OFFSETs")
    pelvis_rest = _segment_frame(np.array([0.0, 0.0, 1.0]), True, np.cross([0.0, 0.0, 1.0], hip_line), "pelvis",
                                 clip.source)
    back = pelvis_rest[:, 1]

    def segment(joint: str, start_joint: str, end: np.ndarray, up: bool, what: str) -> np.ndarray:
        return rotations[:, j[joint]] @ _segment_frame(end - rest[j[start_joint]], up, back, what, clip.source)

    pelvis = rotations[:, j[skeleton.pelvis]] @ pelvis_rest
    chest = segment(skeleton.chest, skeleton.spine, rest[j[skeleton.neck]], True, "trunk")
    head_end = rest[j[skeleton.head]] + a @ clip.end_sites[skeleton.head]
    head = segment(skeleton.head, skeleton.neck, head_end, True, "head")

    poses = np.repeat(space.default[None], len(times), axis=0)

    def put(part: str, values: np.ndarray) -> None:
        poses[:, [column[n] for n in dofs[part]]] = values

    heading = _rot_z(-_yaw(pelvis[0]))
    default_root = space.default[[column[n] for n in dofs["root"][:3]]]
    moved = (positions[:, j[skeleton.pelvis]] - positions[0, j[skeleton.pelvis]]) @ heading.T * skeleton.unit
    root_low, root_high = bounds["root"]
    # R = Rz(rz) Ry(ry) Rx(rx), so R^T = Rx(-rx) Ry(-ry) Rz(-rz): three hinges of signs -1
    root_angles = _xyz_angles(np.swapaxes(heading @ pelvis, 1, 2), -np.ones(3), root_low[3:], root_high[3:])
    put("root", np.column_stack([default_root + moved, root_angles]))
    put("trunk", _xyz_angles(np.swapaxes(pelvis, 1, 2) @ chest, signs["trunk"], *bounds["trunk"]))
    put("head", _xyz_angles(np.swapaxes(chest, 1, 2) @ head, signs["head"], *bounds["head"]))
    for side in ("left", "right"):
        for kind, parent, chain in (("arm", chest, skeleton.arms[side]), ("leg", pelvis, skeleton.legs[side])):
            part = f"{side}_{kind}"
            what = ("upper arm", "forearm") if kind == "arm" else ("thigh", "shank")
            upper = segment(chain[0], chain[0], rest[j[chain[1]]], False, f"{side} {what[0]}")
            lower = segment(chain[1], chain[1], rest[j[chain[2]]], False, f"{side} {what[1]}")
            low, high = bounds[part]
            put(part, _limb(parent, upper, lower, signs[part], hinge[part], low[:3], high[:3]))

    return MotionTrajectory.within(space, poses, fps, clip.source)
