"""The Gymnasium environment: move a model's pose, one increment per step, to match target silhouettes.

Registered as ``silenv/HandTracking-v0`` and ``silenv/BodyTracking-v0`` (``import silenv`` does it).
It holds no rendering and no optimiser code: it drives a :class:`~silenv.session.TrackingSession`, the
same budget clock the Tracker uses.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from silenv.exceptions import InputError, OptionError, PoseError, UsageError
from silenv.noise import SegmentationNoise
from silenv.rendering import Renderer, make_renderer
from silenv.scene import load_scene
from silenv.sequences import SyntheticSequence, TargetSequence, make_sequence
from silenv.session import TrackingSession, initial_pose
from silenv.visualize import comparison_panel

__all__ = ["SilhouetteTrackingEnv"]


class SilhouetteTrackingEnv(gym.Env):
    """Silhouette tracking as an MDP: actions are DOF increments, the target advances on a render budget.

    **Action**: ``Box(-span, span, (n_dof,), float32)``: an increment per DOF, in DOF units (radians for
    rotations, metres for translations; ``span = upper - lower``). The new pose is ``clip(pose + action)``:
    it is kept inside the bounds. An all-zero action means "wait": the model keeps its pose and the target
    moves on to the next frame at once.

    **Observation** (``Dict``, accepted by stable-baselines3's ``MultiInputPolicy``):
    ``target`` and ``model``: ``uint8`` 0/255 silhouettes ``(n_cameras, H, W)`` of the input and of the
    model's current pose; ``pose``: the current pose ``(n_dof,)`` float32; ``budget_left``: the fraction
    of the current frame's budget still left, ``(1,)`` in [0, 1].

    **Reward**: the decrease of the silhouette error (``error``, default ``normalized``: differing pixels
    over target pixels) that the step's new pose brings, measured against the target it was evaluated on.

    **Frame clock**: every new pose costs one render, a pose already evaluated in this frame none. After
    ``renders_per_frame`` renders (or at the wall-clock rate ``realtime_hz``, or after
    ``max_steps_per_frame`` steps, which bounds episodes of revisits) the target advances; the model
    carries the best pose it evaluated in the frame into the next. The episode is truncated after the last
    frame; it never terminates.

    **info**: ``error`` (the measure), ``pixel_error`` (XOR count), ``iou``, ``frame``, ``renders_used``,
    ``renders_left``, ``steps_in_frame``, ``pose`` (float64, exact) and, for synthetic sequences,
    ``true_pose`` and ``dof_error`` (absolute per DOF, rotations wrapped).

    **Settings** (``gymnasium.make`` kwargs): ``scene``, ``cameras``, ``resolution``, ``sequence`` (a name
    or a :class:`~silenv.sequences.TargetSequence` built for this scene and resolution), ``frames``, ``fps``,
    ``speed``, ``renders_per_frame`` (150, as in the paper), ``realtime_hz``, ``noise``, ``backend``,
    ``renderer`` (the model's renderer; by default a synthetic sequence's own, else one built from
    ``scene``, ``cameras``, ``backend`` and ``resolution``),
    ``init_noise`` (initial pose offset from the true first pose: Gaussian, in step units), ``error``,
    ``max_steps_per_frame`` (default 4 x renders_per_frame), ``render_mode`` (``"rgb_array"``: per camera
    the input, the model and their overlay side by side).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 25}

    def __init__(self, scene: str | Path = "hand", cameras: int | str | list[str] = 1,
                 resolution: tuple[int, int] | str = (80, 60), sequence: str | TargetSequence = "random",
                 frames: int | None = None, fps: float = 25.0, speed: float = 1.0, renders_per_frame: int = 150,
                 realtime_hz: float | None = None, noise: None | str | Mapping | SegmentationNoise = None,
                 backend: str = "auto", init_noise: float = 0.0, error: str = "normalized",
                 max_steps_per_frame: int | None = None, render_mode: str | None = None, render_scale: int = 2,
                 renderer: Renderer | None = None):
        if render_mode not in (None, "rgb_array"):
            raise OptionError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        if int(renders_per_frame) < 1:
            raise OptionError(f"renders_per_frame must be at least 1, got {renders_per_frame}")
        if init_noise < 0:
            raise OptionError(f"init_noise must be >= 0 (a standard deviation in step units), got {init_noise}")
        if renderer is None and isinstance(sequence, SyntheticSequence):
            renderer = sequence.renderer
        if renderer is None:
            renderer = make_renderer(load_scene(scene, cameras=cameras), backend, resolution)
        self.renderer = renderer
        if isinstance(sequence, TargetSequence):
            self.sequence = sequence
            if sequence.target(0).shape != renderer.image_shape:
                raise InputError(f"the sequence's targets have shape {sequence.target(0).shape} but the model renders "
                                 f"{renderer.image_shape} (cameras, H, W); give a renderer with the sequence's cameras")
        else:
            self.sequence = make_sequence(sequence, renderer, frames=frames, fps=fps, speed=speed, noise=noise)
        self.scene = self.renderer.scene
        self.render_mode = render_mode
        self.render_scale = int(render_scale)
        self.metadata = {**self.metadata, "render_fps": self.sequence.fps}
        self.init_noise = float(init_noise)
        self.renders_per_frame = int(renders_per_frame)
        self.max_steps_per_frame = int(max_steps_per_frame or 4 * self.renders_per_frame)
        self.session = TrackingSession(self.sequence, self.renderer, self.renders_per_frame, error, realtime_hz)
        space = self.scene.pose_space
        n_cam, h, w = self.renderer.image_shape
        span = space.span.astype(np.float32)
        self.action_space = spaces.Box(-span, span, dtype=np.float32)
        self.observation_space = spaces.Dict({
            "target": spaces.Box(0, 255, (n_cam, h, w), dtype=np.uint8),
            "model": spaces.Box(0, 255, (n_cam, h, w), dtype=np.uint8),
            "pose": spaces.Box(space.lower.astype(np.float32), space.upper.astype(np.float32), dtype=np.float32),
            "budget_left": spaces.Box(0.0, 1.0, (1,), dtype=np.float32),
        })
        self._steps_in_frame = 0
        self._target_image: tuple[np.ndarray | None, np.ndarray | None] = (None, None)

    # --- gymnasium API ------------------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        self.sequence.reseed(int(self.np_random.integers(2**31 - 1)))
        options = options or {}
        if "initial_pose" in options:
            start = np.asarray(options["initial_pose"], dtype=np.float64)
        else:
            start = initial_pose(self.scene, self.sequence, self.np_random, self.init_noise)
        self.session.start(start)
        self._steps_in_frame = 0
        return self._observation(), self._info()

    def step(self, action):
        if self.session.done:
            raise UsageError("the episode is over (truncated); call reset()")
        space = self.scene.pose_space
        action = np.asarray(action, dtype=np.float64)
        if action.shape != (space.n_dof,):
            raise PoseError(f"action must be {space.n_dof} DOF increments, shape ({space.n_dof},); got {action.shape}")
        if not np.all(np.isfinite(action)):
            bad = space.names[int(np.argmin(np.isfinite(action)))]
            raise PoseError(f"action contains NaN or infinity at DOF {bad!r}")
        session = self.session
        waiting = not np.any(action)
        reward = 0.0
        if not waiting:
            before = session.error
            reward = before - session.move(space.clip(session.pose + action))
        self._steps_in_frame += 1
        truncated = False
        if waiting or session.frame_over or self._steps_in_frame >= self.max_steps_per_frame:
            session.advance()
            truncated = session.done
            self._steps_in_frame = 0
        return self._observation(), float(reward), False, truncated, self._info()

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array":
            return None
        obj = self.session.objective
        return comparison_panel(obj.target, obj.silhouettes(self.session.pose), self.render_scale)

    def close(self) -> None:
        self.renderer.close()

    # --- helpers ------------------------------------------------------------------------------------------
    def _observation(self) -> dict[str, np.ndarray]:
        obj, s = self.session.objective, self.session
        if self._target_image[0] is not obj.target:  # the target changes once per frame
            self._target_image = (obj.target, obj.target.view(np.uint8) * np.uint8(255))
        return {
            "target": self._target_image[1].copy(),
            "model": obj.silhouettes(s.pose).view(np.uint8) * np.uint8(255),
            "pose": s.pose.astype(np.float32),  # the session keeps it in bounds; float32 rounding keeps order
            "budget_left": np.array([s.budget_left], dtype=np.float32),
        }

    def _info(self) -> dict[str, Any]:
        s, obj = self.session, self.session.objective
        info = {
            "error": s.error, "pixel_error": obj.pixel_error(s.pose), "iou": obj.iou(s.pose),
            "frame": s.frame, "renders_used": obj.renders_used, "renders_left": obj.renders_left,
            "steps_in_frame": self._steps_in_frame, "pose": s.pose.copy(),
        }
        truth = s.truth()
        if truth is not None:
            info["true_pose"] = truth
            info["dof_error"] = np.abs(self.scene.pose_space.difference(s.pose, truth))
        return info
