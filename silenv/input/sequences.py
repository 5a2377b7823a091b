"""Target sequences: per-frame silhouettes to track, with the true pose where it is known.

Synthetic sequences are a DOF trajectory rendered through the scene's cameras, optionally with seeded
segmentation noise. Their trajectories come from:

- a scene's scripted motions (``scene.sequences``, e.g. the hand's ``abduction``, ``flexion``,
  ``rotation``, ``occlusion``; the body's ``arm-raise``, ``arms-cross``, ``walk``): keyframes at fractions
  ``t`` of ``duration_s``, each a pose given as offsets from the default pose (degrees, metres; DOFs left
  out stay at the default), interpolated with monotone cubic (PCHIP) splines, so they never overshoot;
- ``random``: smooth random motion of every DOF (a sum of three slow sinusoids per DOF, seeded), starting
  at the default pose and kept inside the bounds by clipping;
- ``static``: the default pose held still;
- recordings of real motion, named ``KIND:PATH``: ``bvh:FILE`` (motion capture of a body, retargeted by
  :mod:`silenv.input.mocap`) and ``leap:FILE`` (a Leap Motion recording of a hand, :mod:`silenv.input.leap`),
  resampled to ``fps``. Their true poses are what the recording makes of the model's DOFs; values beyond
  the model's bounds are clipped and the share of clipped frames per DOF is kept in ``clipped``.

``start`` (seconds) is where in the motion the sequence begins. ``speed`` scales how fast the motion
plays. A motion that ends where it starts loops when more frames are asked for than it lasts; one that
does not (``walk``) holds its last pose.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Mapping
from pathlib import Path

import numpy as np
from scipy.interpolate import PchipInterpolator

from silenv.core.checks import is_number, is_whole, whole
from silenv.core.exceptions import InputError, OptionError, PoseError, SceneError
from silenv.core.limits import FPS_RANGE, SPEED_RANGE, check_memory
from silenv.input.leap import leap_trajectory
from silenv.input.mocap import bvh_trajectory
from silenv.input.noise import SegmentationNoise, make_noise
from silenv.model.scene import Scene
from silenv.rendering import Renderer

__all__ = ["TargetSequence", "SyntheticSequence", "make_sequence", "available_sequences", "scripted_trajectory",
           "random_trajectory", "recording", "RECORDINGS", "DEFAULT_FPS"]

BUILTIN = ("random", "static")
DEFAULT_FPS = 25.0  # a sequence's frame rate where nothing says otherwise (a video says its own)
_DEFAULT_DURATION_S = 4.0


class TargetSequence(ABC):
    """Frames of target silhouettes ``(n_cameras, H, W)``; ``truth(i)`` is the true pose or None."""

    name: str
    fps: float
    # what to check when a camera's first frame shows no object (the session refuses to start then)
    empty_view_hint = ("the object is behind the camera or off the image: check the calibration and the scene's "
                       "placement")

    @property
    @abstractmethod
    def n_frames(self) -> int: ...

    @abstractmethod
    def target(self, frame: int) -> np.ndarray: ...

    def truth(self, frame: int) -> np.ndarray | None:
        return None

    @property
    def world_scene(self) -> Scene | None:
        """The scene whose geometry made the targets (for ground truth in 3D), when there is one."""
        return None

    @property
    def has_ground_truth(self) -> bool:
        return False

    def reseed(self, seed: int) -> None:
        """Re-draw any randomness in the targets (noise) from ``seed``."""

    def __len__(self) -> int:
        return self.n_frames

    def _check(self, frame: int) -> int:
        if not is_whole(frame) \
                or not 0 <= frame < self.n_frames:
            raise InputError(f"frame {frame!r} is not a frame of sequence {self.name!r}, which has frames 0 to "
                             f"{self.n_frames - 1}")
        return int(frame)


class SyntheticSequence(TargetSequence):
    """A known trajectory ``(n_frames, n_dof)`` rendered by ``renderer``; noise is re-drawn per frame.

    ``renderer`` draws the *world*: give it its own scene (:func:`silenv.tracking.build.build_world`, or
    ``Scene.copy()``) so that changing the fitted model's shape leaves the targets as they are.
    """

    def __init__(self, renderer: Renderer, trajectory: np.ndarray, name: str = "custom", fps: float = DEFAULT_FPS,
                 noise: None | str | Mapping | SegmentationNoise = None, seed: int = 0,
                 clipped: Mapping[str, float] | None = None):
        traj, _ = renderer.scene.pose_space.validate(trajectory)
        if fps <= 0:
            raise OptionError(f"fps must be positive, got {fps}")
        self.renderer = renderer
        self.trajectory = traj
        self.name = name
        self.fps = float(fps)
        self.noise = make_noise(noise)
        self.seed = int(seed)
        self.clipped = dict(clipped or {})  # DOF -> share of frames the source took beyond the bounds
        self._clean: dict[int, np.ndarray] = {}
        self._clean_version = renderer.scene.shape.version

    @property
    def n_frames(self) -> int:
        return self.trajectory.shape[0]

    @property
    def world_scene(self) -> Scene:
        return self.renderer.scene

    @property
    def has_ground_truth(self) -> bool:
        return True

    def reseed(self, seed: int) -> None:
        self.seed = int(seed)

    def truth(self, frame: int) -> np.ndarray:
        return self.trajectory[self._check(frame)].copy()

    def clean_target(self, frame: int) -> np.ndarray:
        """The noise-free silhouettes of the true pose, drawn with the world's current shape."""
        frame = self._check(frame)
        version = self.renderer.scene.shape.version
        if version != self._clean_version:  # cached targets belong to the shape they were drawn with
            self._clean, self._clean_version = {}, version
        if frame not in self._clean:
            self._clean[frame] = self.renderer.render(self.trajectory[frame])
        return self._clean[frame]

    def target(self, frame: int) -> np.ndarray:
        clean = self.clean_target(frame)
        if not self.noise.active:
            return clean
        return self.noise.apply(clean, np.random.default_rng([self.seed, frame]))


