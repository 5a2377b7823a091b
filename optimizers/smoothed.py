"""Descent on the Gaussian-smoothed silhouette error (:func:`~.local.smoothed_descent`), then a batched greedy
polish; the pose carried in and its constant-velocity prediction are tried first."""

from __future__ import annotations

import numpy as np

from .base import Problem, Search, SequentialOptimizer, check_positive, check_whole
from .local import MotionMemory, pattern_search, smoothed_descent
from .registry import register

__all__ = ["SmoothedDescent"]


@register("smoothed-descent")
class SmoothedDescent(SequentialOptimizer):
    """Smoothed-gradient descent with mirrored samples and a line search, coarse to fine, then a greedy polish."""

    defaults = {"samples": 32, "scale": 2.0, "min_scale": 0.25, "shrink": 0.5, "velocity": 0.8, "polish": 0.1,
                "restart": True, "grow": True}

    def __init__(self, preset: str | None = None, **options):
        super().__init__(preset, **options)
        check_whole(self.name, self.options, ["samples"], least=2)
        check_positive(self.name, self.options, ["scale", "min_scale", "shrink"])
        self._motion = MotionMemory()

    def min_budget(self, problem: Problem) -> int:
        return int(self.options["samples"]) + 4

    def setup(self, problem: Problem, budget: int | None = None) -> None:
        super().setup(problem, budget)
        self._motion.reset()

    def _search(self, x0: np.ndarray, f0: float) -> Search:
        o, p = self.options, self.problem
        self._motion.push(x0)
        budget = self.budget if self.budget is not None else 2000
        used = 0
        v = self._motion.velocity()
        if v is not None and o["velocity"] > 0 and np.any(v):
            yield p.clip(x0 + o["velocity"] * v)[None]
            used += 1
        polish = int(budget * o["polish"])
        before = budget - polish - used
        yield from smoothed_descent(p, self.best_x.copy(), self.best_f, before, self.rng, int(o["samples"]),
                                    float(o["scale"]), float(o["min_scale"]), float(o["shrink"]),
                                    restart=bool(o["restart"]), grow=bool(o["grow"]))
        yield from pattern_search(p, self.best_x.copy(), self.best_f, polish)
