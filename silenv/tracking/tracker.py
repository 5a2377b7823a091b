"""The tracker: runs a sequence frame by frame with an optimiser, within the per-frame render budget.

:class:`BaseTracker` is what every tracker shares: the run's renderer, budget, error measure, clock and
seed, and :meth:`~BaseTracker.run`, which shows the progress, turns Ctrl-C into an interrupted result with
the frames done, and records the settings. :class:`Tracker` is the search tracker: each frame the shared
frame loop (:class:`~silenv.tracking.loop.FrameSearch`) starts from the pose carried out of the previous
frame; the tracker evaluates its asks until the frame's budget is spent (or the search has nothing left
to try, which ends the frame early), and records the best pose, its error and IoU, the renders used and
the time taken. Trackers of other kinds (a trained policy playing the env's door,
:class:`silenv.learning.policy_tracking.PolicyTracker`) subclass the base.
"""

from __future__ import annotations

import time
from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar, Protocol, cast

import numpy as np
from tqdm.auto import tqdm

from silenv.core.checks import whole
from silenv.core.limits import MAX_RENDERS_PER_FRAME
from silenv.core.plugins import load_plugin, plugin_kinds
from silenv.core.version import __version__
from silenv.input.sequences import TargetSequence
from silenv.model.scene import Scene
from silenv.optimizers import Optimizer
from silenv.rendering import Renderer
from silenv.tracking.loop import FrameHook, FrameSearch
from silenv.tracking.measures import ErrorMeasure
from silenv.tracking.metrics import summarize
from silenv.tracking.session import FrameRecord, TrackingSession, initial_pose

__all__ = ["BaseTracker", "Tracker", "TrackingResult", "TrackerPlugin", "tracker_plugin", "TRACKER_PLUGINS",
           "tracker_plugin_kinds", "RunView"]


@dataclass
class TrackingResult:
    """Frame records of one tracked sequence, and the settings that produced them."""

    scene: Scene
    sequence: TargetSequence
    records: list[FrameRecord]
    settings: dict[str, Any] = field(default_factory=dict)
    wall_seconds: float = 0.0
    interrupted: bool = False  # stopped by Ctrl-C (or SIGTERM, turned into one) before the last frame

    @property
    def poses(self) -> np.ndarray:
        if not self.records:
            return np.zeros((0, self.scene.pose_space.n_dof))
        return np.stack([r.pose for r in self.records])

    @property
    def truths(self) -> np.ndarray | None:
        truths = [r.truth for r in self.records]
        if not truths or any(t is None for t in truths):
            return None
        return np.stack(truths)  # type: ignore[arg-type]

    @property
    def ious(self) -> np.ndarray:
        return np.array([r.iou for r in self.records])

    @property
    def camera_ious(self) -> dict[str, np.ndarray]:
        """IoU per frame of each camera, by camera name (empty when the records do not hold them)."""
        names = self.settings.get("cameras", [])
        ious = [r.camera_iou for r in self.records if r.camera_iou is not None]
        if not self.records or len(ious) < len(self.records):
            return {}
        per_frame = np.stack(ious)
        return {name: per_frame[:, i] for i, name in enumerate(names)}

    @property
    def errors(self) -> np.ndarray:
        return np.array([r.error for r in self.records])

    @property
    def renders(self) -> np.ndarray:
        return np.array([r.renders for r in self.records])

    def summary(self) -> dict[str, Any]:
        """Accuracy (see :func:`silenv.tracking.metrics.summarize`), budget and speed figures, then the settings.

        Every key is described in :data:`silenv.output.glossary.SUMMARY_KEYS`. ``interrupted`` says whether the
        run stopped early; ``frames`` counts the frames it recorded, ``frames_in_sequence`` those it was given.
        """
        out: dict[str, Any] = {"silenv_version": __version__, "interrupted": self.interrupted,
                               "frames": len(self.records), "frames_in_sequence": self.sequence.n_frames}
        if not self.records:
            out.update({k: v for k, v in self.settings.items() if k not in out})
            return out
        out.update(summarize(self.scene, self.poses, self.truths, self.ious, truth_scene=self.sequence.world_scene,
                             camera_ious=self.camera_ious))
        out.update(
            mean_pixel_error=float(np.mean([r.pixel_error for r in self.records])),
            frames_with_empty_target=int(sum(r.empty_cameras > 0 for r in self.records)),
            skipped_frames=int(sum(r.skipped for r in self.records)),
            **({"truth_clipped": clipped} if (clipped := getattr(self.sequence, "clipped", None)) else {}),
            renders_per_frame=self.settings.get("renders_per_frame", float("nan")),
            mean_renders_used=float(self.renders.mean()),
            frames_per_second=len(self.records) / self.wall_seconds if self.wall_seconds > 0 else float("nan"),
            wall_seconds=self.wall_seconds,
        )
        out.update({k: v for k, v in self.settings.items() if k not in out})
        return out


