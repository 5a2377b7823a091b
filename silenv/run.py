"""One run description and one build step, used by ``silenv track``, the Gymnasium env and sweeps.

A :class:`RunConfig` holds every setting of a tracking run (scene, cameras, resolution, renderer backend
and its options, sequence, noise, the world's and the model's shapes, optimiser with preset and options,
budget, clock, start, seed). It is plain data: ``to_dict``/``from_dict`` round-trip through JSON, and a
run folder's ``summary.json`` stores it under ``"config"``, so ``silenv track --config runs/x/summary.json``
repeats the run. Unknown or ill-typed settings raise :class:`~silenv.exceptions.OptionError` naming them.

:func:`build` makes a :class:`Run` from it. The world that makes the targets and the model being fitted
are two scenes, each with its own MuJoCo model: changing the model's shape (shape initialisation, model
mismatch studies) leaves the targets as they are, and the world's targets follow the world's own shape.
"""

from __future__ import annotations

import dataclasses
import json
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from silenv.cameras import CameraRig
from silenv.exceptions import CalibrationError, InputError, OptionError, SilenvWarning
from silenv.frame_differences import FrameDifferences
from silenv.glossary import config_doc
from silenv.initialise import Initialisation, initialise
from silenv.limits import FPS_RANGE, MAX_INIT_RENDERS, MAX_RENDERS_PER_FRAME, REALTIME_HZ_RANGE, SPEED_RANGE
from silenv.loop import ConstantVelocity, FrameHook
from silenv.measures import binary_silhouettes, iou
from silenv.policy_tracking import PREFIX as POLICY_PREFIX
from silenv.policy_tracking import PolicyTracker, is_policy, policy_folder
from silenv.real_input import (
    RealSequence,
    calibrated_rig,
    default_camera,
    open_real_input,
    real_input,
)
from silenv.recovery import LossRecovery
from silenv.rendering import Renderer, backend_takes, make_renderer, parse_resolution, resolve_backend
from silenv.scene import Scene, load_scene
from silenv.sequences import DEFAULT_FPS, TargetSequence, make_sequence, recording
from silenv.session import check_first_frame, initial_pose
from silenv.threads import check_threads
from silenv.tracker import Tracker, TrackingResult

__all__ = ["RunConfig", "Run", "build", "build_world", "build_model", "start_pose", "INIT_MODES", "renderer_options"]

# how a run finds its start pose: the true first pose (synthetic input; else the default), the scene's
# default pose, or silenv.initialise from the first frame (pose and shape, or the pose only)
INIT_MODES = ("truth", "default", "auto", "auto-pose")


