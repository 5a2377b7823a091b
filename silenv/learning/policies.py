"""Drive ``env.step`` with any optimiser: a policy whose actions are the increments to its candidates.

:class:`OptimizerPolicy` is the Gymnasium door onto the shared frame loop (:class:`~silenv.tracking.loop.FrameSearch`).
Each pose the search asks for becomes the action ``pose - current pose``; the error the env reports for
it is told back once a batch is complete. When the env shows a new frame (``info["frame"]`` changes) the
batch in flight is told as far as it got (``info["step_error"]`` is the error of the pose the last step
reached, in the frame it was drawn in) and the search begins the new frame from the pose the env carried
in, exactly as the Tracker does; closed frames reach the search's hooks through the session, as they
close. When the search has nothing left to try the policy answers with the all-zero action, which makes
the env wait for the next frame. So the same search through ``env.step`` and through the Tracker visits
the same poses. By default the search is the one the env's run description names (its optimiser,
preset, options, seed and motion prior).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np

from silenv.core.exceptions import OptionError
from silenv.optimizers import Optimizer
from silenv.tracking.loop import FrameHook, FrameSearch
from silenv.tracking.tracker import tracker_plugin

__all__ = ["OptimizerPolicy"]


class OptimizerPolicy:
    """``policy(obs, info) -> action`` for a :class:`~silenv.learning.env.SilhouetteTrackingEnv` (or its wrappers)."""

    def __init__(self, env: gym.Env, optimizer: str | Optimizer | None = None, seed: int | None = None,
                 preset: str | None = None, hooks: Sequence[FrameHook] | None = None, **options: Any):
        base = env.unwrapped
        if not hasattr(base, "session") or not hasattr(base, "config"):
            raise OptionError(f"OptimizerPolicy drives silenv's tracking env (SilhouetteTrackingEnv), not "
                              f"{type(base).__name__}")
        self.session = base.session
        config = base.config
        if optimizer is None:  # the env's run description says which search, as for the Tracker door
            optimizer, preset = config.optimizer, preset if preset is not None else config.preset
            options = {**config.optimizer_options, **options}
        if isinstance(optimizer, str) and (plugin := tracker_plugin(optimizer)) is not None:
            raise OptionError(f"optimizer {optimizer!r} names {plugin.what}, not a search, and OptimizerPolicy plays "
                              f"searches: {plugin.env_door}")
        if hooks is None:
            hooks = config.hooks(self.session.renderer)
        self.search = FrameSearch.for_session(self.session, optimizer, config.seed if seed is None else seed, hooks,
                                              preset, **options)
        self.session.add_listener(self.search.end_frame)  # every closed frame, the last one too
        self.session.anchors = None  # a search ranks by the silhouettes alone (a ProposalPolicy may anchor them)
        self._frame: int | None = None
        self._batch: np.ndarray | None = None
        self._errors: list[float] = []
        self._reached: list[np.ndarray] = []  # the poses the batch's steps reached

    @property
    def optimizer(self) -> Optimizer:
        return self.search.optimizer

    def __call__(self, obs: dict[str, np.ndarray], info: dict[str, Any]) -> np.ndarray:
        if self._frame_begins(info):
            self._close_frame(info)
            self._frame = info["frame"]
            return self._begin(obs, info)
        if self._batch is not None:
            self._errors.append(info["error"])  # the error of the pose our last action reached
            self._reached.append(info["pose"])
        return self._next(info)

    def _frame_begins(self, info: dict[str, Any]) -> bool:
        """Whether ``info`` shows a frame this policy has not acted in yet (or a new episode)."""
        return self._frame is None or info["frame"] != self._frame or info["steps_in_frame"] == 0

    def _close_frame(self, info: dict[str, Any]) -> None:
        """The frame before is over: a new episode resets the search, else the batch in flight is told."""
        if info["frame"] == 0 and info["steps_in_frame"] == 0:  # a new episode: the same seed, as the Tracker
            self.search.reset()
        elif self._batch is not None:
            # the step that ended the frame evaluated one more asked pose (its error, in the frame it was
            # drawn in, is step_error): tell the batch as far as it got, as the Tracker door does
            if info.get("step_error") is not None and len(self._errors) < len(self._batch):
                self._errors.append(info["step_error"])
            self.search.tell(self._batch[: len(self._errors)], np.asarray(self._errors))
        self._batch, self._errors, self._reached = None, [], []

    def _begin(self, obs: dict[str, np.ndarray], info: dict[str, Any]) -> np.ndarray:
        """The first action in a new frame: the search begins from the pose carried in."""
        self._start_search(info["frame"], info["pose"], info["error"])
        return self._next(info)

    def _start_search(self, frame: int, pose: np.ndarray, error: float) -> None:
        self.session.grant(self.search.begin_frame(frame, pose, error, self.session.objective.target))
        self._batch, self._errors, self._reached = None, [], []

    def _next(self, info: dict[str, Any]) -> np.ndarray:
        """The step to the search's next pose (told its batch once complete), or the all-zero wait."""
        pose = info["pose"]
        while True:
            if self._batch is not None and len(self._errors) == len(self._batch):
                self._tell_batch()
            if self._batch is None:
                self._batch = self.search.ask()
                if self._batch is None:
                    return np.zeros_like(pose, dtype=np.float32)
            candidate = self._batch[len(self._errors)]
            if np.array_equal(candidate, pose):
                self._errors.append(info["error"])  # already where it wants to be: no step needed
                self._reached.append(pose)
                continue
            return candidate - pose

    def _tell_batch(self) -> None:
        """Tell the search its complete batch, with the poses' differing pixels by chain where it asks for them:
        the poses the steps reached, seen in this frame, so drawn again for the split at no render (the Tracker's
        door gives the same)."""
        assert self._batch is not None
        split = None
        if self.search.wants_chain_errors:
            split = self.session.evaluate_affordable_by_chain(np.array(self._reached))[1]
        self.search.tell(self._batch, np.asarray(self._errors), split)
        self._batch, self._errors, self._reached = None, [], []
