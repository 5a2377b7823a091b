"""The frame loop both doors share: what to evaluate in each frame, and what happens between frames.

A :class:`FrameSearch` holds one optimiser and the hooks of a run, and speaks ask/tell at the level of a
video frame. Each frame:

1. ``begin_frame(frame, pose, error, target)``: the pose the session carried in (the best of the previous
   frame), its error and the frame's input silhouettes. Every hook sees the input, may propose poses for
   this frame (a motion prediction, re-initialisation hypotheses), those are asked for first, as one batch,
   and may ask for extra renders in this frame (loss recovery), which the session grants. Once that batch
   is told, each hook that proposed hears the errors of its own poses and may propose another round
   (``refine``: a learned correction of its best hypotheses), asked for in turn, until none has more.
2. The optimiser starts from the best pose known so far in the frame and is asked until it has nothing
   left to try or the frame ends. DOFs a hook froze for the frame (never in a frame given extra renders)
   are held at that start pose in every pose evaluated: the optimiser is told, for each pose it asked,
   the error of that pose with the frozen DOFs held, so a greedy probe of a frozen DOF revisits the start
   pose and costs no render. A population optimiser's own notion of its best (which may carry frozen
   values never evaluated) does not matter: the session keeps the best pose evaluated.
3. ``end_frame(record)`` when the session closes the frame: hooks see what it gave (to detect loss).

The :class:`~silenv.tracking.tracker.Tracker` drives it by evaluating each batch through the session; the
Gymnasium door drives it through ``env.step``, one pose per step (:class:`~silenv.learning.policies.OptimizerPolicy`).
Both see the same asks in the same order, so they visit the same poses by construction.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

import silenv.optimizers as optimizers
from silenv.core.exceptions import OptionError, UsageError
from silenv.model.pose_space import PoseSpace
from silenv.optimizers import Optimizer, Problem
from silenv.tracking.session import FrameRecord, TrackingSession

__all__ = ["FrameSearch", "FrameHook", "ConstantVelocity", "problem_from_pose_space"]


def problem_from_pose_space(space: PoseSpace) -> Problem:
    """The optimiser's view of a pose space: bounds, steps, levels and chains, no meaning attached."""
    return Problem(space.lower, space.upper, space.steps, tuple(space.levels), tuple(space.names),
                   tuple(space.chains), tuple(space.chain_parent.tolist()))


class FrameHook:
    """What happens between frames; every method is optional. Hooks see poses and the input; every pose they
    propose is evaluated (and its render counted) by the loop.

    ``reset`` starts a run (or an episode) with its problem and random generator; ``observe`` sees a frame's
    input silhouettes; ``propose`` returns poses ``(k, n_dof)`` worth evaluating at the start of a frame, or
    None; ``refine`` returns the next round given the errors of the last; ``extra_renders`` asks for renders
    beyond the frame's budget; ``frozen`` names DOFs not worth searching in the frame; ``frame_done`` sees
    each closed frame; ``summary`` reports the run's figures.
    """

    def reset(self, problem: Problem, rng: np.random.Generator) -> None:
        """A new run or episode begins."""

    def observe(self, frame: int, target: np.ndarray) -> None:
        """The input silhouettes ``(n_cameras, H, W)`` of ``frame``, shown before :meth:`propose`."""

    def extra_renders(self, frame: int) -> int:
        """Renders to add to ``frame``'s budget (asked after :meth:`propose`; ignored under a wall clock)."""
        return 0

    def frozen(self, frame: int) -> np.ndarray | None:
        """DOFs (a bool mask) to hold at the optimiser's start pose in ``frame`` (asked after :meth:`propose`)."""
        return None

    def propose(self, frame: int, pose: np.ndarray, error: float) -> np.ndarray | None:
        """Poses to try at the start of ``frame``, before the optimiser, given the pose carried in."""
        return None

    def refine(self, frame: int, poses: np.ndarray, errors: np.ndarray) -> np.ndarray | None:
        """Another round of poses to try in ``frame``, given the errors of the round this hook proposed last
        (``poses`` as the loop evaluated them, clipped into the bounds); None ends its rounds in the frame. Not
        asked when the frame's budget ran out before that round was all evaluated; asked when its last pose
        took the frame's last render, and then what it proposes is never evaluated."""
        return None

    def frame_done(self, record: FrameRecord) -> None:
        """A frame was closed with this record."""

    def summary(self) -> dict[str, Any]:
        """Figures of the run so far for the run summary (keys documented in :mod:`silenv.output.glossary`)."""
        return {}