@dataclass(frozen=True)
class RunConfig:
    """Every setting of a tracking run; the defaults are the main job's (``make demo``).

    The settings (from :data:`silenv.glossary.CONFIG_FIELDS`, the one description of them):

    """

    scene: str = "hand"
    cameras: int | str | list[str] = 2
    resolution: str = "80x60"
    backend: str = "auto"
    backend_options: dict[str, Any] = field(default_factory=dict)
    threads: int | None = None
    sequence: str = "flexion"
    frames: int | None = 60
    fps: float | None = None
    speed: float = 1.0
    start_s: float = 0.0
    noise: str | dict[str, float] | None = None
    world_shape: dict[str, float] = field(default_factory=dict)
    model_shape: dict[str, float] = field(default_factory=dict)
    optimizer: str = "hierarchical-greedy"
    preset: str | None = None
    optimizer_options: dict[str, Any] = field(default_factory=dict)
    renders_per_frame: int = 150
    motion_prior: float | None = None
    recovery: bool = False
    frame_differences: bool = False
    realtime_hz: float | None = None
    error: str = "xor"
    init: str = "truth"
    init_renders: int = 6000
    init_noise: float = 0.0
    segmentation: dict[str, Any] = field(default_factory=dict)
    seed: int = 0

    def __post_init__(self) -> None:
        def fail(name: str, wanted: str) -> None:
            raise OptionError(f"run setting {name!r} must be {wanted}, got {getattr(self, name)!r}")

        for name in ("scene", "backend", "sequence", "optimizer", "error"):
            if not isinstance(getattr(self, name), str) or not getattr(self, name):
                fail(name, "a non-empty string")
        for name in ("backend_options", "world_shape", "model_shape", "optimizer_options", "segmentation"):
            if not isinstance(getattr(self, name), Mapping) or not all(isinstance(k, str) for k in getattr(self, name)):
                fail(name, "a mapping (a JSON object) with names as keys")
            object.__setattr__(self, name, dict(getattr(self, name)))
        for name in ("world_shape", "model_shape"):
            for key, value in getattr(self, name).items():
                if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0 < value < float("inf"):
                    raise OptionError(f"run setting {name!r}: shape parameter {key!r} must be a positive scale, got "
                                      f"{value!r}")
        for name in ("scene", "cameras"):  # a file given by a relative path: stored absolute, to repeat from anywhere
            value = getattr(self, name)
            if isinstance(value, str) and ("/" in value or value.endswith((".json", ".xml", ".yaml", ".yml"))) \
                    and Path(value).is_file():
                object.__setattr__(self, name, str(Path(value).resolve()))
        policy = Path(policy_folder(self.optimizer)) if is_policy(self.optimizer) \
            and policy_folder(self.optimizer).strip() else None
        if policy is not None and policy.is_dir():  # a policy's folder, stored absolute like the files above
            object.__setattr__(self, "optimizer", f"{POLICY_PREFIX}{policy.resolve()}")
        source = recording(self.sequence) or real_input(self.sequence)
        if source is not None and source[1] and Path(source[1]).exists():  # stored absolute, like files above
            object.__setattr__(self, "sequence", f"{source[0]}:{Path(source[1]).resolve()}")
        if self.segmentation and not (source is not None and source[0] == "video"):
            fail("segmentation", "empty unless the sequence is a video (video:FILE)")
        cameras = self.cameras
        if isinstance(cameras, (list, tuple)):
            if not cameras or not all(isinstance(c, str) for c in cameras):
                fail("cameras", "1, 2 or 3, a camera name, a list of names, 'mjcf' or a calibration file")
            object.__setattr__(self, "cameras", list(cameras))
        elif isinstance(cameras, bool) or not isinstance(cameras, (int, str)):
            fail("cameras", "1, 2 or 3, a camera name, a list of names, 'mjcf' or a calibration file")
        width, height = parse_resolution(self.resolution)
        object.__setattr__(self, "resolution", f"{width}x{height}")
        check_threads(self.threads, "run setting 'threads'")
        if self.threads is not None and "threads" in self.backend_options:
            fail("threads", "left unset when backend_options gives threads as well (give one of the two)")
        for name in ("renders_per_frame", "seed", "init_renders"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int):
                fail(name, "a whole number")
        for name in ("recovery", "frame_differences"):
            if not isinstance(getattr(self, name), bool):
                fail(name, "true or false")
        if self.init not in INIT_MODES:
            fail("init", f"one of {', '.join(INIT_MODES)}")
        if self.init in ("auto", "auto-pose") and self.init_noise:
            fail("init_noise", f"0 with init {self.init!r}, which finds the start pose itself (init_noise offsets "
                               "init truth or default)")
        if not 1 <= self.init_renders <= MAX_INIT_RENDERS:
            fail("init_renders", f"a whole number from 1 to {MAX_INIT_RENDERS:,}")
        if not 1 <= self.renders_per_frame <= MAX_RENDERS_PER_FRAME:
            fail("renders_per_frame", f"a whole number from 1 to {MAX_RENDERS_PER_FRAME:,} (renders per frame)")
        if self.seed < 0:
            fail("seed", "a whole number of at least 0")
        if isinstance(self.cameras, str) and not self.cameras.strip():
            fail("cameras", "1, 2 or 3, a camera name, a list of names, 'mjcf' or a calibration file, not empty")
        if self.frames is not None and (isinstance(self.frames, bool) or not isinstance(self.frames, int)
                                        or self.frames < 1):
            fail("frames", "a whole number of at least 1, or null for the motion's own length")
        at_least_zero = ("init_noise", "start_s")
        for name, optional in (("fps", True), ("speed", False), ("realtime_hz", True), ("init_noise", False),
                               ("start_s", False)):
            value = getattr(self, name)
            if value is None and optional:
                continue
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not value == value \
                    or value in (float("inf"), float("-inf")):
                fail(name, "a finite number" + (" or null" if optional else ""))
            if (value <= 0 and name not in at_least_zero) or value < 0:
                fail(name, "at least 0" if name in at_least_zero else "above 0")
        low, high = REALTIME_HZ_RANGE
        if self.realtime_hz is not None and not low <= self.realtime_hz <= high:
            fail("realtime_hz", f"a number of frames per second from {low:g} to {high:g}, or null")
        for name, (low, high) in (("fps", FPS_RANGE), ("speed", SPEED_RANGE)):
            value = getattr(self, name)
            if value is not None and not low <= value <= high:
                fail(name, f"a number from {low:g} to {high:g}" + (" or null" if name == "fps" else ""))
        prior = self.motion_prior
        if prior is not None and (isinstance(prior, bool) or not isinstance(prior, (int, float))
                                  or not 0.0 <= prior <= 1.0):
            fail("motion_prior", "null or a damping from 0 to 1")
        if self.preset is not None and not isinstance(self.preset, str):
            fail("preset", "a preset name or null")
        if self.noise is not None and not isinstance(self.noise, (str, Mapping)):
            fail("noise", "a level name (none, low, medium, high), a JSON object of settings, or null")

    # --- as data -----------------------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """The settings as JSON-ready data."""
        return json.loads(json.dumps(dataclasses.asdict(self)))

    @classmethod
    def fields(cls) -> list[str]:
        return [f.name for f in dataclasses.fields(cls)]

    def __hash__(self) -> int:  # by value, as equality is (the dict fields make the default hash fail)
        return hash(json.dumps(self.to_dict(), sort_keys=True))

    @classmethod
    def from_dict(cls, settings: Mapping[str, Any]) -> RunConfig:
        """A config from data (unknown keys raise OptionError listing the known ones)."""
        if not isinstance(settings, Mapping):
            raise OptionError(f"run settings must be a mapping (a JSON object), got {type(settings).__name__}")
        unknown = sorted((str(k) for k in set(settings) - set(cls.fields())), key=str)
        if unknown:
            raise OptionError(f"unknown run setting(s) {unknown}; the settings are: {', '.join(cls.fields())}")
        return cls(**settings)

    @classmethod
    def from_file(cls, path: str | Path) -> RunConfig:
        """Read a config from JSON: a run folder's ``summary.json`` (its ``"config"``) or a bare config."""
        path = Path(path)
        try:
            data = json.loads(path.read_text())
        except OSError as exc:
            raise InputError(f"cannot read the run configuration {path}: {exc.strerror or exc}") from None
        except json.JSONDecodeError as exc:
            raise InputError(f"{path} is not valid JSON: {exc}") from None
        if isinstance(data, Mapping) and isinstance(data.get("config"), Mapping):
            data = data["config"]
        elif isinstance(data, Mapping) and "mean_iou" in data:
            raise InputError(f"{path} is a run summary without the run's settings (\"config\"): it was written before "
                             "silenv stored them, so the run cannot be repeated from it")
        if not isinstance(data, Mapping):
            raise InputError(f"{path} holds no run configuration (a JSON object, or a summary.json with 'config')")
        return cls.from_dict(data)

    @property
    def motion_fps(self) -> float:
        """The rate a synthetic motion (or a mask folder) is sampled at: ``fps``, or 25 Hz when it is null."""
        return DEFAULT_FPS if self.fps is None else float(self.fps)

    def hooks(self, model: Renderer) -> list[FrameHook]:
        """The between-frame hooks these settings ask for (motion prior, loss recovery, frame differences),
        for the model being fitted by ``model``."""
        hooks: list[FrameHook] = [] if self.motion_prior is None else [ConstantVelocity(self.motion_prior)]
        if self.recovery:
            hooks.append(LossRecovery(model.scene, model.rig, extra_renders=self.renders_per_frame))
        if self.frame_differences:
            hooks.append(FrameDifferences(model.scene, model.rig))
        return hooks

    @property
    def uses_hooks(self) -> bool:
        """Whether the settings ask for any between-frame hook."""
        return self.motion_prior is not None or self.recovery or self.frame_differences

    def replace(self, **changes: Any) -> RunConfig:
        """A copy with some settings changed (unknown ones raise OptionError)."""
        unknown = sorted(set(changes) - set(self.fields()))
        if unknown:
            raise OptionError(f"unknown run setting(s) {unknown}; the settings are: {', '.join(self.fields())}")
        return dataclasses.replace(self, **changes)


