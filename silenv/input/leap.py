"""Leap Motion recordings (leapjs-playback JSON) converted to a hand scene's 21 DOF.

:func:`read_leap` reads a recording as ``leapjs-playback`` saves it once decompressed (``{"metadata": ...,
"frames": [...]}``; the ``.json.lz`` originals are LZString text and must be decompressed first);
:func:`leap_trajectory` turns it into DOF values of the ``hand`` scene, resampled to a tracking rate.

What is read. Each frame's first hand of type ``"right"`` (the model is a right hand; left hands are
ignored and a second right hand, which Leap reports only by mistake, too) and its five fingers from
``pointables`` (matched by ``handId``; tools skipped): ``mcpPosition``, ``pipPosition``, ``dipPosition``,
``tipPosition``. Frames without such a hand, without all five fingers, or with a zero-length bone or palm
vector are *skipped* (counted in :attr:`LeapRecording.skipped_frames`); the resampler interpolates across
the gap they leave, however long it is. A frame that is malformed (a field missing or not numbers) is
not skipped: it raises :class:`~silenv.core.exceptions.InputError`. Times are seconds since the first frame that
was kept, so frames before the hand first appears are dropped.

Conventions (the model's, from ``scenes/hand.xml``: palm frame with fingers along +z, palm facing -y,
thumb towards +x; every finger's base turns about its y axis for abduction, then about its x axis for
flexion, with its bone along its z axis; positive flexion bends towards the palm):

- Palm frame in Leap: z = ``direction`` (palm to fingers), y = minus ``palmNormal`` (made orthogonal to
  z), x = y cross z, which points to the thumb for a right hand, as the model's +x does.
- Global pose: only the motion relative to the trajectory's first frame (the recording at ``start``) is
  kept; the absolute placement over the device is not. The first frame sits at the scene's default
  position and orientation (where its cameras look; the hand's is the identity), and the world frame is
  the palm frame of that first frame: root rotation ``R(t) = H(t0)^T H(t)`` (after the default
  orientation) with ``H`` the palm frame in device coordinates, turned into the pose space's extrinsic
  x-y-z Euler angles. The palm centre (Leap's ``palmPosition``, here the
  model point midway between the wrist and the mean of the four finger bases) moves by
  ``H(t0)^T (p(t) - p(t0))`` metres; the root translation is what puts it there.
- Fingers (index to little), in the palm frame, where each finger's base frame is the palm's (Leap gives no
  metacarpal positions, so the palm plane stands for the metacarpals):

  * ``<f>_abd`` turns the finger's flexion plane about the palm normal: the plane through the normal that
    best holds its three bones (least squares). For a straight finger that is the proximal phalanx's
    direction projected into the palm plane, measured from the palm direction; unlike that projection it
    stays defined in a fist, where the proximal phalanx points along the normal. Positive is towards the
    thumb, so spreading is positive for the index and negative for the ring and little fingers. A curled
    finger's plane leans with it (curled little fingers converge on the thumb: negative abduction).
  * ``<f>_flex1``: the proximal phalanx (mcp -> pip) out of the palm plane within that flexion plane,
    towards the palm positive (MCP flexion).
  * ``<f>_flex2``: the signed angle from the proximal to the middle phalanx (pip -> dip) about the flexion
    axis (PIP flexion); a bone's component out of the flexion plane is what the model cannot show.
  * the distal phalanx (dip -> tip) is not fitted: the model couples it at 2/3 of ``flex2``.

  Leap's skeleton puts its palm ``direction`` about 10 deg radial of its middle finger even with the
  fingers together, so converted middle, ring and little abductions sit at -10 to -20 deg at rest and
  the little finger's spread (down to -52 deg in the recordings) clips at the model's -20 deg.
- Thumb: Leap's thumb has a zero-length metacarpal, so its "mcp" is the carpometacarpal joint and its
  bones mcp -> pip, pip -> dip, dip -> tip are the metacarpal, the proximal and the distal phalanx, the
  model's three thumb segments. The same rules apply in the model's thumb base frame (``thumb1``'s frame,
  rotated from the palm's) instead of the palm frame: ``thumb_abd`` about its y axis, ``thumb_flex1`` the
  carpometacarpal flexion, ``thumb_flex2`` the metacarpophalangeal flexion (its hyperextension, which
  Leap reports up to ~17 deg, clips at 0); the interphalangeal joint is coupled in the model and not
  fitted. The model's thumb flexion plane must hold that oblique y axis; Leap's thumb twists out of it,
  which leaves its bones up to ~10 deg (median) from Leap's.

Resampling: the recording's irregular timestamps (~110 fps) are sampled at ``start + k * speed / fps``.
The palm orientation is interpolated as a rotation (spherical linear interpolation), which never wraps
and stays right near the Euler angles' gimbal lock; positions and finger angles (unwrapped) linearly.
Values beyond the pose space's bounds (finger ranges, root translation of +-0.08 m) are clipped, the
fraction of frames clipped per DOF is returned in :attr:`MotionTrajectory.clipped`, and a warning names
the DOFs clipped; the root's Euler angles are always within their bounds.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from silenv.core.checks import is_number, is_whole
from silenv.core.exceptions import InputError, OptionError, SceneError
from silenv.core.limits import FPS_RANGE, SPEED_RANGE
from silenv.input.trajectory import MotionTrajectory
from silenv.model.scene import Scene

__all__ = ["LeapRecording", "read_leap", "leap_trajectory", "FINGERS"]

FINGERS = ("thumb", "index", "middle", "ring", "little")  # Leap pointable types 0..4
_JOINT_KEYS = ("mcpPosition", "pipPosition", "dipPosition", "tipPosition")
_HAND_KEYS = ("palmPosition", "palmNormal", "direction")
_MIN_LENGTH_M = 1e-6  # bones and palm vectors shorter than this have no direction: the frame is skipped
_ABDUCTION_PRIOR = 1e-3
_FORMAT_HINT = ("a Leap Motion recording saved by leapjs-playback, decompressed to JSON text "
                "({\"metadata\": ..., \"frames\": [...]}); .json.lz files are LZString text, decompress them first")


@dataclass(frozen=True)
class LeapRecording:
    """The usable frames of a Leap recording, in the Leap device frame (y up, z towards the user).

    ``times_s`` ``(n,)`` seconds since the first usable frame, strictly increasing; ``palm_position``
    ``(n, 3)`` metres; ``palm_normal``, ``palm_direction`` ``(n, 3)`` unit vectors as Leap gives them
    (normalised, not made orthogonal); ``joints`` ``(n, 5, 4, 3)`` metres: mcp, pip, dip, tip of thumb,
    index, middle, ring, little; ``skipped_frames``: frames of the file without a usable right hand.
    """

    times_s: np.ndarray
    palm_position: np.ndarray
    palm_normal: np.ndarray
    palm_direction: np.ndarray
    joints: np.ndarray
    source: str
    skipped_frames: int


# --- reading -------------------------------------------------------------------------------------------
def read_leap(path: str | Path) -> LeapRecording:
    """Read a Leap recording; raise :class:`~silenv.core.exceptions.InputError` if it cannot be used.

    See the module docstring for which hand and frames are kept.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read Leap recording {path}: {exc}; give the path of {_FORMAT_HINT}") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputError(f"Leap recording {path} is not JSON ({exc}); expected {_FORMAT_HINT}") from None
    if not isinstance(data, dict) or not isinstance(data.get("frames"), list):
        raise InputError(f"Leap recording {path} has no \"frames\" list at its top level; expected {_FORMAT_HINT}")
    frames = data["frames"]
    if not frames:
        raise InputError(f"Leap recording {path} has no frames (its \"frames\" list is empty); record a clip first")

    kept: list[tuple[float, list[np.ndarray], np.ndarray]] = []
    for index, frame in enumerate(frames):
        parsed = _parse_frame(frame, f"Leap recording {path}, frame {index}")
        if parsed is not None:
            kept.append(parsed)
    if not kept:
        raise InputError(f"Leap recording {path} has no frame with a right hand and its five fingers (of "
                         f"{len(frames)} frames); the hand model is a right hand, so record a right hand")

    stamps = np.array([k[0] for k in kept])
    steps = np.diff(stamps)
    if np.any(steps <= 0):
        at = int(np.flatnonzero(steps <= 0)[0]) + 1
        raise InputError(f"Leap recording {path}: the timestamps of its usable frames must increase, but usable "
                         f"frame {at} has timestamp {stamps[at]:.0f} us after {stamps[at - 1]:.0f} us; the frames "
                         "must be in recording order, each once")
    hand = np.array([k[1] for k in kept]) * 1e-3
    return LeapRecording(
        times_s=(stamps - stamps[0]) * 1e-6,
        palm_position=hand[:, 0],
        palm_normal=_unit(hand[:, 1]),
        palm_direction=_unit(hand[:, 2]),
        joints=np.array([k[2] for k in kept]) * 1e-3,
        source=str(path),
        skipped_frames=len(frames) - len(kept),
    )


