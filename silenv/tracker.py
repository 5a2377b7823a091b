"""The tracker: runs a sequence frame by frame with an optimiser, within the per-frame render budget.

Each frame it starts the optimiser from the pose carried out of the previous frame, alternates ask and
evaluate until the frame's budget is spent (or the optimiser has nothing left to try, which ends the
frame early), and records the best pose, its error and IoU, the renders used and the time taken.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from tqdm.auto import tqdm

import optimizers
from optimizers import Optimizer
from silenv.errors import ErrorMeasure
from silenv.metrics import summarize
from silenv.rendering import Renderer
from silenv.scene import Scene
from silenv.sequences import Sequence
from silenv.session import FrameRecord, TrackingSession, problem_from_pose_space

__all__ = ["Tracker", "TrackingResult", "initial_pose"]


@dataclass
class TrackingResult:
    """Frame records of one tracked sequence, and the settings that produced them."""

    scene: Scene
    sequence: Sequence
    records: list[FrameRecord]
    settings: dict[str, Any] = field(default_factory=dict)
    wall_seconds: float = 0.0

    @property
    def poses(self) -> np.ndarray:
        return np.stack([r.pose for r in self.records])

    @property
    def truths(self) -> np.ndarray | None:
        if any(r.truth is None for r in self.records):
            return None
        return np.stack([r.truth for r in self.records])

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
            renders_per_frame=self.settings.get("renders_per_frame"),
            mean_renders_used=float(self.renders.mean()),
            frames_per_second=len(self.records) / self.wall_seconds if self.wall_seconds > 0 else float("nan"),
            wall_seconds=self.wall_seconds,
        )
        out.update({k: v for k, v in self.settings.items() if k not in out})
        return out


def initial_pose(scene: Scene, sequence: Sequence, rng: np.random.Generator, init_noise: float = 0.0) -> np.ndarray:
    """The true first pose if known, else the default; plus Gaussian noise of ``init_noise`` steps per DOF."""
    space = scene.pose_space
    start = sequence.truth(0) if sequence.has_ground_truth else space.default.copy()
    if init_noise < 0:
        raise ValueError(f"init_noise is a standard deviation in step units and must be >= 0, got {init_noise}")
    if init_noise:
        start = start + rng.normal(0.0, init_noise, space.n_dof) * space.steps
    return space.clip(start)


class Tracker:
    """Track sequences rendered like ``renderer``'s with an optimiser (a name or an Optimizer)."""

    def __init__(self, renderer: Renderer, optimizer: str | Optimizer = "hierarchical-greedy",
                 renders_per_frame: int = 150, error: str | ErrorMeasure = "xor",
                 realtime_hz: float | None = None, seed: int = 0, preset: str | None = None, **options: Any):
        self.renderer = renderer
        self.optimizer = optimizers.make(optimizer, preset, **options)
        self.renders_per_frame = int(renders_per_frame)
        self.error = error
        self.realtime_hz = realtime_hz
        self.seed = seed
        self.problem = problem_from_pose_space(renderer.scene.pose_space)
        self.budget = None if realtime_hz else self.renders_per_frame  # what the optimiser may plan with
        self.optimizer.setup(self.problem, self.budget)  # refuses a budget it cannot use, before any run

    def run(self, sequence: Sequence, start: np.ndarray | None = None, init_noise: float = 0.0,
            progress: bool = False) -> TrackingResult:
        """Track every frame of ``sequence`` from ``start`` (default: see :func:`initial_pose`)."""
        rng = np.random.default_rng(self.seed)
        scene = self.renderer.scene
        if start is None:
            start = initial_pose(scene, sequence, rng, init_noise)
        session = TrackingSession(sequence, self.renderer, self.renders_per_frame, self.error, self.realtime_hz)
        self.optimizer.setup(self.problem, self.budget)  # a fresh search state (momentum history) per run
        bar = tqdm(total=sequence.n_frames, desc=f"tracking {sequence.name}", unit="frame", disable=not progress)
        t0 = time.perf_counter()
        session.start(start)
        try:
            while True:
                self._optimise_frame(session, rng)
                more = session.advance()
                bar.update(len(session.records) - bar.n)
                bar.set_postfix(iou=f"{session.records[-1].iou:.3f}")
                if not more:
                    break
        finally:
            self.optimizer.close()
            bar.close()
        settings = {
            "scene": scene.name, "sequence": sequence.name, "optimizer": self.optimizer.name,
            "optimizer_options": self.optimizer.options, "preset": self.optimizer.preset,
            "renders_per_frame": self.renders_per_frame, "realtime_hz": self.realtime_hz,
            "backend": self.renderer.name, "resolution": [self.renderer.width, self.renderer.height],
            "cameras": self.renderer.rig.names, "error": str(getattr(self.error, "name", self.error)),
            "seed": self.seed,
        }
        return TrackingResult(scene, sequence, session.records, settings, time.perf_counter() - t0)

    def _optimise_frame(self, session: TrackingSession, rng: np.random.Generator) -> None:
        opt = self.optimizer
        opt.start(session.pose, session.error, rng)
        while not session.frame_over:
            X = opt.ask()
            if X is None:
                return  # converged: nothing new to try in this frame
            errors = session.evaluate_affordable(X)
            if errors.size == 0:
                return
            opt.tell(X[: errors.size], errors)