class BaseTracker(ABC):
    """Tracks sequences seen like ``renderer``'s within ``renders_per_frame`` (or on the wall clock at
    ``realtime_hz``), scored by ``error``, seeded by ``seed``; subclasses say how each frame is searched."""

    what: ClassVar[str] = "a tracker"  # how messages name this kind of tracker

    def __init__(self, renderer: Renderer, renders_per_frame: int = 150, error: str | ErrorMeasure = "xor",
                 realtime_hz: float | None = None, seed: int = 0):
        self.renderer = renderer
        self.renders_per_frame = whole(renders_per_frame, "renders_per_frame", 1, MAX_RENDERS_PER_FRAME)
        self.error = error
        self.realtime_hz = realtime_hz
        self.seed = seed

    @property
    @abstractmethod
    def name(self) -> str:
        """The optimiser's name as runs record it."""

    @abstractmethod
    def _track(self, sequence: TargetSequence, start: np.ndarray, closed: Callable[[FrameRecord], None]) -> None:
        """Track ``sequence`` from ``start``, calling ``closed`` with every frame record as its frame closes."""

    def _settings(self) -> dict[str, Any]:
        """What this kind of tracker adds to the run's settings (its optimiser's options, preset, hooks)."""
        return {"optimizer_options": {}, "preset": None, "hooks": []}

    def run(self, sequence: TargetSequence, start: np.ndarray | None = None, init_noise: float = 0.0,
            progress: bool = False, listeners: Sequence[Callable[[FrameRecord], None]] = ()) -> TrackingResult:
        """Track every frame of ``sequence`` from ``start`` (default: :func:`~silenv.tracking.session.initial_pose`).

        ``listeners`` are called with each frame's record as the frame closes (a live view, a log), inside the
        run's clock: their time counts in ``frames_per_second`` (and, in real-time mode, in each frame's slot).
        A ``KeyboardInterrupt`` (Ctrl-C) stops the run cleanly: the result holds the frames done so far and
        ``interrupted`` is True.
        """
        scene = self.renderer.scene
        if start is None:
            start = initial_pose(scene, sequence, np.random.default_rng(self.seed), init_noise)
        records: list[FrameRecord] = []
        bar = tqdm(total=sequence.n_frames, desc=f"tracking {sequence.name}", unit="frame", disable=not progress)

        def closed(record: FrameRecord) -> None:
            records.append(record)
            bar.update(1)
            bar.set_postfix(iou=f"{record.iou:.3f}")
            for listener in listeners:
                listener(record)

        self.renderer.warm_up()  # compilation, contexts, threads: before the clock, not in the first frame's time
        t0 = time.perf_counter()
        interrupted = False
        try:
            self._track(sequence, start, closed)
        except KeyboardInterrupt:  # keep the frames done; the frame in progress is dropped
            interrupted = True
        finally:
            bar.close()
        settings = {
            "scene": scene.name, "sequence": sequence.name, "optimizer": self.name,
            "renders_per_frame": self.renders_per_frame, "realtime_hz": self.realtime_hz,
            "backend": self.renderer.name, "threads": getattr(self.renderer, "threads", None),
            "resolution": [self.renderer.width, self.renderer.height],
            "cameras": self.renderer.rig.names, "error": str(getattr(self.error, "name", self.error)),
            "seed": self.seed, **self._settings(),
        }
        return TrackingResult(scene, sequence, records, settings, time.perf_counter() - t0, interrupted)


@dataclass(frozen=True)
class RunView:
    """How a run sees its object, where that is known before the run: what a network trained for other runs
    (``learned:``, ``sb3:``, a learned guess) must have been trained on to be used in it."""

    scene: str
    cameras: tuple[str, ...]
    resolution: str  # "WxH"
    dof_names: tuple[str, ...]

    @classmethod
    def of(cls, renderer: Renderer) -> RunView:
        """How ``renderer`` sees its scene (a run's model, a training's renderer)."""
        return cls(renderer.scene.name, tuple(renderer.rig.names), f"{renderer.width}x{renderer.height}",
                   tuple(renderer.scene.pose_space.names))

    def describe(self) -> dict[str, Any]:
        """As a trained network's description records it (lists, like its JSON)."""
        return {"scene": self.scene, "cameras": list(self.cameras), "resolution": self.resolution,
                "dof_names": list(self.dof_names)}