def _parse_frame(frame: Any, where: str) -> tuple[float, list[np.ndarray], np.ndarray] | None:
    """``(timestamp in us, [palm position, normal, direction] in mm, joints (5, 4, 3) mm)`` or None to skip."""
    if not isinstance(frame, dict):
        raise InputError(f"{where} is not a JSON object; expected {_FORMAT_HINT}")
    stamp = _number(frame.get("timestamp"), f"{where}: \"timestamp\" (microseconds)")
    hands = _list(frame.get("hands", []), f"{where}: \"hands\"")
    right = [h for h in hands if isinstance(h, dict) and h.get("type") == "right"]
    if not right:
        untyped = [h for h in hands if not isinstance(h, dict) or h.get("type") not in ("left", "right")]
        if untyped:
            raise InputError(f"{where}: each hand must be an object with \"type\" \"left\" or \"right\", got "
                             f"{str(untyped[0])[:80]}; expected {_FORMAT_HINT} (protocol 6 or later)")
        return None
    hand = right[0]
    palm = [_vector(hand.get(key), f"{where}: hand \"{key}\"") for key in _HAND_KEYS]
    fingers: dict[int, np.ndarray] = {}
    for pointable in _list(frame.get("pointables", []), f"{where}: \"pointables\""):
        if not isinstance(pointable, dict):
            raise InputError(f"{where}: each pointable must be an object, got {str(pointable)[:80]}")
        if pointable.get("handId") != hand.get("id") or pointable.get("tool"):
            continue
        kind = pointable.get("type")
        if not is_whole(kind) or not 0 <= kind < len(FINGERS):
            raise InputError(f"{where}: a finger's \"type\" must be 0 (thumb) to 4 (pinky), got {kind!r}")
        fingers[kind] = np.array([_vector(pointable.get(key), f"{where}: {FINGERS[kind]} \"{key}\"")
                                  for key in _JOINT_KEYS])
    if len(fingers) < len(FINGERS):
        return None
    joints = np.array([fingers[k] for k in range(len(FINGERS))])
    lengths_m = 1e-3 * np.concatenate([np.linalg.norm(np.diff(joints, axis=1), axis=2).ravel(),
                                       np.linalg.norm(palm[1:], axis=1)])
    if np.any(lengths_m < _MIN_LENGTH_M):
        return None
    return stamp, palm, joints


