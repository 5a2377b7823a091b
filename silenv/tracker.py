"""The tracker: runs a sequence frame by frame with an optimiser, within the per-frame render budget.

Each frame the shared frame loop (:class:`~silenv.loop.FrameSearch`) starts from the pose carried out of
the previous frame; the tracker evaluates its asks until the frame's budget is spent (or the search has
nothing left to try, which ends the frame early), and records the best pose, its error and IoU, the
renders used and the time taken.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from tqdm.auto import tqdm

from optimizers import Optimizer
from silenv.exceptions import OptionError
from silenv.loop import FrameHook, FrameSearch
from silenv.measures import ErrorMeasure
from silenv.metrics import summarize
from silenv.rendering import Renderer
from silenv.scene import Scene
from silenv.sequences import TargetSequence
from silenv.session import FrameRecord, TrackingSession, initial_pose

__all__ = ["Tracker", "TrackingResult"]


@dataclass
class TrackingResult:
    """Frame records of one tracked sequence, and the settings that produced them."""

    scene: Scene
    sequence: TargetSequence
    records: list[FrameRecord]
    settings: dict[str, Any] = field(default_factory=dict)
    wall_seconds: float = 0.0

    @property
    def poses(self) -> np.ndarray:
        return np.stack([r.pose for r in self.records])

    @property
    def truths(self) -> np.ndarray | None:
        truths = [r.truth for r in self.records]
        if any(t is None for t in truths):
            return None
        return np.stack(truths)  # type: ignore[arg-type]

    @property
    def ious(self) -> np.ndarray:
        return np.array([r.iou for r in self.records])

    @property
    def errors(self) -> np.ndarray:
        return np.array([r.error for r in self.records])

    @property
    def renders(self) -> np.ndarray:
        return np.array([r.renders for r in self.records])

    def summary(self) -> dict[str, Any]:
        """Accuracy (see :func:`silenv.metrics.summarize`), budget and speed figures."""
        out = summarize(self.scene, self.poses, self.truths, self.ious)
        out.update(
            frames=len(self.records),
            renders_per_frame=self.settings.get("renders_per_frame", float("nan")),
            mean_renders_used=float(self.renders.mean()),
            frames_per_second=len(self.records) / self.wall_seconds if self.wall_seconds > 0 else float("nan"),
            wall_seconds=self.wall_seconds,
        )
        out.update({k: v for k, v in self.settings.items() if k not in out})
        return out


class Tracker:
    """Track sequences rendered like ``renderer``'s with an optimiser (a name or an Optimizer).

    The frame loop is a :class:`~silenv.loop.FrameSearch` (with any ``hooks`` between frames); the Tracker
    evaluates its asks batch by batch through a :class:`~silenv.session.TrackingSession`.
    """

    def __init__(self, renderer: Renderer, optimizer: str | Optimizer = "hierarchical-greedy",
                 renders_per_frame: int = 150, error: str | ErrorMeasure = "xor",
                 realtime_hz: float | None = None, seed: int = 0, preset: str | None = None,
                 hooks: Sequence[FrameHook] = (), clock: Callable[[], float] = time.perf_counter,
                 sleep: Callable[[float], None] = time.sleep, **options: Any):
        if isinstance(renders_per_frame, bool) or int(renders_per_frame) != renders_per_frame or renders_per_frame < 1:
            raise OptionError(f"renders_per_frame must be a whole number of at least 1, got {renders_per_frame!r}")
        self.renderer = renderer
        self.renders_per_frame = int(renders_per_frame)
        self.error = error
        self.realtime_hz = realtime_hz
        self.seed = seed
        self._clock, self._sleep = clock, sleep
        # refuses an optimiser, options or budget that cannot work, before any run
        self.search = FrameSearch(optimizer, renderer.scene.pose_space,
                                  TrackingSession.budget(self.renders_per_frame, realtime_hz), seed, hooks, preset,
                                  **options)

    @property
    def optimizer(self) -> Optimizer:
        return self.search.optimizer

    def run(self, sequence: TargetSequence, start: np.ndarray | None = None, init_noise: float = 0.0,
            progress: bool = False) -> TrackingResult:
        """Track every frame of ``sequence`` from ``start`` (default: see :func:`~silenv.session.initial_pose`)."""
        scene = self.renderer.scene
        if start is None:
            start = initial_pose(scene, sequence, np.random.default_rng(self.seed), init_noise)
        session = TrackingSession(sequence, self.renderer, self.renders_per_frame, self.error, self.realtime_hz,
                                  self._clock, self._sleep)
        search = self.search
        search.reset()  # a fresh search state (momentum history, hooks) per run
        bar = tqdm(total=sequence.n_frames, desc=f"tracking {sequence.name}", unit="frame", disable=not progress)
        t0 = time.perf_counter()
        session.start(start)
        try:
            while not session.done:
                search.run_frame(session)
                for record in session.advance():
                    search.end_frame(record)
                bar.update(len(session.records) - bar.n)
                bar.set_postfix(iou=f"{session.records[-1].iou:.3f}")
        finally:
            search.close()
            bar.close()
        settings = {
            "scene": scene.name, "sequence": sequence.name, "optimizer": self.optimizer.name,
            "optimizer_options": self.optimizer.options, "preset": self.optimizer.preset,
            "renders_per_frame": self.renders_per_frame, "realtime_hz": self.realtime_hz,
            "backend": self.renderer.name, "resolution": [self.renderer.width, self.renderer.height],
            "cameras": self.renderer.rig.names, "error": str(getattr(self.error, "name", self.error)),
            "seed": self.seed, "hooks": [type(h).__name__ for h in search.hooks],
        }
        return TrackingResult(scene, sequence, session.records, settings, time.perf_counter() - t0)
