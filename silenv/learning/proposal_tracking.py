"""A proposal network as an optimiser: ``--optimizer learned:FOLDER`` in ``silenv track``, sweeps and ``build``.

:class:`ProposalTracker` tracks with the network :func:`silenv.learning.proposal.train_proposal` saved in
``FOLDER``, through the same budget clock as the :class:`~silenv.tracking.tracker.Tracker` (a
:class:`~silenv.tracking.session.TrackingSession`), so its frame records and figures compare with the
searches'. Each frame:

1. iterative error feedback from the pose carried in: the network reads the frame's target and the model's
   silhouettes at the estimate, its correction is applied, and the new estimate is evaluated through the
   session (one render each; the pose carried in costs none), for the network's trained ``iterations``;
2. the best estimate becomes the search's start only if its error is below the carried pose's;
3. a search (:class:`~silenv.tracking.loop.FrameSearch`) spends the rest of the frame's renders from there.

A pose network (:mod:`silenv.learning.anchor`, ``silenv train --algo pose``; the shipped ``learned:body``) has no
rounds: it anchors each frame the session shows instead (:attr:`TrackingSession.anchors`, the network's guess from
the frame's target as an :class:`~silenv.tracking.objective.Anchor`), and the search ranks poses by their error
plus the anchor's cost (the anchor's weight is in pixels: runs whose error is ``iou`` or ``chamfer`` are refused).
Through ``env.step``, :class:`ProposalPolicy` sets the env's session to anchor each frame it shows while the policy
lives: make the policy before ``env.reset()``, or the frame already shown is not anchored (it warns).

The search is named after an ``@``: ``learned:FOLDER@hierarchical-greedy/paper`` (``OPTIMIZER`` or
``OPTIMIZER/PRESET``; default: the network's own, a pose network's ``hierarchical-greedy`` with its ``chains``
preset where it anchors no DOF of a leaf chain (``learned:body``), else its default preset, and a proposal
network's ``hierarchical-greedy/spend``). Like ``sb3:``, the plug-in takes no preset, options or hooks of the run.

:class:`ProposalPolicy` is its Gymnasium door: the same rounds and the same search played through
``env.step``, one pose per step, visiting the same poses with the same renders as the Tracker's door (a frame the rounds
spend in full is searched by neither).
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import silenv.optimizers as optimizers
from silenv.core.exceptions import OptionError, SilenvWarning
from silenv.input.sequences import TargetSequence
from silenv.learning.anchor import AnchorModel
from silenv.learning.network_folder import torch_threads
from silenv.learning.policies import OptimizerPolicy
from silenv.learning.proposal import (
    ProposalModel,
    check_proposal_fits,
    load_proposal,
    network_files,
    network_search,
    shipped_networks,
)
from silenv.rendering import Renderer
from silenv.tracking.loop import FrameSearch
from silenv.tracking.measures import ErrorMeasure, make_error
from silenv.tracking.objective import Objective
from silenv.tracking.session import FrameRecord, TrackingSession
from silenv.tracking.tracker import BaseTracker, RunView, tracker_plugin

__all__ = ["ProposalTracker", "ProposalPolicy", "PREFIX", "DEFAULT_SEARCH", "parse_learned"]

PREFIX = "learned:"
DEFAULT_SEARCH = ("hierarchical-greedy", "spend")


def _split(optimizer: str) -> tuple[str, str]:
    """The folder a ``learned:FOLDER[@...]`` setting names and the rest (``@...``, or ``""``): a folder that
    exists is taken whole, ``@`` and all; otherwise the text from the last ``@`` is the rest."""
    text = optimizer[len(PREFIX):] if optimizer.startswith(PREFIX) else optimizer
    folder, at, search = text.rpartition("@")
    if not at or Path(text).is_dir():
        return text, ""
    return folder, at + search


def parse_learned(optimizer: str) -> tuple[Path, str, str | None]:
    """The folder, the refining search and its preset a ``learned:FOLDER[@OPTIMIZER[/PRESET]]`` setting names.

    A folder that exists is taken whole, ``@`` and all; otherwise the text after the last ``@`` names the search.
    Without one, the search the network names (a pose network's, :func:`silenv.learning.anchor.default_search`), else
    :data:`DEFAULT_SEARCH`.
    """
    folder, search = _split(optimizer)
    if search == "@":
        raise OptionError(f"optimizer {optimizer!r}: after '@' give OPTIMIZER or OPTIMIZER/PRESET, e.g. "
                          "@hierarchical-greedy/paper, or leave out the '@' for the network's own search")
    search = search[1:]
    if not folder.strip():
        raise OptionError("optimizer 'learned:' names no network; give learned:FOLDER (a folder silenv train "
                          "--algo proposal or --algo pose wrote)")
    if not search:
        return Path(folder), *(network_search(folder) or DEFAULT_SEARCH)
    name, slash, preset = search.partition("/")
    if not name or (slash and not preset):
        raise OptionError(f"optimizer {optimizer!r}: after '@' give OPTIMIZER or OPTIMIZER/PRESET, e.g. "
                          "@hierarchical-greedy/paper")
    return Path(folder), name, preset or None


def next_estimate(proposal: ProposalModel, objective: Objective, pose: np.ndarray) -> np.ndarray:
    """One round of error feedback: ``pose`` (evaluated in ``objective``'s frame, so its silhouettes are drawn
    again, no render counted) moved by the network's correction, clipped into the bounds. Both doors' step, on
    one PyTorch thread (one image pair per call: more threads would only wait)."""
    with torch_threads(1):
        batch = pose[None]
        return proposal.apply(batch, proposal.predict(objective.target[None], objective.silhouettes(pose)[None],
                                                      batch))[0]


def check_anchor_measure(folder: Path, error: str | ErrorMeasure) -> None:
    """OptionError, before any run, where a run's error measure is not a count of pixels scaled (``xor``,
    ``normalized``): a pose network's anchor is weighted in pixels (:class:`~silenv.tracking.objective.Anchor`)."""
    measure = make_error(error)
    probe = measure.prepare(np.zeros((1, 2, 2), dtype=bool))
    if measure.per_pixel(probe) is None:
        raise OptionError(f"the pose network in {folder} anchors the search with a weight in pixels; this run's "
                          f"error is {measure.name!r}, not a count of them: track with error 'xor' or 'normalized', "
                          "or name a proposal network")