RECORDINGS = ("bvh", "leap")


def available_sequences(scene: Scene) -> list[str]:
    return [*scene.sequences, *BUILTIN, *(f"{kind}:FILE" for kind in scene.recordings if kind in RECORDINGS)]


def recording(name: str) -> tuple[str, str] | None:
    """``(kind, path)`` of a sequence name that names a recording (``bvh:FILE``, ``leap:FILE``), else None."""
    kind, sep, path = name.partition(":")
    return (kind, path) if sep and kind in RECORDINGS else None


def _frame_times(frames: int, fps: float, speed: float, start: float = 0.0) -> np.ndarray:
    if speed <= 0:
        raise OptionError(f"speed must be positive, got {speed}")
    return start + np.arange(frames) / fps * speed


def scripted_trajectory(scene: Scene, name: str, frames: int | None = None, fps: float = DEFAULT_FPS,
                        speed: float = 1.0, start: float = 0.0) -> np.ndarray:
    """The scene's scripted motion ``name`` sampled at ``fps``: ``(frames, n_dof)``."""
    spec = scene.sequences[name]
    space = scene.pose_space
    duration = float(spec.get("duration_s", _DEFAULT_DURATION_S))
    keys = spec.get("keyframes") if isinstance(spec, Mapping) else None
    if not isinstance(keys, list) or not all(isinstance(k, Mapping) and isinstance(k.get("t"), (int, float))
                                             and isinstance(k.get("pose", {}), Mapping) for k in keys):
        raise SceneError(f"sequence {name!r}: 'keyframes' must be a list of {{\"t\": fraction of the duration, "
                         "\"pose\": {DOF: offset}}")
    times = np.array([float(k["t"]) for k in keys]) * duration
    if len(keys) < 2 or np.any(np.diff(times) <= 0):
        raise SceneError(f"sequence {name!r}: needs at least two keyframes with increasing t")
    try:
        poses = np.stack([space.offset(key.get("pose", {})) for key in keys])
    except PoseError as exc:
        raise SceneError(f"sequence {name!r}: {exc}") from None
    out_of_bounds = (poses < space.lower) | (poses > space.upper)
    if np.any(out_of_bounds):
        k, i = np.argwhere(out_of_bounds)[0]
        raise SceneError(f"sequence {name!r}, keyframe {k}: DOF {space.names[i]!r} leaves its bounds")
    if frames is None:
        frames = int(round(duration * fps / speed)) + 1
    t = _frame_times(frames, fps, speed, start)
    periodic = np.allclose(poses[0], poses[-1])
    t = np.mod(t, duration) if periodic else np.minimum(t, duration)
    return np.clip(PchipInterpolator(times, poses, axis=0)(t), space.lower, space.upper)