def _number(value: Any, what: str) -> float:
    if not is_number(value) or not math.isfinite(value):
        raise InputError(f"{what} must be a finite number, got {value!r}; expected {_FORMAT_HINT}")
    return float(value)


def _list(value: Any, what: str) -> list:
    if not isinstance(value, list):
        raise InputError(f"{what} must be a list, got {str(value)[:80]}; expected {_FORMAT_HINT}")
    return value


def _vector(value: Any, what: str) -> np.ndarray:
    if not (isinstance(value, list) and len(value) == 3):
        raise InputError(f"{what} must be 3 numbers [x, y, z], got {str(value)[:80]}; expected {_FORMAT_HINT}")
    return np.array([_number(v, what) for v in value])


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


# --- the hand model ------------------------------------------------------------------------------------
@dataclass(frozen=True)
class _HandModel:
    """What the conversion needs of a hand scene: DOF indices, finger base frames, the palm centre."""

    root: np.ndarray  # indices of root_tx, _ty, _tz, _rx, _ry, _rz
    fingers: np.ndarray  # (5, 3) indices of <f>_abd, <f>_flex1, <f>_flex2
    base: np.ndarray  # (5, 3, 3) each finger's base frame (before its joints turn) in the palm frame
    palm_centre: np.ndarray  # (3,) in the palm frame, metres