class ProposalTracker(BaseTracker):
    """Tracks sequences with a proposal network, then a search, within each frame's budget (see the module)."""

    what = "a proposal network"
    env_door = "play it with silenv.learning.proposal_tracking.ProposalPolicy(env)"
    split = staticmethod(_split)
    shipped = staticmethod(shipped_networks)  # names a setting may give instead of a folder

    @staticmethod
    def inputs(optimizer: str) -> list[Path]:
        """The network's files (:func:`~silenv.learning.proposal.network_files`): a sweep runs a recorded run
        again when they have changed."""
        return network_files(parse_learned(optimizer)[0])

    @staticmethod
    def check(optimizer: str, seen: RunView | None = None) -> None:
        """OptionError for a setting that names no network, or no search or a search that does not exist after
        ``@``, or a network trained on another view than ``seen``'s; InputError where the folder holds no network
        (``proposal.json``)."""
        folder, search, preset = parse_learned(optimizer)
        check_proposal_fits(folder, seen)
        optimizers.make(search, preset).close()

    def __init__(self, renderer: Renderer, optimizer: str, renders_per_frame: int = 150, error: str = "xor",
                 realtime_hz: float | None = None, seed: int = 0):
        super().__init__(renderer, renders_per_frame, error, realtime_hz, seed)
        self.optimizer = optimizer if optimizer.startswith(PREFIX) else PREFIX + optimizer
        self.path, search, preset = parse_learned(optimizer)
        self.proposal = load_proposal(self.path, renderer)
        if isinstance(self.proposal, AnchorModel):
            check_anchor_measure(self.path, error)
        self.iterations = self.proposal.iterations
        # refuses a search, preset or budget that cannot work, before any run
        self.search = FrameSearch(search, renderer.scene.pose_space,
                                  TrackingSession.budget(self.renders_per_frame, realtime_hz), seed, (), preset)

    @property
    def name(self) -> str:
        return self.optimizer

    def __repr__(self) -> str:
        return f"ProposalTracker({self.name!r}, {self.iterations} iterations, then {self.search.optimizer!r})"

    def _settings(self) -> dict[str, Any]:
        search = self.search.optimizer
        anchor = self.proposal.settings["anchor"] if isinstance(self.proposal, AnchorModel) else None
        return {"optimizer_options": search.options, "preset": search.preset_name, "hooks": [],
                "proposal_iterations": self.iterations, "refine_optimizer": search.name,
                **({"anchor_dofs": anchor["dofs"], "anchor_weight": anchor["weight"], "anchor_tail": anchor.get("tail")}
                   if anchor else {})}

    def propose(self, session: TrackingSession) -> None:
        """Iterative error feedback from the carried pose (until an estimate repeats itself); the best estimate
        becomes the session's pose if it beats the carried one."""
        if not isinstance(self.proposal, ProposalModel):
            return  # a pose network anchors the frame instead (the session's anchors)
        carried_error = session.error
        estimate, best, best_error = session.pose, session.pose, carried_error
        for _ in range(self.iterations):
            if session.frame_over:
                return
            moved = next_estimate(self.proposal, session.objective, estimate)
            if np.array_equal(moved, estimate):
                break
            estimate = moved
            errors = session.evaluate_affordable(estimate[None])
            if errors.size == 0:
                break
            if errors[0] < best_error:
                best, best_error = estimate, float(errors[0])
        if best_error < carried_error:
            session.move(best)  # evaluated already: costs no render

    def _track(self, sequence: TargetSequence, start: np.ndarray, closed: Callable[[FrameRecord], None]) -> None:
        session = TrackingSession(sequence, self.renderer, self.renders_per_frame, self.error, self.realtime_hz)
        if isinstance(self.proposal, AnchorModel):
            session.anchors = self.proposal.anchor
        search = self.search
        search.reset()
        session.add_listener(search.end_frame)
        session.add_listener(closed)
        try:
            session.start(start)
            while not session.done:
                self.propose(session)
                if not session.frame_over:  # (the rounds may spend a small budget: no search begins then)
                    search.run_frame(session)
                session.advance()
        finally:
            search.close()


