"""The annealed particle filter (Deutscher, Blake and Reid 2000) and its partitioned variant (Deutscher and Reid
2005), over the ask/tell interface, with particles carried from frame to frame.

Per frame: the particle set carried out of the last frame (or, on the first, draws around the start pose)
is moved on by the last frame's motion (a share ``velocity_share`` of the particles, by ``velocity`` times
it), diffused, and annealed through ``layers`` layers. In each layer every particle is evaluated, weighted
``exp(-beta E)`` with ``beta`` chosen so that a share ``survival`` of the particles survives (the effective
particle count over the count, the paper's alpha), resampled (systematic), and diffused by Gaussian noise of
``spread`` steps per DOF, shrunk by ``shrink`` each layer (``adaptive``: by the resampled particles' own
spread per DOF instead, times ``adaptive`` and at least ``min_spread`` steps). With ``partition`` the
layers go through DOF groups (the problem's chains, or ``groups``) from the root down, ``rounds`` times: a
layer diffuses its group only (Deutscher and Reid's partitioned sampling), its diffusion shrinking within
the group's own layers. ``polish`` keeps that share of the budget for a batched greedy descent
(:func:`~.local.pattern_search`) from the best pose at the end.

The particles carried into the next frame are the last layer's, resampled by its weights. The optimiser's
state between frames lives on the object: ``setup`` forgets it.
"""

from __future__ import annotations

import numpy as np
from silenv.optimizers.base import (
    OptionError,
    Problem,
    Search,
    SequentialOptimizer,
    check_flags,
    check_positive,
    check_whole,
)
from silenv.optimizers.local import MotionMemory, annealing_weights, dof_groups, pattern_search, systematic_resample
from silenv.optimizers.registry import register

from silenv.core.checks import is_finite_number

__all__ = ["AnnealedParticleFilter"]


