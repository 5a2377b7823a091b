"""Drive ``env.step`` with any optimiser: a policy whose actions are the increments to its candidates.

:class:`OptimizerPolicy` turns ask/tell into actions. Each candidate the optimiser asks for becomes the
action ``candidate - current pose``; the error the env reports for it is told back once a batch is
complete. When the env shows a new frame (``info["frame"]`` changes) the optimiser is restarted from the
pose the env carried in, exactly as the Tracker does; when the optimiser has nothing left to try it
answers with the all-zero action, which makes the env wait for the next frame. So the same optimiser
through ``env.step`` and through the Tracker visits the same poses.
"""

from __future__ import annotations

from typing import Any

import numpy as np

import optimizers
from optimizers import Optimizer
from silenv.session import problem_from_pose_space

__all__ = ["OptimizerPolicy"]


class OptimizerPolicy:
    """``policy(obs, info) -> action`` for a :class:`~silenv.env.SilhouetteTrackingEnv` (or its wrappers)."""

    def __init__(self, env, optimizer: str | Optimizer = "hierarchical-greedy", seed: int = 0,
                 preset: str | None = None, **options: Any):
        base = env.unwrapped
        self.optimizer = optimizers.make(optimizer, preset, **options)
        budget = None if base.session.realtime_hz else base.renders_per_frame
        self.optimizer.setup(problem_from_pose_space(base.scene.pose_space), budget)
        self.seed = seed
        self._frame: int | None = None

    def __call__(self, obs: dict[str, np.ndarray], info: dict[str, Any]) -> np.ndarray:
        pose = info["pose"]
        if self._frame is None or info["frame"] != self._frame or info["steps_in_frame"] == 0:
            if self._frame is None or info["frame"] == 0:  # a new episode: the same seed, as the Tracker
                self._rng = np.random.default_rng(self.seed)
            self._frame = info["frame"]
            self.optimizer.start(pose, info["error"], self._rng)
            self._batch, self._errors = None, []
        elif self._batch is not None:
            self._errors.append(info["error"])  # the error of the candidate our last action reached
        while True:
            if self._batch is not None and len(self._errors) == len(self._batch):
                self.optimizer.tell(self._batch, np.asarray(self._errors))
                self._batch, self._errors = None, []
            if self._batch is None:
                self._batch = self.optimizer.ask()
                if self._batch is None:
                    return np.zeros_like(pose, dtype=np.float32)
            candidate = self._batch[len(self._errors)]
            if np.array_equal(candidate, pose):
                self._errors.append(info["error"])  # already where it wants to be: no step needed
                continue
            return candidate - pose