def _hand_model(scene: Scene) -> _HandModel:
    """Read and check the scene's hand conventions (see the module docstring); SceneError if it has others."""
    space, model = scene.pose_space, scene.model
    root_names = [f"root_{k}" for k in ("tx", "ty", "tz", "rx", "ry", "rz")]
    finger_names = [[f"{f}_{j}" for j in ("abd", "flex1", "flex2")] for f in FINGERS]
    missing = [n for n in [*root_names, *sum(finger_names, [])] if n not in space.names]
    if missing:
        raise SceneError(f"scene {scene.name!r} is not a hand scene: it lacks the DOF(s) {missing}; Leap recordings "
                         "convert to the 'hand' scene (or one with the same DOF names and joint axes)")
    root_joint = int(space.joint_of_dof[space.index("root_tx")])
    if int(model.jnt_type[root_joint]) != int(mujoco.mjtJoint.mjJNT_FREE):
        raise SceneError(f"scene {scene.name!r}: the Leap conversion needs root_* to be the palm's free joint")
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)  # qpos0: every joint at zero
    root_body = int(model.jnt_bodyid[root_joint])
    palm_to_world = data.xmat[root_body].reshape(3, 3)
    base, starts = [], []
    for names in finger_names:
        abd, flex1, flex2 = (model.joint(n) for n in names)
        body = int(abd.bodyid[0])
        axes_ok = (int(flex1.bodyid[0]) == body and int(model.body_parentid[flex2.bodyid[0]]) == body
                   and np.allclose(abd.axis, [0, 1, 0]) and np.allclose(flex1.axis, [1, 0, 0])
                   and np.allclose(flex2.axis, [1, 0, 0]))
        bone = model.body_pos[int(flex2.bodyid[0])]
        if not (axes_ok and np.allclose(bone[:2], 0) and bone[2] > 0):
            raise SceneError(f"scene {scene.name!r}: the Leap conversion needs {names[0]} about the y axis, then "
                             f"{names[1]} about the x axis of the same body, {names[2]} about x on a child body "
                             "along +z (as in scenes/hand.xml); this scene's joints differ")
        base.append(palm_to_world.T @ data.xmat[body].reshape(3, 3))
        starts.append(palm_to_world.T @ (data.xpos[body] - data.xpos[root_body]))
    palm_centre = 0.5 * np.mean(starts[1:], axis=0)  # midway between the wrist (palm origin) and the finger bases
    return _HandModel(np.array([space.index(n) for n in root_names]),
                      np.array([[space.index(n) for n in names] for names in finger_names]),
                      np.array(base), palm_centre)


# --- conversion --------------------------------------------------------------------------------------
def _palm_frames(normal: np.ndarray, direction: np.ndarray) -> np.ndarray:
    """Palm frames ``(n, 3, 3)`` in device coordinates, columns x (thumb side), y (back of hand), z (fingers)."""
    z = _unit(direction)
    back = -normal + np.sum(normal * z, axis=-1, keepdims=True) * z
    y = _unit(back)
    return np.stack([np.cross(y, z), y, z], axis=-1)


def _finger_angles(hand: _HandModel, palm: np.ndarray, joints: np.ndarray) -> np.ndarray:
    """``(n, 5, 3)`` radians: abduction, first and second flexion of each finger (module docstring)."""
    bones = np.diff(joints, axis=2)  # (n, 5, 3 bones, 3): proximal, middle, distal
    local = _unit(np.einsum("nfbj,nji,fik->nfbk", bones, palm, hand.base))  # in each finger's base frame
    # The flexion axis: in the base's x-z plane (abduction turns about y), perpendicular to the bones in the
    # least-squares sense: the eigenvector of the smallest eigenvalue of sum_b (u_xz u_xz^T) + eps z z^T.
    # eps is a weak prior for abduction 0 where the bones span no plane (a straight finger pointing out of
    # the palm); it moves an abduction by at most eps / (2 sum_b |u_xz|^2) rad, under 0.1 deg unless every
    # bone of the finger is within 20 deg of the base's y axis.
    planar = local[..., [0, 2]]
    scatter = np.einsum("nfbi,nfbj->nfij", planar, planar)
    scatter[..., 1, 1] += _ABDUCTION_PRIOR
    _, vectors = np.linalg.eigh(scatter)
    axis_xz = vectors[..., 0] * np.where(vectors[..., 0, 0:1] < 0, -1.0, 1.0)  # x > 0: |abduction| < 90 deg
    abd = np.arctan2(-axis_xz[..., 1], axis_xz[..., 0])
    first, second = local[:, :, 0], local[:, :, 1]
    zero = np.zeros_like(abd)
    forward = np.stack([np.sin(abd), zero, np.cos(abd)], axis=-1)  # base z after abduction
    axis = np.stack([np.cos(abd), zero, -np.sin(abd)], axis=-1)  # base x after abduction: the flexion axis
    flex1 = np.arctan2(-first[..., 1], np.sum(first * forward, axis=-1))
    flex2 = np.arctan2(np.sum(np.cross(first, second) * axis, axis=-1), np.sum(first * second, axis=-1))
    return np.stack([abd, flex1, flex2], axis=-1)


