"""The run description: every setting of a tracking run, checked when it is made, as plain data.

A :class:`RunConfig` holds every setting of a tracking run (scene, cameras, resolution, renderer backend
and its options, sequence, noise, the world's and the model's shapes, optimiser with preset and options,
budget, clock, start, seed). It is plain data: ``to_dict``/``from_dict`` round-trip through JSON, and a
run folder's ``summary.json`` stores it under ``"config"``, so ``silenv track --config runs/x/summary.json``
repeats the run. Unknown or ill-typed settings raise :class:`~silenv.core.exceptions.OptionError` naming
them. :mod:`silenv.tracking.build` makes the run. What each setting means is written once, in
:data:`silenv.output.glossary.CONFIG_FIELDS`.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, cast

import silenv.optimizers as optimizers
from silenv.core.checks import is_finite_number, is_flag, is_number, is_whole
from silenv.core.exceptions import InputError, OptionError, SceneError
from silenv.core.limits import (
    FPS_RANGE,
    MAX_INIT_RENDERS,
    MAX_RENDERS_PER_FRAME,
    REALTIME_HZ_RANGE,
    SHAPE_RANGE,
    SPEED_RANGE,
)
from silenv.core.plugins import load_plugin, plugin_kinds
from silenv.core.threads import check_threads
from silenv.core.version import __version__
from silenv.input.noise import make_noise
from silenv.input.real import real_input
from silenv.input.sequences import DEFAULT_FPS, recording
from silenv.model.scene import check_scene_name, load_scene
from silenv.rendering import Renderer, available_backends, parse_resolution
from silenv.tracking.frame_differences import FrameDifferences
from silenv.tracking.initialise import FirstGuess
from silenv.tracking.loop import ConstantVelocity, FrameHook
from silenv.tracking.measures import available_errors
from silenv.tracking.recovery import LossRecovery
from silenv.tracking.tracker import RunView, tracker_plugin_kinds

__all__ = ["RunConfig", "INIT_MODES", "GUESS_SETTINGS", "as_config", "guess_plugin", "learned_guess", "names_file",
           "absolute_path", "run_view"]

# how a run finds its start pose: the true first pose (synthetic input; else the default), the scene's
# default pose, or silenv.tracking.initialise from the first frame (pose and shape, or the pose only)
INIT_MODES = ("truth", "default", "auto", "auto-pose")
# entry point group of first-guess plug-ins, KIND = "module:Class": Class(renderer, argument) is a FirstGuess; an
# optional static check(argument) refuses a bad argument before any run, shipped() lists names it takes for folders,
# inputs(argument) the files it loads (a sweep runs a recorded run again when they change)
INIT_GUESSES = "silenv.init_guesses"
GUESS_SETTINGS = ("init_guess", "recovery_guess")  # the run settings that name one, KIND:FOLDER


_DEFAULT_FRAMES = 60  # RunConfig's frames: a synthetic motion's length


def names_file(setting: str, value: object) -> bool:
    """Whether the ``scene`` or ``cameras`` setting's ``value`` names a file rather than a built-in scene or camera
    names: one with a scene's or calibration's suffix, or a scene given by a path (a camera's name may hold a
    ``/``, as MuJoCo's attached models name theirs)."""
    return isinstance(value, str) and (value.endswith((".json", ".xml", ".yaml", ".yml"))
                                       or setting == "scene" and "/" in value)


def absolute_path(path: str | Path) -> str:
    """``path`` made absolute from the working folder, its folders' links followed (as the system follows them
    before a ``..``) but not a link in its last part: a link re-pointed (at a network trained again, say) is the
    same setting, and its files' contents are what changes (a sweep's ``inputs``)."""
    given = Path(path).absolute()
    return str(given.parent.resolve() / given.name) if given.name else str(given)


def _names_guess(setting: object) -> bool:
    """Whether ``setting`` is ``KIND:ARGUMENT`` with ``KIND`` an installed first-guess plug-in."""
    kind, named, argument = setting.partition(":") if isinstance(setting, str) else ("", "", "")
    return kind in plugin_kinds(INIT_GUESSES) and bool(named) and bool(argument)


def guess_plugin(setting: str | None) -> tuple[Any | None, str, str]:
    """The first-guess plug-in a ``KIND:ARGUMENT`` setting names (entry point ``KIND`` of :data:`INIT_GUESSES`,
    loaded; None where none is installed or the setting is None), its ``KIND`` and its ``ARGUMENT``."""
    kind, _, argument = (setting or "").partition(":")
    return (load_plugin(INIT_GUESSES, kind) if kind else None), kind, argument


def run_view(config: RunConfig) -> RunView | None:
    """The :class:`RunView` of a synthetic run, as its model will be built (the scene's cameras the ``cameras``
    setting selects, or those of a calibration file); None for real input, whose cameras may come with the input,
    and where the scene or its cameras do not load (the run then fails on its own, saying why)."""
    if real_input(config.sequence) is not None:
        return None
    try:
        scene = load_scene(config.scene, cameras=config.cameras)
        width, height = parse_resolution(config.resolution)
    except Exception:  # noqa: BLE001  any fault of the scene is the run's to report, not this early check's
        return None
    return RunView(scene.name, tuple(scene.cameras.names), f"{width}x{height}", tuple(scene.pose_space.names))


def learned_guess(setting: str, model: Renderer, name: str) -> FirstGuess:
    """The learned guess a ``KIND:ARGUMENT`` run setting ``name`` names (:func:`guess_plugin`), made with the
    model's renderer and the argument."""
    make, kind, argument = guess_plugin(setting)
    if make is None:
        raise OptionError(f"run setting {name!r}: no first-guess plug-in {kind!r} is installed")
    return cast("FirstGuess", make(model, argument))


@dataclass(frozen=True)
class RunConfig:
    """Every setting of a tracking run; the defaults are the main job's (``make demo``).

    What each setting means is written once, in :data:`silenv.output.glossary.CONFIG_FIELDS` (``silenv track
    --help`` and the README's tables show it). A field's ``choices`` metadata lists the values it takes.
    """

    scene: str = "hand"
    cameras: int | str | list[str] = 2
    resolution: str = "80x60"
    backend: str = field(default="auto", metadata={"choices": lambda: ["auto", *available_backends()]})
    backend_options: dict[str, Any] = field(default_factory=dict)
    threads: int | None = None
    sequence: str = "flexion"
    frames: int | None = _DEFAULT_FRAMES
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
    recovery_guess: str | None = None
    frame_differences: bool = False
    realtime_hz: float | None = None
    error: str = field(default="xor", metadata={"choices": available_errors})
    init: str = field(default="truth", metadata={"choices": lambda: INIT_MODES})
    init_renders: int = 6000
    init_guess: str | None = None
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
                if not is_finite_number(value) or not SHAPE_RANGE[0] <= value <= SHAPE_RANGE[1]:
                    raise OptionError(f"run setting {name!r}: shape parameter {key!r} must be a scale from "
                                      f"{SHAPE_RANGE[0]:g} to {SHAPE_RANGE[1]:g}, got {value!r}")
        for name in ("scene", "cameras"):  # a file given by a relative path: stored absolute, to repeat from anywhere
            value = getattr(self, name)
            if names_file(name, value):
                object.__setattr__(self, name, absolute_path(value))
        for name in ("optimizer", *GUESS_SETTINGS):
            value = getattr(self, name)
            kind, named, path = value.partition(":") if isinstance(value, str) else ("", "", "")
            if named and path.strip() and Path(path).exists():  # a plugin's folder (sb3:FOLDER), stored absolute too
                object.__setattr__(self, name, f"{kind}:{absolute_path(path)}")
        source = recording(self.sequence) or real_input(self.sequence)
        if source is not None and source[1].strip() and not (source[0] == "video" and source[1].isdigit()):
            object.__setattr__(self, "sequence", f"{source[0]}:{absolute_path(source[1])}")  # absolute, as above
        if self.segmentation and not (source is not None and source[0] == "video"):
            fail("segmentation", "empty unless the sequence is a video (video:FILE)")
        cameras = self.cameras
        if isinstance(cameras, (list, tuple)):
            if not cameras or not all(isinstance(c, str) for c in cameras):
                fail("cameras", "1, 2 or 3, a camera name, a list of names, 'mjcf' or a calibration file")
            object.__setattr__(self, "cameras", list(cameras))
        elif not (is_whole(cameras) or isinstance(cameras, str)):
            fail("cameras", "1, 2 or 3, a camera name, a list of names, 'mjcf' or a calibration file")
        width, height = parse_resolution(self.resolution)
        object.__setattr__(self, "resolution", f"{width}x{height}")
        check_threads(self.threads, "run setting 'threads'")
        if self.threads is not None and "threads" in self.backend_options:
            fail("threads", "left unset when backend_options gives threads as well (give one of the two)")
        for name in ("renders_per_frame", "seed", "init_renders"):
            value = getattr(self, name)
            if not is_whole(value):
                fail(name, "a whole number")
        for name in ("recovery", "frame_differences"):
            if not is_flag(getattr(self, name)):
                fail(name, "true or false")
        if self.init not in INIT_MODES:
            fail("init", f"one of {', '.join(INIT_MODES)}")
        if self.init in ("auto", "auto-pose") and self.init_noise:
            fail("init_noise", f"0 with init {self.init!r}, which finds the start pose itself (init_noise offsets "
                               "init truth or default)")
        for name in GUESS_SETTINGS:
            given = getattr(self, name)
            if given is not None and not _names_guess(given):
                listed = ", ".join(f"{k}:FOLDER" for k in plugin_kinds(INIT_GUESSES))
                fail(name, f"KIND:ARGUMENT of an installed first-guess plug-in ({listed}), or null")
        if self.init_guess is not None and self.init not in ("auto", "auto-pose"):
            fail("init_guess", "null unless init is auto or auto-pose (it is the initialisation's first guess)")
        if self.recovery_guess is not None and not self.recovery:
            fail("recovery_guess", "null unless recovery is true (it refines loss recovery's hypotheses)")
        if not 1 <= self.init_renders <= MAX_INIT_RENDERS:
            fail("init_renders", f"a whole number from 1 to {MAX_INIT_RENDERS:,}")
        if not 1 <= self.renders_per_frame <= MAX_RENDERS_PER_FRAME:
            fail("renders_per_frame", f"a whole number from 1 to {MAX_RENDERS_PER_FRAME:,} (renders per frame)")
        if self.seed < 0:
            fail("seed", "a whole number of at least 0")
        if isinstance(self.cameras, str) and not self.cameras.strip():
            fail("cameras", "1, 2 or 3, a camera name, a list of names, 'mjcf' or a calibration file, not empty")
        if self.frames is not None and (not is_whole(self.frames)
                                        or self.frames < 1):
            fail("frames", "a whole number of at least 1, or null for the motion's own length")
        at_least_zero = ("init_noise", "start_s")
        for name, optional in (("fps", True), ("speed", False), ("realtime_hz", True), ("init_noise", False),
                               ("start_s", False)):
            value = getattr(self, name)
            if value is None and optional:
                continue
            if not is_number(value) or not value == value \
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
        if prior is not None and (not is_number(prior)
                                  or not 0.0 <= prior <= 1.0):
            fail("motion_prior", "null or a damping from 0 to 1")
        if self.preset is not None and not isinstance(self.preset, str):
            fail("preset", "a preset name or null")
        if self.noise is not None and not isinstance(self.noise, (str, Mapping)):
            fail("noise", "a level name (none, low, medium, high), a JSON object of settings, or null")
        self._check_names()

    # settings of the run the optimiser's options must not repeat: they would reach the tracker twice
    _RUN_OWN = ("seed", "preset", "hooks", "renders_per_frame", "error", "realtime_hz", "clock", "sleep")

    def _check_names(self) -> None:
        """What only a registry, the scenes or the noise levels know, checked now rather than at build."""
        def fail(name: str, wanted: str) -> None:
            raise OptionError(f"run setting {name!r} must be {wanted}, got {getattr(self, name)!r}")

        for f in dataclasses.fields(self):
            choices = f.metadata.get("choices")
            if choices is not None and getattr(self, f.name) not in choices():
                fail(f.name, f"one of {', '.join(choices())}")
        if is_whole(self.cameras) and self.cameras < 1:
            fail("cameras", "at least 1 (a count of the scene's cameras), camera names or a calibration file")
        try:
            check_scene_name(self.scene)
        except SceneError as exc:
            raise OptionError(f"run setting 'scene': {exc}") from None
        try:
            make_noise(self.noise)
        except OptionError as exc:
            raise OptionError(f"run setting 'noise': {exc}") from None
        reused = sorted(set(self.optimizer_options) & set(self._RUN_OWN))
        if reused:
            raise OptionError(f"run setting 'optimizer_options' names {reused}, which are run settings of their own: "
                              "give them as such (seed=, preset=; --seed, --preset), not as optimiser options")
        kind, named, _ = self.optimizer.partition(":")
        if named and kind != "nevergrad" and kind not in tracker_plugin_kinds():
            fail("optimizer", f"an optimiser ({', '.join(optimizers.available())}), nevergrad:NAME or a tracker "
                              f"plug-in's KIND:ARGUMENT ({', '.join(f'{k}:' for k in tracker_plugin_kinds())})")
        if not named:
            try:
                optimizers.make(self.optimizer, self.preset, **self.optimizer_options)
            except OptionError as exc:
                raise OptionError(f"run setting 'optimizer': {exc}") from None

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
        return cls(**_whole_clip(settings, None, _DEFAULT_FRAMES))

    @classmethod
    def from_file(cls, path: str | Path) -> RunConfig:
        """Read a config from JSON: a run folder's ``summary.json`` (its ``"config"``) or a bare config."""
        path = Path(path)
        try:
            data = json.loads(path.read_bytes().decode("utf-8"))
        except OSError as exc:
            raise InputError(f"cannot read the run configuration {path}: {exc.strerror or exc}") from None
        except UnicodeDecodeError:
            raise InputError(f"{path} is not text (UTF-8): give a run's summary.json or a JSON run configuration") \
                from None
        except json.JSONDecodeError as exc:
            raise InputError(f"{path} is not valid JSON: {exc}") from None
        if isinstance(data, Mapping) and isinstance(data.get("config"), Mapping):
            written_by = data.get("silenv_version")
            data = data["config"]
            unknown = sorted(str(k) for k in set(data) - set(cls.fields()))
            if unknown:
                by = f" silenv {written_by}" if written_by else " another silenv"
                raise InputError(f"{path} was written by{by}, which has run setting(s) {unknown} that silenv "
                                 f"{__version__} does not know: repeat the run with that version, or remove them")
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
            guess = None if self.recovery_guess is None else learned_guess(self.recovery_guess, model, "recovery_guess")
            hooks.append(LossRecovery(model.scene, model.rig, extra_renders=self.renders_per_frame, guess=guess,
                                      draw=model.render))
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
        return dataclasses.replace(self, **_whole_clip(changes, self.sequence, self.frames))



def _whole_clip(settings: Mapping[str, Any], sequence: str | None, frames: int | None) -> dict[str, Any]:
    """``settings``, with ``frames`` null (the clip to its end) where they switch the sequence from a synthetic
    one (or from none: the defaults) to real input without saying how many frames while the frames are still
    the default's 60, a synthetic motion's length that would refuse a shorter clip. Settings that give
    ``frames``, a config that set other frames, and changes from one real input to another keep theirs."""
    out = dict(settings)
    given = out.get("sequence")
    if "frames" not in out and frames == _DEFAULT_FRAMES and isinstance(given, str) \
            and real_input(given) is not None and (sequence is None or real_input(sequence) is None):
        out["frames"] = None
    return out


def as_config(config: RunConfig | Mapping[str, Any] | None) -> RunConfig:
    """``config`` as a RunConfig: the defaults for None, a mapping read with :meth:`RunConfig.from_dict`."""
    if config is None:
        return RunConfig()
    if isinstance(config, RunConfig):
        return config
    if isinstance(config, Mapping):
        return RunConfig.from_dict(config)
    raise OptionError(f"a run configuration must be a RunConfig or a mapping of its settings, got "
                      f"{type(config).__name__}")