@register("annealed-pf")
class AnnealedParticleFilter(SequentialOptimizer):
    """Annealed particle filter; ``partition=True`` for the partitioned variant. ``particles=None``: a tenth of the
    budget (10 to 200); ``layers=None``: as many as the budget pays for (after the ``polish`` share)."""

    defaults = {"particles": None, "layers": None, "survival": 0.5, "spread": 1.0, "shrink": 0.8, "adaptive": 0.0,
                "min_spread": 0.25, "partition": False, "groups": None, "rounds": 1, "velocity": 0.8,
                "velocity_share": 0.5, "carry": True, "polish": 0.1}
    presets = {"deutscher": {"particles": 200, "layers": 10, "polish": 0.0, "velocity": 0.0, "adaptive": 0.5},
               "partitioned": {"partition": True, "rounds": 2}}

    def __init__(self, preset: str | None = None, **options):
        super().__init__(preset, **options)
        o = self.options
        check_whole(self.name, o, ["rounds"])
        if o["particles"] is not None:
            check_whole(self.name, o, ["particles"], least=2)
        if o["layers"] is not None:
            check_whole(self.name, o, ["layers"])
        check_positive(self.name, o, ["spread", "shrink", "min_spread"])
        check_flags(self.name, o, ["partition", "carry"])
        for key in ("survival", "velocity_share"):
            if not (is_finite_number(o[key]) and 0 < o[key] <= 1):
                raise OptionError(f"{self.name}: option {key!r} must be a number in (0, 1], got {o[key]!r}")
        for key in ("velocity", "adaptive", "polish"):
            if not (is_finite_number(o[key]) and 0 <= o[key] <= 1.5):
                raise OptionError(f"{self.name}: option {key!r} must be a number in [0, 1.5], got {o[key]!r}")
        if o["polish"] >= 1:
            raise OptionError(f"{self.name}: option 'polish' is a share of the budget below 1, got {o['polish']!r}")
        if o["groups"] is not None and not isinstance(o["groups"], (list, tuple)):
            raise OptionError(f"{self.name}: groups is a list of lists of DOF names, got {o['groups']!r}")
        self._particles: np.ndarray | None = None
        self._motion = MotionMemory()

    def _n(self, renders: int | None = None) -> int:
        """Particles: the option, or (None) a tenth of the budget (ten layers), 10 to 200."""
        if self.options["particles"] is not None:
            return int(self.options["particles"])
        return 200 if renders is None else int(np.clip(renders // 10, 10, 200))

    def min_renders_per_frame(self, problem: Problem) -> int:
        return self._n(None) if self.options["particles"] is not None else 10

    def min_renders_reason(self, problem: Problem) -> str:
        return f"one layer of {self.min_renders_per_frame(problem)} particles"

    def setup(self, problem: Problem, renders_per_frame: int | None = None) -> None:
        super().setup(problem, renders_per_frame)
        self._groups = dof_groups(problem, self.options["groups"], self.name)
        self._particles = None
        self._motion.reset()

    # --- the plan of a frame ------------------------------------------------------------------------------
    def _plan(self) -> tuple[int, int]:
        """(layers, polish renders) for this frame."""
        o, n = self.options, self._n(self.renders_per_frame)
        renders = self.renders_per_frame
        if renders is None:
            return int(o["layers"] or 10), 0
        polish = int(renders * o["polish"])
        layers = int(o["layers"]) if o["layers"] else max(1, (renders - polish) // n)
        layers = max(1, min(layers, renders // n))
        return layers, max(0, renders - layers * n) if o["polish"] else 0

    def _schedule(self, layers: int) -> list[tuple[np.ndarray | None, float]]:
        """Per layer: the DOFs it diffuses (None: all) and its diffusion in steps."""
        o = self.options
        if not o["partition"]:
            return [(None, o["spread"] * o["shrink"] ** m) for m in range(layers)]
        groups = self._groups * int(o["rounds"])
        # layers shared out between the groups in proportion to their size (each at least one)
        sizes = np.array([g.size for g in groups], dtype=np.float64)
        share = np.maximum(1, np.floor(layers * sizes / sizes.sum())).astype(int)
        while share.sum() > layers and share.max() > 1:
            share[int(share.argmax())] -= 1
        i = 0
        while share.sum() < layers:
            share[i % len(share)] += 1
            i += 1
        plan: list[tuple[np.ndarray | None, float]] = []
        for group, count in zip(groups, share, strict=True):
            plan += [(group, o["spread"] * o["shrink"] ** m) for m in range(int(count))]
        return plan[:layers] if len(plan) > layers else plan

    # --- the search ---------------------------------------------------------------------------------------
    def _search(self, x0: np.ndarray, f0: float) -> Search:
        o, p, rng = self.options, self.problem, self.rng
        n = self._n(self.renders_per_frame)
        self._motion.push(x0)
        layers, polish = self._plan()
        carried = self._particles if (o["carry"] and self._particles is not None) else None
        if carried is None:
            P = np.repeat(x0[None], n, axis=0)
        else:
            P = carried.copy()
            P[0] = x0  # the pose carried in is one hypothesis (its error is known and free)
        velocity = self._motion.velocity()
        if velocity is not None and o["velocity"] > 0:
            moved = rng.random(n) < o["velocity_share"]
            moved[0] = False
            P[moved] += o["velocity"] * velocity
        errors: np.ndarray | None = None
        for group, spread in self._schedule(layers):
            if errors is not None:
                w = annealing_weights(errors, float(o["survival"]))
                P = P[systematic_resample(w, n, rng)]
            sd = self._diffusion(P, spread, errors is None)
            noise = rng.normal(0.0, 1.0, P.shape) * sd
            if group is not None:
                keep = np.ones(p.n_dof, dtype=bool)
                keep[group] = False
                noise[:, keep] = 0.0
            Q = p.clip(P + noise)
            if errors is None:
                Q[0] = P[0]  # the pose carried in, unchanged
            errors = np.asarray((yield Q), dtype=np.float64)
            P = Q
            if o["carry"]:
                w = annealing_weights(errors, float(o["survival"]))
                self._particles = P[systematic_resample(w, n, rng)]
        if polish and self.best_x is not None:
            yield from pattern_search(p, self.best_x.copy(), self.best_f, polish)
            if o["carry"] and self._particles is not None and self.best_x is not None:
                self._particles = self._particles.copy()
                self._particles[0] = self.best_x

    def _diffusion(self, P: np.ndarray, spread: float, first: bool) -> np.ndarray:
        """Standard deviation per DOF ``(n_dof,)`` of this layer's noise, in the problem's units."""
        o, steps = self.options, self.problem.steps
        if o["adaptive"] and not first:
            own = P.std(axis=0) * o["adaptive"]
            return np.maximum(own, o["min_spread"] * steps)
        return np.maximum(spread, o["min_spread"]) * steps