def random_trajectory(scene: Scene, frames: int, fps: float = DEFAULT_FPS, speed: float = 1.0, seed: int = 0,
                      amplitude: float = 0.1, start: float = 0.0) -> np.ndarray:
    """Smooth random motion of all DOFs from the default pose: ``(frames, n_dof)``.

    Each DOF moves by up to about ``2 * amplitude`` of its span, at frequencies of 0.1-0.4 Hz.
    """
    space = scene.pose_space
    rng = np.random.default_rng(seed)
    t = _frame_times(frames, fps, speed, start)[:, None, None]
    freq = rng.uniform(0.1, 0.4, (1, space.n_dof, 3))
    phase = rng.uniform(0, 2 * np.pi, (1, space.n_dof, 3))
    weight = rng.dirichlet(np.ones(3), space.n_dof)[None]
    wave = (weight * (np.sin(2 * np.pi * freq * t + phase) - np.sin(phase))).sum(axis=2)
    return space.clip(space.default + amplitude * space.span * wave)


def make_sequence(name: str, renderer: Renderer, frames: int | None = None, fps: float = DEFAULT_FPS,
                  speed: float = 1.0, noise: None | str | Mapping | SegmentationNoise = None, seed: int = 0,
                  amplitude: float = 0.1, start: float = 0.0) -> SyntheticSequence:
    """A synthetic sequence by name for ``renderer``'s scene and cameras; see the module docstring.

    ``frames`` None plays the motion once (scripted motions), for 4 s (``random``, ``static``) or to the
    recording's end. The trajectory and the target images it will cache are estimated first and refused
    above the memory limit (:mod:`silenv.core.limits`).
    """
    scene = renderer.scene
    for label, value, (low, high) in (("fps", fps, FPS_RANGE), ("speed", speed, SPEED_RANGE)):
        if not is_number(value) \
                or not (np.isfinite(value) and low <= value <= high):
            raise OptionError(f"{label} must be a number from {low:g} to {high:g}, got {value!r}")
    if not is_number(start) \
            or not (np.isfinite(start) and start >= 0):
        raise OptionError(f"start must be a time in seconds of at least 0, got {start!r}")
    if frames is not None:
        whole(frames, "frames", 1)
    source = recording(name)
    if source is not None:
        return _recorded_sequence(*source, renderer, frames, fps, speed, noise, seed, start)
    if name not in scene.sequences and name not in BUILTIN:
        raise OptionError(f"unknown sequence {name!r} for scene {scene.name!r}; available: "
                          f"{available_sequences(scene)}")
    if frames is None:
        duration = float(scene.sequences[name].get("duration_s", _DEFAULT_DURATION_S)) if name in scene.sequences \
            else _DEFAULT_DURATION_S
        frames = int(round(duration * fps / speed)) + 1 if name in scene.sequences else int(duration * fps)
    n_cam, height, width = renderer.image_shape
    check_memory(f"{frames:,} frames of {name!r} (trajectory and target images)",
                 frames * (8.0 * scene.pose_space.n_dof + n_cam * height * width), "track fewer frames (--frames)")
    if name in scene.sequences:
        traj = scripted_trajectory(scene, name, frames, fps, speed, start)
    elif name == "random":
        traj = random_trajectory(scene, frames, fps, speed, seed, amplitude, start)
    else:
        traj = np.repeat(scene.pose_space.default[None], frames, axis=0)
    return SyntheticSequence(renderer, traj, name=name, fps=fps, noise=noise, seed=seed)


def _recorded_sequence(kind: str, path: str, renderer: Renderer, frames: int | None, fps: float, speed: float,
                       noise: None | str | Mapping | SegmentationNoise, seed: int,
                       start: float) -> SyntheticSequence:
    """The sequence of a recording (``bvh:FILE``, ``leap:FILE``), converted to the scene's DOFs."""
    if not path.strip():
        raise OptionError(f"sequence '{kind}:' names no file; give {kind}:PATH")
    convert = bvh_trajectory if kind == "bvh" else leap_trajectory
    motion = convert(renderer.scene, path, fps=fps, start=start, frames=frames, speed=speed)
    n_cam, height, width = renderer.image_shape
    check_memory(f"{len(motion.poses):,} frames of {path} (target images)", len(motion.poses) * n_cam * height * width,
                 "track fewer frames (--frames)")
    names = renderer.scene.pose_space.names
    clipped = {n: float(c) for n, c in zip(names, motion.clipped, strict=True) if c > 0}
    return SyntheticSequence(renderer, motion.poses, name=f"{kind}:{Path(path).stem}", fps=fps, noise=noise,
                             seed=seed, clipped=clipped)