class TrackerPlugin(Protocol):
    """What a tracker plug-in (an entry point of :data:`TRACKER_PLUGINS`) provides: how its
    trackers are named in messages, how ``env.step`` plays one, and how one is made for a run (a BaseTracker
    subclass is one)."""

    what: str
    env_door: str  # how to play it through env.step, for messages: "play it with ...", "load it and ..."

    def __call__(self, renderer: Renderer, optimizer: str, *, renders_per_frame: int, error: str,
                 realtime_hz: float | None, seed: int) -> BaseTracker: ...

    @staticmethod
    def split(optimizer: str) -> tuple[str, str]:
        """The folder a ``KIND:...`` setting names and the rest of it after the folder (``""`` when none),
        so that sweeps can take the folder from the sweep file's and label runs by its name."""
        ...

    @staticmethod
    def check(optimizer: str, seen: RunView | None = None) -> None:
        """Refuse (InputError, OptionError) a setting whose folder holds nothing to load, or what was trained on
        another view than ``seen``'s (a sweep's runs; None: not known yet), before any run."""
        ...

    # optional: ``inputs(optimizer) -> list[Path]``, the files a run loads (a network's weights); a sweep runs a
    # recorded run again when their contents have changed (silenv.experiments.sweep.run_inputs)


class Tracker(BaseTracker):
    """Track sequences rendered like ``renderer``'s with an optimiser (a name or an Optimizer).

    The frame loop is a :class:`~silenv.tracking.loop.FrameSearch` (with any ``hooks`` between frames); the
    Tracker evaluates its asks batch by batch through a :class:`~silenv.tracking.session.TrackingSession`.
    ``clock`` and ``sleep`` are the wall clock of real-time mode (tests give a simulated one).
    """

    def __init__(self, renderer: Renderer, optimizer: str | Optimizer = "hierarchical-greedy",
                 renders_per_frame: int = 150, error: str | ErrorMeasure = "xor",
                 realtime_hz: float | None = None, seed: int = 0, preset: str | None = None,
                 hooks: Sequence[FrameHook] = (), clock: Callable[[], float] = time.perf_counter,
                 sleep: Callable[[float], None] = time.sleep, **options: Any):
        super().__init__(renderer, renders_per_frame, error, realtime_hz, seed)
        self._clock, self._sleep = clock, sleep
        # refuses an optimiser, options or budget that cannot work, before any run
        self.search = FrameSearch(optimizer, renderer.scene.pose_space,
                                  TrackingSession.budget(self.renders_per_frame, realtime_hz), seed, hooks,
                                  preset, **options)

    @property
    def optimizer(self) -> Optimizer:
        return self.search.optimizer

    @property
    def name(self) -> str:
        return self.optimizer.name

    def _settings(self) -> dict[str, Any]:
        out: dict[str, Any] = {"optimizer_options": self.optimizer.options, "preset": self.optimizer.preset_name,
                               "hooks": [type(h).__name__ for h in self.search.hooks]}
        for hook in self.search.hooks:
            out.update(hook.summary())
        return out

    def _track(self, sequence: TargetSequence, start: np.ndarray, closed: Callable[[FrameRecord], None]) -> None:
        session = TrackingSession(sequence, self.renderer, self.renders_per_frame, self.error, self.realtime_hz,
                                  self._clock, self._sleep)
        search = self.search
        search.reset()  # a fresh search state (momentum history, hooks) per run
        session.add_listener(search.end_frame)
        session.add_listener(closed)
        session.start(start)
        try:
            while not session.done:
                search.run_frame(session)
                session.advance()  # tells the search's hooks and the run about the frames it closed
        finally:
            search.close()


TRACKER_PLUGINS = "silenv.trackers"  # entry point group: KIND = "module:TrackerClass"


def tracker_plugin_kinds() -> list[str]:
    """The ``KIND`` of every tracker plug-in installed (``sb3``: a trained policy), without loading any."""
    return plugin_kinds(TRACKER_PLUGINS)


def tracker_plugin(optimizer: str) -> TrackerPlugin | None:
    """The tracker class a ``KIND:ARGUMENT`` optimiser name plugs in (entry point ``KIND`` of
    :data:`TRACKER_PLUGINS`), or None for a search optimiser."""
    kind, named, _ = optimizer.partition(":")
    return cast("TrackerPlugin | None", load_plugin(TRACKER_PLUGINS, kind)) if named else None
