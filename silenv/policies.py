"""Drive ``env.step`` with any optimiser: a policy whose actions are the increments to its candidates.

:class:`OptimizerPolicy` is the Gymnasium door onto the shared frame loop (:class:`~silenv.loop.FrameSearch`).
Each pose the search asks for becomes the action ``pose - current pose``; the error the env reports for
it is told back once a batch is complete. When the env shows a new frame (``info["frame"]`` changes) the
search is told about the frames just closed and begins the new one from the pose the env carried in,
exactly as the Tracker does; when it has nothing left to try the policy answers with the all-zero action,
which makes the env wait for the next frame. So the same search through ``env.step`` and through the
Tracker visits the same poses.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np

from optimizers import Optimizer
from silenv.loop import FrameHook, FrameSearch

__all__ = ["OptimizerPolicy"]


class OptimizerPolicy:
    """``policy(obs, info) -> action`` for a :class:`~silenv.env.SilhouetteTrackingEnv` (or its wrappers)."""

    def __init__(self, env: gym.Env, optimizer: str | Optimizer = "hierarchical-greedy", seed: int = 0,
                 preset: str | None = None, hooks: Sequence[FrameHook] = (), **options: Any):
        self.session = env.unwrapped.session  # type: ignore[attr-defined]
        self.search = FrameSearch.for_session(self.session, optimizer, seed, hooks, preset, **options)
        self._frame: int | None = None
        self._told = 0  # records of closed frames already given to the search
        self._batch: np.ndarray | None = None
        self._errors: list[float] = []

    @property
    def optimizer(self) -> Optimizer:
        return self.search.optimizer

    def __call__(self, obs: dict[str, np.ndarray], info: dict[str, Any]) -> np.ndarray:
        pose = info["pose"]
        if self._frame is None or info["frame"] != self._frame or info["steps_in_frame"] == 0:
            if info["frame"] == 0 and info["steps_in_frame"] == 0:  # a new episode: the same seed, as the Tracker
                self.search.reset()
                self._told = 0
            for record in self.session.records[self._told:]:
                self.search.end_frame(record)
            self._told = len(self.session.records)
            self._frame = info["frame"]
            self.search.begin_frame(info["frame"], pose, info["error"])
            self._batch, self._errors = None, []
        elif self._batch is not None:
            self._errors.append(info["error"])  # the error of the pose our last action reached
        while True:
            if self._batch is not None and len(self._errors) == len(self._batch):
                self.search.tell(self._batch, np.asarray(self._errors))
                self._batch, self._errors = None, []
            if self._batch is None:
                self._batch = self.search.ask()
                if self._batch is None:
                    return np.zeros_like(pose, dtype=np.float32)
            candidate = self._batch[len(self._errors)]
            if np.array_equal(candidate, pose):
                self._errors.append(info["error"])  # already where it wants to be: no step needed
                continue
            return candidate - pose
