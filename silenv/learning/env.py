"""The Gymnasium environment: move a model's pose, one increment per step, to match target silhouettes.

Registered as ``silenv/HandTracking-v0`` and ``silenv/BodyTracking-v0`` (``import silenv`` does it).
It holds no rendering and no optimiser code: it drives a :class:`~silenv.tracking.session.TrackingSession`, the
same budget clock the Tracker uses.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

import silenv.optimizers as optimizers
from silenv.core.checks import is_whole, whole
from silenv.core.exceptions import InputError, OptionError, PoseError, UsageError
from silenv.input.sequences import SyntheticSequence, TargetSequence, make_sequence
from silenv.output.viewer import Viewer, check_viewer
from silenv.output.visualize import ComparisonView
from silenv.rendering import Renderer, make_renderer
from silenv.tracking.build import build_model, build_world, input_rig, plugin_of, renderer_options, start_pose
from silenv.tracking.config import RunConfig, as_config
from silenv.tracking.session import TrackingSession

__all__ = ["SilhouetteTrackingEnv", "ENV_DEFAULTS"]

# the settings a sequence object or a given renderer= already fixes (so giving them as well is an error)
_WORLD_SETTINGS = ("cameras", "resolution", "frames", "fps", "speed", "noise", "world_shape")
_MODEL_SETTINGS = ("cameras", "resolution", "backend", "backend_options", "threads", "model_shape")
# where the env's defaults differ from RunConfig's (the main job's)
ENV_DEFAULTS: dict[str, Any] = {"cameras": 1, "sequence": "random", "frames": None, "error": "normalized"}
# reset(options=...) keys: one for this episode, the others settings kept from this episode on
_EPISODE_OPTIONS = ("initial_pose", "noise_seed")
_SETTING_OPTIONS = ("speed", "init_noise", "seed")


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
    frame; it never terminates. The registered ids add gymnasium's ``TimeLimit`` at 60,000 steps, the longest
    episode the defaults allow (100 frames of the ``random`` sequence x ``max_steps_per_frame`` 600): a
    safety bound that never cuts an episode at the defaults; with more frames or renders per frame pass
    a larger ``gymnasium.make(..., max_episode_steps=N)``.

    **Reset options**: ``initial_pose`` (a pose, for this episode; default: what the ``init`` setting says:
    the true first pose, or the default pose, plus ``init_noise``, or :func:`silenv.tracking.initialise.initialise`
    on the first frame, whose fitted shape the model then keeps); ``noise_seed`` (the segmentation noise's
    seed for this episode; default: drawn from the env's generator); ``speed``, ``init_noise`` and
    ``seed`` change those settings from this episode on (``config`` holds them): a new ``speed`` or
    ``seed`` (a new ``random`` motion) rebuilds the sequence's trajectory from its settings (not the
    renderers), so it needs a sequence the env built itself. Other keys raise ``OptionError``.

    **info**: ``error`` (the measure), ``pixel_error`` (XOR count), ``iou``, ``frame``, ``renders_used``,
    ``renders_left``, ``steps_in_frame``, ``pose`` (float64, exact) and, for synthetic sequences,
    ``true_pose`` and ``dof_error`` (absolute per DOF, rotations wrapped).

    **Settings** (``gymnasium.make`` kwargs): any field of :class:`~silenv.tracking.config.RunConfig` (``scene``,
    ``cameras``, ``resolution``, ``backend``, ``backend_options``, ``threads``, ``sequence``, ``frames``, ``fps``,
    ``speed``, ``noise``, ``world_shape``, ``model_shape``, ``renders_per_frame``, ``realtime_hz``,
    ``error``, ``init``, ``init_renders``, ``init_noise``, ``segmentation``, ``seed``; the optimiser fields
    are not used here, nor are ``motion_prior``, ``recovery`` and ``frame_differences`` unless an
    :class:`~silenv.learning.policies.OptimizerPolicy` drives the env; a ``learned:`` optimiser, which a
    :class:`~silenv.learning.proposal_tracking.ProposalPolicy` plays, takes none of them), on top of ``config``
    (a whole RunConfig) or of the env's defaults: 1 camera, the ``random`` sequence at its own length and
    the ``normalized`` error. The world that makes the targets and the model being fitted are two scenes
    built from those settings (:func:`~silenv.tracking.build.build_world`, :func:`~silenv.tracking.build.build_model`).
    ``sequence`` may also be a :class:`~silenv.input.sequences.TargetSequence` object; ``renderer`` gives the
    model's renderer (for a synthetic sequence given as an object, the model is by default a copy of its
    world's scene). Env-only settings: ``max_steps_per_frame`` (default 4 x renders_per_frame; in a frame
    given extra renders, by loss recovery, as many times more),
    ``render_mode`` and ``render_scale`` (magnification of the silhouettes).

    **Rendering**: the picture is the labelled side-by-side view (:class:`~silenv.output.visualize.ComparisonView`):
    per camera the input, the model's current pose and their overlay, with the frame, the renders used and
    the error on top. ``"rgb_array"``: :meth:`render` returns it. ``"human"``: every reset and step shows
    it in a window (pygame, ``pip install 'silenv[viewer]'``; a clear error where pygame or a display is
    missing), at the env's own pace. ``metadata["render_fps"]`` is the sequence's frame rate, which
    gymnasium's ``RecordVideo`` (moviepy, in the same extra) writes at; each step is one video frame.
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 25}

    def __init__(self, config: RunConfig | Mapping[str, Any] | None = None, *, renderer: Renderer | None = None,
                 max_steps_per_frame: int | None = None, render_mode: str | None = None, render_scale: int = 2,
                 clock: Callable[[], float] = time.perf_counter, sleep: Callable[[float], None] = time.sleep,
                 **settings: Any):
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise OptionError(f"render_mode must be None, 'human' or 'rgb_array', got {render_mode!r}")
        if render_mode == "human":

            check_viewer()  # before the work of building: say now what is missing
        if not is_whole(render_scale) or not 1 <= render_scale <= 16:
            raise OptionError(f"render_scale must be a whole number of pixels from 1 to 16, got {render_scale!r}")
        if renderer is not None and not isinstance(renderer, Renderer):
            raise OptionError(f"renderer must be a silenv Renderer (make_renderer), got {type(renderer).__name__}")
        sequence = settings.pop("sequence", None)
        if sequence is not None and not isinstance(sequence, TargetSequence):
            settings["sequence"] = sequence
        base = RunConfig(**ENV_DEFAULTS) if config is None else as_config(config)
        self.config = base.replace(**settings)
        self.world: Renderer | None  # the renderer that made the targets (None for real input)
        ignored = []
        if isinstance(sequence, TargetSequence):
            ignored += [k for k in _WORLD_SETTINGS if k in settings]
        if renderer is not None:
            ignored += [k for k in _MODEL_SETTINGS if k in settings]
        if ignored:
            raise OptionError(f"setting(s) {sorted(set(ignored))} would be ignored: the world comes with a sequence "
                              "object and the model with renderer=; set them on those instead")
        self._own_sequence = not isinstance(sequence, TargetSequence)  # built from self.config: can be rebuilt
        if isinstance(sequence, TargetSequence):
            self.sequence = sequence
            self.world = sequence.renderer if isinstance(sequence, SyntheticSequence) else None
            if renderer is None:
                if self.world is None:
                    raise OptionError("give the model's renderer= with a sequence that is not synthetic")
                model_scene = self.world.scene.copy()
                if self.config.model_shape:
                    model_scene.set_shape(self.config.model_shape)
                renderer = make_renderer(model_scene, self.config.backend, (self.world.width, self.world.height),
                                         **renderer_options(self.config, model_scene))
        else:
            self.world, self.sequence = build_world(self.config)
            if renderer is None:  # real input: seen through its own cameras
                renderer = build_model(self.config, input_rig(self.config, self.sequence))
        if self.sequence.target(0).shape != renderer.image_shape:
            raise InputError(f"the sequence's targets have shape {self.sequence.target(0).shape} but the model "
                             f"renders {renderer.image_shape} (cameras, H, W); give a renderer with the sequence's "
                             "cameras and resolution")
        self._ready = False  # an episode to step in: made by a successful reset()
        self.renderer = renderer
        self._model_shape = renderer.scene.shape.values  # what an initialisation fits from, every episode
        self.scene = self.renderer.scene
        self.render_mode = render_mode
        self.render_scale = int(render_scale)
        self._view: ComparisonView | None = None
        self._viewer: Any = None
        self.metadata = {**self.metadata, "render_fps": self.sequence.fps}
        self.init_noise = self.config.init_noise
        self.renders_per_frame = self.config.renders_per_frame
        if max_steps_per_frame is not None:
            whole(max_steps_per_frame, "max_steps_per_frame", 1)
        # a guard against episodes of endless revisits; under a wall clock time always moves the frames on
        default_steps = None if self.config.realtime_hz else 4 * self.renders_per_frame
        self.max_steps_per_frame = max_steps_per_frame or default_steps
        self.session = TrackingSession(self.sequence, self.renderer, self.renders_per_frame, self.config.error,
                                       self.config.realtime_hz, clock, sleep)
        # the optimiser settings are for an OptimizerPolicy (a proposal network's for a ProposalPolicy): refuse
        # names, presets, options or folders that do not exist now (its budget is checked when a policy is made:
        # an RL agent may work with fewer renders)
        if (plugin := plugin_of(self.config)) is not None:
            plugin.check(self.config.optimizer)
        else:
            optimizers.make(self.config.optimizer, self.config.preset, **self.config.optimizer_options).close()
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
        self._step_error: float | None = None
        self._target_image: tuple[np.ndarray | None, np.ndarray | None] = (None, None)

    # --- gymnasium API ------------------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        self._ready = False  # until this reset has made a whole new episode: a failed one is not stepped on
        super().reset(seed=seed)
        options = options or {}
        unknown = sorted(set(options) - {*_EPISODE_OPTIONS, *_SETTING_OPTIONS}, key=str)
        if unknown:
            raise OptionError(f"unknown reset option(s) {unknown}; the options are: "
                              f"{', '.join((*_EPISODE_OPTIONS, *_SETTING_OPTIONS))}")
        noise_seed = options.get("noise_seed")
        if noise_seed is not None and (not is_whole(noise_seed)):
            raise OptionError(f"reset option noise_seed must be a whole number, got {noise_seed!r}")
        given_start = self.scene.pose_space.validate(options["initial_pose"])[0][0] if "initial_pose" in options \
            else None
        self._change_settings({k: options[k] for k in _SETTING_OPTIONS if k in options})
        self.sequence.reseed(int(self.np_random.integers(2**31 - 1)) if noise_seed is None else int(noise_seed))
        if given_start is not None:
            start = given_start
        else:  # the run's own rule (an initialisation runs before the first frame, outside its budget)
            start = start_pose(self.config, self.renderer, self.sequence, self.np_random, self._model_shape)[0]
        self.session.start(start)
        self._ready = True
        self._steps_in_frame = 0
        self._step_error = None
        if self.render_mode == "human":
            self.render()
        return self._observation(), self._info()

    def step(self, action):
        if self.session.frame < 0:
            raise UsageError("call reset() before step()")
        if not self._ready:
            raise UsageError("the last reset() failed, so there is no episode to step in; call reset() again")
        if self.session.done:
            raise UsageError("the episode is over (truncated); call reset()")
        space = self.scene.pose_space
        if np.iscomplexobj(action):
            raise PoseError(f"an action is {space.n_dof} real DOF increments, got complex numbers")
        try:
            action = np.asarray(action, dtype=np.float64)
        except (TypeError, ValueError):
            raise PoseError(f"an action is {space.n_dof} DOF increments (numbers), got {action!r:.80}") from None
        if action.shape != (space.n_dof,):
            raise PoseError(f"action must be {space.n_dof} DOF increments, shape ({space.n_dof},); got {action.shape}")
        if not np.all(np.isfinite(action)):
            bad = space.names[int(np.argmin(np.isfinite(action)))]
            raise PoseError(f"action contains NaN or infinity at DOF {bad!r}")
        session = self.session
        waiting = not np.any(action)
        reward = 0.0
        self._step_error = None
        if not waiting:
            before = session.error
            self._step_error = session.move(space.clip(session.pose + action))
            reward = before - self._step_error
        self._steps_in_frame += 1
        truncated = False
        cap, budget = self.max_steps_per_frame, session.objective.frame_budget
        if cap is not None and budget is not None and budget > self.renders_per_frame:
            cap = cap * budget // self.renders_per_frame  # a frame given extra renders gets as many more steps
        steps_over = cap is not None and self._steps_in_frame >= cap
        if waiting or session.frame_over or steps_over:
            session.advance()
            truncated = session.done
            self._steps_in_frame = 0
        if self.render_mode == "human":
            self.render()
        return self._observation(), float(reward), False, truncated, self._info()

    def render(self) -> np.ndarray | None:
        """The labelled view (``rgb_array``), or show it in the window (``human``); None without a mode."""
        if self.render_mode is None:
            return None
        if self.session.frame < 0:
            raise UsageError("call reset() before render()")
        if self._view is None:
            n_cam, h, w = self.renderer.image_shape
            self._view = ComparisonView(self.renderer.rig.names, (h, w), self.render_scale)
        s, obj = self.session, self.session.objective
        caption = (f"frame {s.frame}   renders {obj.renders_used}/{self.renders_per_frame}   "
                   f"{obj.pixel_error(s.pose)} px differ   IoU {obj.iou(s.pose):.3f}")
        picture = self._view.draw(obj.target, obj.silhouettes(s.pose), caption)
        if self.render_mode == "rgb_array":
            return picture
        if self._viewer is None:

            self._viewer = Viewer(f"silenv: {self.scene.name} / {self.sequence.name}")
        self._viewer.show(picture)
        return None

    def close(self) -> None:
        if self._viewer is not None:
            self._viewer.close()
        self.renderer.close()

    # --- helpers ------------------------------------------------------------------------------------------
    def _change_settings(self, changes: dict[str, Any]) -> None:
        """Apply the reset options ``speed``, ``init_noise`` and ``seed`` (validated as run settings)."""
        if not changes:
            return
        config = self.config.replace(**changes)
        if config.speed != self.config.speed or config.seed != self.config.seed:
            if not self._own_sequence or self.world is None:
                raise OptionError("the reset options 'speed' and 'seed' rebuild the sequence from the env's settings; "
                                  "this env was given a sequence object: make a new sequence instead")
            # the sequence build_world made, at the new speed or seed, drawn by the same world renderer
            self.sequence = make_sequence(config.sequence, self.world, frames=config.frames, fps=config.motion_fps,
                                          speed=config.speed, noise=config.noise, seed=config.seed,
                                          start=config.start_s)
            self.session.sequence = self.sequence
        self.config = config
        self.init_noise = config.init_noise

    def _observation(self) -> dict[str, np.ndarray]:
        obj, s = self.session.objective, self.session
        if self._target_image[0] is not obj.target:  # the target changes once per frame
            self._target_image = (obj.target, obj.target.view(np.uint8) * np.uint8(255))
        return {
            "target": self._target_image[1].copy(),  # type: ignore[union-attr]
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
            "step_error": self._step_error,
        }
        truth = s.truth()
        if truth is not None:
            info["true_pose"] = truth
            info["dof_error"] = np.abs(self.scene.pose_space.difference(s.pose, truth))
        return info