class ConstantVelocity(FrameHook):
    """A motion prior: propose the last estimate moved on by ``damping`` times the last frame's motion.

    ``damping`` 1 extrapolates the motion fully, 0 proposes nothing new. Proposals are clipped into the
    bounds by the search.
    """

    def __init__(self, damping: float = 0.7):
        if not (isinstance(damping, (int, float)) and 0.0 <= damping <= 1.0):
            raise OptionError(f"damping must be a number in [0, 1], got {damping!r}")
        self.damping = float(damping)
        self._estimates: list[np.ndarray] = []

    def reset(self, problem: Problem, rng: np.random.Generator) -> None:
        self._estimates = []

    def propose(self, frame: int, pose: np.ndarray, error: float) -> np.ndarray | None:
        if len(self._estimates) < 2 or not self.damping:
            return None
        velocity = self._estimates[-1] - self._estimates[-2]
        return (pose + self.damping * velocity)[None]

    def frame_done(self, record: FrameRecord) -> None:
        self._estimates = [*self._estimates[-1:], record.pose]


class FrameSearch:
    """One optimiser and its hooks, driven frame by frame; see the module docstring.

    ``budget`` is what the optimiser may plan with per frame (``TrackingSession.search_budget``: None
    under a wall-clock rate); an optimiser that cannot work with it is refused here, before any run.
    """

    def __init__(self, optimizer: str | Optimizer, space: PoseSpace, budget: int | None, seed: int = 0,
                 hooks: Sequence[FrameHook] = (), preset: str | None = None, **options: Any):
        self.optimizer = optimizers.make(optimizer, preset, **options)
        self.problem = problem_from_pose_space(space)
        self.budget = budget
        self.seed = int(seed)
        if not isinstance(hooks, Sequence):
            raise OptionError(f"hooks must be a list of FrameHook instances, got {type(hooks).__name__}")
        self.hooks = list(hooks)
        for hook in self.hooks:
            if not isinstance(hook, FrameHook):
                raise OptionError(f"hooks must be FrameHook instances, got {type(hook).__name__}")
        try:
            self.optimizer.setup(self.problem, budget)
        except OptionError as exc:
            if budget is None:
                raise
            raise OptionError(f"run setting 'renders_per_frame' is too small at {budget}: {exc}") from exc
        self.rng = np.random.default_rng(self.seed)
        self._pose: np.ndarray | None = None
        self._error = np.inf
        self._proposals: np.ndarray | None = None
        self._proposers: list[tuple[FrameHook, int]] = []  # the hooks behind the proposals asked, and their counts
        self._frame = 0
        self._over = False
        self._frozen: np.ndarray | None = None
        self._asked: np.ndarray | None = None  # the optimiser's own ask, before frozen DOFs were held

    @classmethod
    def for_session(cls, session: TrackingSession, optimizer: str | Optimizer, seed: int = 0,
                    hooks: Sequence[FrameHook] = (), preset: str | None = None, **options: Any) -> FrameSearch:
        """A search with the budget that ``session``'s clock allows."""
        return cls(optimizer, session.renderer.scene.pose_space, session.search_budget, seed, hooks, preset,
                   **options)

    def reset(self) -> None:
        """Start a run (or an episode): the seeded generator, a fresh optimiser state, the hooks."""
        self.rng = np.random.default_rng(self.seed)
        self.optimizer.setup(self.problem, self.budget)
        self._asked = None
        for hook in self.hooks:
            hook.reset(self.problem, self.rng)

    def begin_frame(self, frame: int, pose: np.ndarray, error: float, target: np.ndarray | None = None) -> int:
        """A frame is shown with ``pose`` carried in (already evaluated in it, with ``error``) and its input
        silhouettes ``target``; returns the extra renders the hooks ask for in this frame."""
        self._pose, self._error = np.array(pose, dtype=np.float64), float(error)
        self._over = False
        if target is not None:
            for hook in self.hooks:
                hook.observe(frame, target)
        self._frame = frame
        self._set_proposals([(hook, hook.propose(frame, self._pose.copy(), self._error)) for hook in self.hooks])
        extra = sum(int(hook.extra_renders(frame)) for hook in self.hooks)
        masks = [np.asarray(m, dtype=bool) for hook in self.hooks if (m := hook.frozen(frame)) is not None]
        # a frame given extra renders is searched in full: hypotheses need every DOF free to be refined
        self._frozen = np.logical_or.reduce(masks) if masks and np.any(masks) and not extra else None
        self._asked = None
        if self._proposals is None:
            self._start_optimizer()
        return extra

    def _set_proposals(self, proposed: list[tuple[FrameHook, np.ndarray | None]]) -> None:
        """The next batch to ask for: the poses each hook proposed (None: none), clipped, in the hooks' order."""
        rounds = [(hook, self.problem.clip(np.atleast_2d(np.asarray(p, dtype=np.float64)))) for hook, p in proposed
                  if p is not None and np.size(p)]
        self._proposers = [(hook, len(p)) for hook, p in rounds]
        self._proposals = np.concatenate([p for _, p in rounds]) if rounds else None

    def _start_optimizer(self) -> None:
        if self._pose is None:
            raise UsageError("call begin_frame() first")
        self.optimizer.start(self._pose, self._error, self.rng)

    def ask(self) -> np.ndarray | None:
        """The next poses to evaluate in this frame ``(k, n_dof)``, or None when there is nothing left to try."""
        if self._pose is None:
            raise UsageError("call begin_frame() before ask()")
        if self._over:
            return None
        if self._proposals is not None:
            return self._proposals.copy()
        asked = self.optimizer.ask()
        if asked is None or self._frozen is None:
            return asked
        assert self._pose is not None  # the optimiser's start pose (it does not change while it searches)
        self._asked = asked
        held = asked.copy()
        held[:, self._frozen] = self._pose[self._frozen]
        return held

    @property
    def wants_chain_errors(self) -> bool:
        """Whether the poses of the last :meth:`ask` would best be told with their errors by chain."""
        return self._proposals is None and self.optimizer.wants_chain_errors

    def tell(self, poses: np.ndarray, errors: np.ndarray, chain_errors: np.ndarray | None = None) -> None:
        """Errors of the asked poses: all of them, or a leading part when the frame's budget ran out, after
        which :meth:`ask` returns None until the next frame; ``chain_errors`` as the optimiser's ``tell`` takes
        them (only for the optimiser's own asks)."""
        errors = np.asarray(errors, dtype=np.float64).reshape(-1)
        if self._proposals is None:
            asked = self.optimizer.pending
            if self._frozen is not None and self._asked is not None:
                # the optimiser hears about its own asks
                poses = self._asked if errors.size == len(self._asked) else self._asked[: errors.size]
            self.optimizer.tell(poses, errors, chain_errors)
            self._over = asked is not None and errors.size < asked.shape[0]
            return
        if np.any(np.isfinite(errors)):
            i = int(np.nanargmin(errors))
            if errors[i] < self._error:
                self._pose, self._error = np.array(poses[i], dtype=np.float64), float(errors[i])
        complete = errors.size == self._proposals.shape[0]
        self._proposals = None
        if complete:
            proposed, start = [], 0
            for hook, n in self._proposers:
                proposed.append((hook, hook.refine(self._frame, poses[start: start + n], errors[start: start + n])))
                start += n
            self._set_proposals(proposed)
            if self._proposals is None:
                self._start_optimizer()
        else:  # a partial answer means the frame's budget is spent: nothing more to ask until the next frame
            self._over = True

    def end_frame(self, record: FrameRecord) -> None:
        """The session closed a frame (skipped frames included) with ``record``."""
        for hook in self.hooks:
            hook.frame_done(record)

    def run_frame(self, session: TrackingSession) -> None:
        """Search the session's current frame until it is over or the search has nothing left to try.

        The Tracker's door: each ask is evaluated as one batch, as far as the frame's renders pay for it, with
        its errors by chain where the optimiser asks for them and the session can count them.
        """
        session.grant(self.begin_frame(session.frame, session.pose, session.error, session.objective.target))
        while not session.frame_over:
            poses = self.ask()
            if poses is None:
                return  # converged: nothing new to try in this frame
            by_chain = None
            if self.wants_chain_errors:
                errors, by_chain = session.evaluate_affordable_by_chain(poses)
            else:
                errors = session.evaluate_affordable(poses)
            if errors.size == 0:
                return
            self.tell(poses if errors.size == len(poses) else poses[: errors.size], errors, by_chain)

    def close(self) -> None:
        self.optimizer.close()

    def __repr__(self) -> str:
        hooks = f", hooks={[type(h).__name__ for h in self.hooks]}" if self.hooks else ""
        return f"FrameSearch({self.optimizer!r}, budget={self.budget}{hooks})"