@dataclass
class _Rounds:
    """A frame's rounds of error feedback through ``env.step``: the pose carried in, the best reached, rounds left."""

    carried: tuple[np.ndarray, float]
    best: tuple[np.ndarray, float]
    left: int


class ProposalPolicy(OptimizerPolicy):
    """``policy(obs, info) -> action`` playing ``learned:FOLDER[@OPTIMIZER[/PRESET]]`` through ``env.step`` for
    a :class:`~silenv.learning.env.SilhouetteTrackingEnv` (or its wrappers): in each frame the network's rounds
    of error feedback from the pose carried in, one step each, a step back to the carried pose if none beat it,
    then the search's asks as :class:`~silenv.learning.policies.OptimizerPolicy` plays them. A pose network plays
    no rounds: it anchors each frame the env shows while this policy lives (see the module), and the search's asks
    follow.

    ``optimizer`` defaults to the env's own ``optimizer`` setting; ``seed`` to its ``seed``. The network is
    refused, naming both, where it was trained on another scene, cameras, resolution or DOFs than the env's.
    """

    def __init__(self, env: gym.Env, optimizer: str | None = None, seed: int | None = None):
        base = env.unwrapped
        if not hasattr(base, "session") or not hasattr(base, "config"):
            raise OptionError(f"ProposalPolicy drives silenv's tracking env (SilhouetteTrackingEnv), not "
                              f"{type(base).__name__}")
        optimizer = base.config.optimizer if optimizer is None else optimizer
        if not isinstance(optimizer, str) or not optimizer.startswith(PREFIX):
            plugin = tracker_plugin(optimizer) if isinstance(optimizer, str) else None
            other = "a search: play it with OptimizerPolicy" if plugin is None else f"{plugin.what}: {plugin.env_door}"
            raise OptionError(f"ProposalPolicy plays a proposal network, learned:FOLDER[@OPTIMIZER[/PRESET]]; "
                              f"got optimizer {optimizer!r} ({other})")
        path, search, preset = parse_learned(optimizer)
        self.proposal: ProposalModel | AnchorModel = load_proposal(path, base.session.renderer)
        if isinstance(self.proposal, AnchorModel):  # refused before the search listens to the session
            check_anchor_measure(path, base.config.error)
        super().__init__(env, search, seed, preset, hooks=())
        if isinstance(self.proposal, AnchorModel):  # each frame the env shows from here on is anchored
            base.session.anchors = self.proposal.anchor
            if base.session.frame >= 0 and not base.session.done:
                warnings.warn(f"ProposalPolicy: frame {base.session.frame} is shown already and is not anchored by "
                              f"the pose network in {path}; make the policy before env.reset() to anchor every frame "
                              "(the Tracker door does)", SilenvWarning, stacklevel=2)
        self._rounds: _Rounds | None = None

    def __call__(self, obs: dict[str, np.ndarray], info: dict[str, Any]) -> np.ndarray:
        if self._rounds is not None and not self._frame_begins(info):
            pose, error = info["pose"], info["error"]  # where the last round's step went
            if error < self._rounds.best[1]:
                self._rounds.best = (pose.copy(), float(error))
            return self._round(info)
        self._rounds = None
        return super().__call__(obs, info)

    def _begin(self, obs: dict[str, np.ndarray], info: dict[str, Any]) -> np.ndarray:
        carried = (info["pose"].copy(), float(info["error"]))
        self._rounds = _Rounds(carried, carried, self.proposal.iterations)
        return self._round(info)

    def _round(self, info: dict[str, Any]) -> np.ndarray:
        """The step to the network's next estimate; after the last round, the search begins from the best."""
        rounds = self._rounds
        assert rounds is not None
        pose = info["pose"]
        if rounds.left > 0 and isinstance(self.proposal, ProposalModel):  # (a pose network has no rounds)
            rounds.left -= 1
            estimate = next_estimate(self.proposal, self.session.objective, pose)
            if not np.array_equal(estimate, pose):  # (the same estimate again: the rounds are over)
                return estimate - pose
        self._rounds = None
        start, error = rounds.best if rounds.best[1] < rounds.carried[1] else rounds.carried
        self._start_search(info["frame"], start, error)
        if np.array_equal(start, pose):
            return self._next(info)
        return start - pose  # back to a pose evaluated in this frame: no render
