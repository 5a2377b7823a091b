"""Motion capture retargeted to the body scene's 28 DOF: a BVH recording as a DOF trajectory.

Reading BVH files and posing their skeletons: :mod:`silenv.input.bvh`. :func:`bvh_trajectory` turns a
recording into DOF values of the ``body`` scene (or any scene with its DOF names and hinge axes), resampled
to a tracking rate, as a :class:`~silenv.input.trajectory.MotionTrajectory`.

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
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from silenv.core.checks import is_finite_number, is_whole
from silenv.core.exceptions import InputError, OptionError, SceneError
from silenv.input.bvh import BvhClip, compose_chain, forward_kinematics, read_bvh
from silenv.input.trajectory import MotionTrajectory

if TYPE_CHECKING:
    from silenv.model.scene import Scene

__all__ = ["bvh_trajectory"]


# --- skeleton variants and the model ------------------------------------------------------------------------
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
    rest = compose_chain(clip.parents, identity[None], clip.offsets[None])[0][0] @ a.T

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
