"""One build step, used by ``silenv track``, the Gymnasium env and sweeps: a run from its description.

:func:`build` makes a :class:`Run` from a :class:`~silenv.tracking.config.RunConfig`. The world that makes the
targets and the model being fitted are two scenes, each with its own MuJoCo model: changing the model's
shape (shape initialisation, model mismatch studies) leaves the targets as they are, and the world's
targets follow the world's own shape.

An optimiser name ``KIND:ARGUMENT`` whose kind is a tracker plug-in (the entry point group
``silenv.trackers``; silenv's own ``sb3`` plays a trained policy, :mod:`silenv.learning.policy_tracking`)
builds that tracker instead of a search: it takes the run's model, budget, error measure, clock and seed.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from silenv.core.exceptions import CalibrationError, OptionError, SilenvWarning
from silenv.input.real import RealSequence, calibrated_rig, default_camera, open_real_input, real_input
from silenv.input.sequences import TargetSequence, make_sequence
from silenv.model.cameras import CameraRig
from silenv.model.scene import Scene, load_scene
from silenv.model.view_bounds import widen_translations_to_view
from silenv.rendering import Renderer, backend_takes, make_renderer, parse_resolution, resolve_backend
from silenv.rendering.counts import binary_silhouettes, iou
from silenv.tracking.config import RunConfig, as_config, learned_guess
from silenv.tracking.initialise import FirstGuess, Initialisation, initialise
from silenv.tracking.loop import FrameHook
from silenv.tracking.session import FrameRecord, check_first_frame, initial_pose
from silenv.tracking.tracker import BaseTracker, Tracker, TrackerPlugin, TrackingResult, tracker_plugin

__all__ = ["Run", "build", "build_world", "build_model", "start_pose", "renderer_options", "input_rig"]



def renderer_options(config: RunConfig, scene: Scene) -> dict[str, Any]:
    """The options of the renderer of ``scene`` that ``config`` asks for: ``backend_options`` and ``threads``."""
    options = dict(config.backend_options)
    if config.threads is not None:
        backend = resolve_backend(scene, config.backend)
        if not backend_takes(backend, "threads"):
            raise OptionError(f"run setting 'threads' sets the renderer's threads, and backend {backend!r} has none "
                              "(it renders through OpenGL): leave threads unset, or use backend fast or raycast")
        options["threads"] = config.threads
    return options


def _scene_renderer(config: RunConfig, shape: Mapping[str, float], rig: CameraRig | None = None) -> Renderer:
    scene = load_scene(config.scene, cameras=config.cameras if rig is None else rig)  # its own MuJoCo model
    if shape:
        scene.set_shape(shape)
    return make_renderer(scene, config.backend, config.resolution, **renderer_options(config, scene))


def build_world(config: RunConfig) -> tuple[Renderer | None, TargetSequence]:
    """The world that makes the targets: its own scene (with ``world_shape``) and renderer, and the sequence.

    Real input (``masks:DIR``, ``video:FILE``) is its own world: the renderer is then None.
    """
    source = real_input(config.sequence)
    if source is not None:
        ignored = {"world_shape": bool(config.world_shape), "noise": config.noise not in (None, "none", {}),
                   "speed": config.speed != 1.0}
        for name, given in ignored.items():
            if given:
                raise OptionError(f"run setting {name!r} shapes synthetic input; real input (masks:, video:) is "
                                  f"what was filmed: leave it unset (got {getattr(config, name)!r})")
        width, height = parse_resolution(config.resolution)
        return None, open_real_input(*source, width, height, config.frames, config.start_s, config.fps,
                                     config.segmentation)
    renderer = _scene_renderer(config, config.world_shape)
    sequence = make_sequence(config.sequence, renderer, frames=config.frames, fps=config.motion_fps, speed=config.speed,
                             noise=config.noise, seed=config.seed, start=config.start_s)
    return renderer, sequence


def input_rig(config: RunConfig, sequence: TargetSequence) -> CameraRig | None:
    """The cameras real input is seen through: its own calibration files, else a calibration file given as
    the ``cameras`` setting, else the default cameras (:func:`silenv.input.real.default_camera` on the
    scene's selected cameras, in order). None for synthetic input, whose cameras are the scene's."""
    if not isinstance(sequence, RealSequence):
        return None
    if sequence.rig is not None:
        if isinstance(config.cameras, str) and Path(config.cameras).is_file():
            raise CalibrationError(f"the input's folders hold their own calibration files, and run setting "
                                   f"'cameras' names another ({config.cameras}): give one of the two")
        return sequence.rig
    if isinstance(config.cameras, str) and Path(config.cameras).is_file():
        return calibrated_rig(CameraRig.load(config.cameras), sequence)
    placement = load_scene(config.scene, cameras=config.cameras).cameras
    n_cameras, height, width = sequence.image_shape
    if len(placement) < n_cameras:
        raise CalibrationError(f"the input has {n_cameras} uncalibrated cameras but run setting 'cameras' selects "
                               f"{len(placement)} of scene {config.scene!r} to place them; "
                               + (f"select {n_cameras} or " if n_cameras <= 3 else "")
                               + "calibrate the input (a calibration file per camera folder)")
    return CameraRig([default_camera(placement[i], sequence.source_sizes[i], width, height, sequence.camera_names[i])
                      for i in range(n_cameras)])


def build_model(config: RunConfig, rig: CameraRig | None = None) -> Renderer:
    """The model being fitted: its own scene (with ``model_shape``) and renderer, seen through ``rig``
    (default: the scene's cameras the config selects).

    For real input (``masks:``, ``video:``) its translation bounds are widened to what the cameras see
    (:func:`silenv.model.view_bounds.widen_translations_to_view`): a filmed object may cross the whole
    image, where the scene's bounds describe its synthetic motions.
    """
    renderer = _scene_renderer(config, config.model_shape, rig)
    if real_input(config.sequence) is not None:
        widen_translations_to_view(renderer.scene.pose_space, renderer.rig)
    return renderer


_POOR_START_IOU = 0.3  # a start pose overlapping the first frame less than this is warned about
_FULL_FRAME = 0.6  # an object filling more of a camera's first frame than this is warned about


def start_pose(config: RunConfig, model: Renderer, sequence: TargetSequence, rng: np.random.Generator,
               shape: Mapping[str, float] | None = None) -> tuple[np.ndarray, Initialisation | None]:
    """Where a run (``Run.track``) or an episode (``env.reset``) starts, as ``config.init`` says, and the
    initialisation when one ran.

    ``truth``: the true first pose where known, else the default pose; ``default``: the default pose; both
    plus Gaussian noise of ``init_noise`` steps per DOF drawn from ``rng``. ``auto``/``auto-pose``:
    :func:`silenv.tracking.initialise.initialise` on the first frame, from ``shape`` (default: the config's
    ``model_shape``), so every episode starts alike, leaving the fitted shape on the model's scene.

    The first frame is checked first (every camera must see the object: InputError, with what to check for
    the kind of input; an object filling more than 60 % of a camera is warned about), and a start that
    overlaps it poorly (IoU under 0.3) is warned about (:class:`~silenv.core.exceptions.SilenvWarning`), with the
    likely cause.
    """
    _check_first_frame(sequence, model)
    space = model.scene.pose_space
    fit = None
    if config.init in ("auto", "auto-pose"):
        given = config.model_shape if shape is None else shape
        model.scene.set_shape({name: given.get(name, 1.0) for name in model.scene.shape.names})
        fit = initialise(model, sequence.target(0), fit_shape=config.init == "auto", renders=config.init_renders,
                         seed=config.seed, first_guess=first_guess(config, model))
        pose, overlap = fit.pose, fit.iou
    else:
        if config.init == "default":
            pose = space.clip(space.default + rng.normal(0.0, config.init_noise, space.n_dof) * space.steps)
        else:
            pose = initial_pose(model.scene, sequence, rng, config.init_noise)
        overlap = float(iou(model.render(pose)[None], sequence.target(0))[0])
    if overlap < _POOR_START_IOU:
        if fit is not None:
            cause = ("the initialisation found no good fit: check the calibration (in metres, of these images), "
                     "that the object is whole in view and well segmented, and that the scene is the object's")
        elif sequence.has_ground_truth:
            cause = "the start is far from the first frame (init_noise, or the scene's placement)"
        else:
            cause = "real input needs the model placed on it: add init auto (silenv track --init auto)"
        warnings.warn(f"the start pose overlaps the first frame at IoU {overlap:.2f}: {cause}", SilenvWarning,
                      stacklevel=2)
    return pose, fit


def first_guess(config: RunConfig, model: Renderer) -> FirstGuess | None:
    """The initialisation's learned first guess ``config.init_guess`` names (:func:`learned_guess`), or None
    without one."""
    return None if config.init_guess is None else learned_guess(config.init_guess, model, "init_guess")


def _check_first_frame(sequence: TargetSequence, model: Renderer) -> None:
    target = binary_silhouettes(sequence.target(0))
    for name, share in zip(model.rig.names, target.mean(axis=(1, 2)), strict=True):
        if share > _FULL_FRAME:
            warnings.warn(f"the object fills {share:.0%} of camera {name!r}'s first frame: are the masks inverted "
                          "(the object must be white on black) or the object too close?", SilenvWarning, stacklevel=3)
    check_first_frame(sequence, target, model.rig.names)  # as the session will, before anything is written


@dataclass
class Run:
    """A built run: the model's renderer, the world's renderer and sequence, and the tracker."""

    config: RunConfig
    model: Renderer
    world: Renderer | None  # None for real input
    sequence: TargetSequence
    tracker: BaseTracker

    def start_pose(self) -> tuple[np.ndarray, Initialisation | None]:
        """The start pose the config's ``init`` asks for (:func:`start_pose`, drawn from the run's seed), and
        the initialisation when it ran (which leaves the fitted shape on the model's scene)."""
        return start_pose(self.config, self.model, self.sequence, np.random.default_rng(self.config.seed))

    def track(self, progress: bool = False, start: tuple[np.ndarray, Initialisation | None] | None = None,
              listeners: Sequence[Callable[[FrameRecord], None]] = ()) -> TrackingResult:
        """Initialise as the config says (or take ``start``, what :meth:`start_pose` gave), then track the
        sequence, calling ``listeners`` with each frame's record as it closes (see :meth:`BaseTracker.run`);
        the result's settings hold the config, so ``summary.json`` can repeat it.

        Ctrl-C during the initialisation raises KeyboardInterrupt (nothing is tracked yet); during tracking
        it ends the run with the frames done (``result.interrupted``).
        """
        pose, fit = self.start_pose() if start is None else start
        result = self.tracker.run(self.sequence, start=pose, progress=progress, listeners=listeners)
        result.settings["config"] = self.config.to_dict()
        if fit is not None:
            result.settings.update(fit.summary())
        return result


def plugin_of(config: RunConfig, hooks: Sequence[FrameHook] = ()) -> TrackerPlugin | None:
    """The tracker plug-in ``config.optimizer`` names (None for a search), refusing (OptionError) a preset,
    optimizer options, motion prior, loss recovery, frame differences or ``hooks`` beside it: a plug-in acts as
    it was trained, through either door."""
    plugin = tracker_plugin(config.optimizer)
    if plugin is not None and (config.preset or config.optimizer_options or config.uses_hooks or hooks):
        raise OptionError(f"{plugin.what} (optimizer {config.optimizer.partition(':')[0]}:PATH) takes no preset, "
                          "optimizer options, motion prior, loss recovery, frame differences or hooks: it acts as it "
                          "was trained")
    return plugin


def build(config: RunConfig | Mapping[str, Any] | None = None, hooks: Sequence[FrameHook] = (),
          **changes: Any) -> Run:
    """Make the run ``config`` describes (default: the main job's), with any settings ``changes``.

    ``hooks`` are added to those the settings ask for; they are not part of the config, so a run repeated
    from its ``summary.json`` runs without them.
    """
    config = as_config(config).replace(**changes)
    plugin = plugin_of(config, hooks)
    world, sequence = build_world(config)
    model = build_model(config, input_rig(config, sequence))
    tracker: BaseTracker
    if plugin is not None:
        tracker = plugin(model, config.optimizer, renders_per_frame=config.renders_per_frame, error=config.error,
                         realtime_hz=config.realtime_hz, seed=config.seed)
    else:
        tracker = Tracker(model, config.optimizer, renders_per_frame=config.renders_per_frame, error=config.error,
                          realtime_hz=config.realtime_hz, seed=config.seed, preset=config.preset,
                          hooks=[*config.hooks(model), *hooks], **config.optimizer_options)
    return Run(config, model, world, sequence, tracker)