def _sample_times(recording: LeapRecording, fps: float, start: float, frames: int | None,
                  speed: float) -> np.ndarray:
    """Recording times of the trajectory's frames; OptionError for arguments the recording cannot meet."""
    for label, value, (low, high) in (("fps", fps, FPS_RANGE), ("speed", speed, SPEED_RANGE)):
        if not is_number(value) \
                or not (np.isfinite(value) and low <= value <= high):
            raise OptionError(f"{label} must be a number from {low:g} to {high:g}, got {value!r}")
    end = float(recording.times_s[-1])
    if not is_number(start) \
            or not (np.isfinite(start) and 0 <= start <= end):
        raise OptionError(f"start must be seconds from 0 to {end:.3f}, the length of {recording.source} (from its "
                          f"first frame with a hand), got {start!r}")
    step = speed / fps
    available = int(math.floor((end - start) / step + 1e-9)) + 1
    if frames is None:
        frames = available
    elif not is_whole(frames) or not 1 <= frames <= available:
        raise OptionError(f"frames must be a whole number from 1 to {available} (what {recording.source} holds "
                          f"from start={start:g} s at fps={fps:g} and speed={speed:g}), got {frames!r}; "
                          "or None for all of them")
    return np.minimum(start + step * np.arange(int(frames)), end)  # rounding may pass the end by 1e-16 s


def leap_trajectory(scene: Scene, path: str | Path, fps: float = 25.0, start: float = 0.0,
                    frames: int | None = None, speed: float = 1.0) -> MotionTrajectory:
    """The Leap recording at ``path`` as poses of the hand ``scene``, ``frames`` frames at ``fps``.

    ``start`` is seconds into the recording (since its first frame with a hand), ``frames`` None plays to
    its end, ``speed`` > 1 plays it faster. Conventions, clipping and resampling: the module docstring.
    Raises SceneError for a scene without the hand's DOFs, InputError for a file that cannot be used,
    OptionError for arguments the recording cannot meet.
    """
    hand = _hand_model(scene)
    recording = read_leap(path)
    times = _sample_times(recording, fps, start, frames, speed)
    space = scene.pose_space

    palm = _palm_frames(recording.palm_normal, recording.palm_direction)
    angles = np.unwrap(_finger_angles(hand, palm, recording.joints).reshape(len(palm), -1), axis=0)
    if len(recording.times_s) > 1:
        rotation = Slerp(recording.times_s, Rotation.from_matrix(palm))(times).as_matrix()
    else:
        rotation = np.repeat(palm, len(times), axis=0)
    position = np.stack([np.interp(times, recording.times_s, c) for c in recording.palm_position.T], axis=1)
    finger = np.stack([np.interp(times, recording.times_s, a) for a in angles.T], axis=1)

    relative = np.einsum("ji,njk->nik", rotation[0], rotation)  # H(t0)^T H(t)
    # the root's move in the first palm frame: the palm centre's H(t0)^T (p - p0), less its turn about the centre
    moved = (position - position[0]) @ rotation[0] + hand.palm_centre - relative @ hand.palm_centre
    poses = np.repeat(space.default[None], len(times), axis=0)
    start_pose = Rotation.from_euler("xyz", space.default[hand.root[3:]])
    poses[:, hand.root[:3]] += start_pose.apply(moved)
    poses[:, hand.root[3:]] = (start_pose * Rotation.from_matrix(relative)).as_euler("xyz")
    poses[:, hand.fingers.ravel()] = finger

    return MotionTrajectory.within(space, poses, fps, recording.source)