RunConfig.__doc__ = (RunConfig.__doc__ or "").rstrip() + "\n\n" + config_doc() + "\n"


def _as_config(config: RunConfig | Mapping[str, Any] | None) -> RunConfig:
    if config is None:
        return RunConfig()
    if isinstance(config, RunConfig):
        return config
    if isinstance(config, Mapping):
        return RunConfig.from_dict(config)
    raise OptionError(f"a run configuration must be a RunConfig or a mapping of its settings, got "
                      f"{type(config).__name__}")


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
    the ``cameras`` setting, else the default cameras (:func:`silenv.real_input.default_camera` on the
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
    (default: the scene's cameras the config selects)."""
    return _scene_renderer(config, config.model_shape, rig)


_POOR_START_IOU = 0.3  # a start pose overlapping the first frame less than this is warned about
_FULL_FRAME = 0.6  # an object filling more of a camera's first frame than this is warned about


def start_pose(config: RunConfig, model: Renderer, sequence: TargetSequence, rng: np.random.Generator,
               shape: Mapping[str, float] | None = None) -> tuple[np.ndarray, Initialisation | None]:
    """Where a run (``Run.track``) or an episode (``env.reset``) starts, as ``config.init`` says, and the
    initialisation when one ran.

    ``truth``: the true first pose where known, else the default pose; ``default``: the default pose; both
    plus Gaussian noise of ``init_noise`` steps per DOF drawn from ``rng``. ``auto``/``auto-pose``:
    :func:`silenv.initialise.initialise` on the first frame, from ``shape`` (default: the config's
    ``model_shape``), so every episode starts alike, leaving the fitted shape on the model's scene.

    The first frame is checked first (every camera must see the object: InputError, with what to check for
    the kind of input; an object filling more than 60 % of a camera is warned about), and a start that
    overlaps it poorly (IoU under 0.3) is warned about (:class:`~silenv.exceptions.SilenvWarning`), with the
    likely cause.
    """
    _check_first_frame(sequence, model)
    space = model.scene.pose_space
    fit = None
    if config.init in ("auto", "auto-pose"):
        given = config.model_shape if shape is None else shape
        model.scene.set_shape({name: given.get(name, 1.0) for name in model.scene.shape.names})
        fit = initialise(model, sequence.target(0), fit_shape=config.init == "auto", renders=config.init_renders,
                         seed=config.seed)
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
    tracker: Tracker | PolicyTracker

    def start_pose(self) -> tuple[np.ndarray, Initialisation | None]:
        """The start pose the config's ``init`` asks for (:func:`start_pose`, drawn from the run's seed), and
        the initialisation when it ran (which leaves the fitted shape on the model's scene)."""
        return start_pose(self.config, self.model, self.sequence, np.random.default_rng(self.config.seed))

    def track(self, progress: bool = False,
              start: tuple[np.ndarray, Initialisation | None] | None = None) -> TrackingResult:
        """Initialise as the config says (or take ``start``, what :meth:`start_pose` gave), then track the
        sequence; the result's settings hold the config, so ``summary.json`` can repeat it.

        Ctrl-C during the initialisation raises KeyboardInterrupt (nothing is tracked yet); during tracking
        it ends the run with the frames done (``result.interrupted``).
        """
        pose, fit = self.start_pose() if start is None else start
        result = self.tracker.run(self.sequence, start=pose, progress=progress)
        result.settings["config"] = self.config.to_dict()
        if fit is not None:
            result.settings.update(fit.summary())
        return result


def build(config: RunConfig | Mapping[str, Any] | None = None, hooks: Sequence[FrameHook] = (),
          **changes: Any) -> Run:
    """Make the run ``config`` describes (default: the main job's), with any settings ``changes``.

    ``hooks`` are added to those the settings ask for; they are not part of the config, so a run repeated
    from its ``summary.json`` runs without them.
    """
    config = _as_config(config).replace(**changes)
    if is_policy(config.optimizer) and (config.preset or config.optimizer_options or config.uses_hooks or hooks):
        raise OptionError("a trained policy (optimizer sb3:PATH) takes no preset, optimizer options, motion prior, "
                          "loss recovery, frame differences or hooks: it acts as it was trained")
    world, sequence = build_world(config)
    model = build_model(config, input_rig(config, sequence))
    tracker: Tracker | PolicyTracker
    if is_policy(config.optimizer):
        tracker = PolicyTracker(model, config.optimizer, renders_per_frame=config.renders_per_frame,
                                error=config.error, realtime_hz=config.realtime_hz, seed=config.seed)
    else:
        tracker = Tracker(model, config.optimizer, renders_per_frame=config.renders_per_frame, error=config.error,
                          realtime_hz=config.realtime_hz, seed=config.seed, preset=config.preset,
                          hooks=[*config.hooks(model), *hooks], **config.optimizer_options)
    return Run(config, model, world, sequence, tracker)
