"""CMA-ES from the ``cma`` library, restarted at every frame around the pose carried in.

The search runs in step units (``z = (x - x0) / steps``) so one ``sigma`` fits DOFs of any unit; the
bounds go to ``cma`` as box constraints in those units.
"""

from __future__ import annotations

import cma
import numpy as np

from optimizers.base import Optimizer, Problem, check_positive, check_whole
from optimizers.registry import register

__all__ = ["CmaEs"]


@register("cma-es")
class CmaEs(Optimizer):
    """Covariance matrix adaptation (Hansen), via ``cma.CMAEvolutionStrategy``; ``popsize=None``: cma's default."""

    defaults = {"sigma": 2.0, "popsize": None}

    def __init__(self, preset: str | None = None, **options):
        super().__init__(preset, **options)
        check_positive(self.name, self.options, ["sigma"])
        if self.options["popsize"] is not None:
            check_whole(self.name, self.options, ["popsize"], least=2)

    def _popsize(self, n: int) -> int:
        return int(self.options["popsize"] or 4 + int(3 * np.log(n)))

    def min_budget(self, problem: Problem) -> int:
        return self._popsize(problem.n_dof)

    def budget_reason(self, problem: Problem) -> str:
        return f"one generation of {self._popsize(problem.n_dof)} candidates"

    def _start(self, x0: np.ndarray, f0: float) -> None:
        p = self.problem
        self._x0, self._scale = x0, p.steps
        opts = {
            "seed": int(self.rng.integers(1, 2**31 - 1)),
            "verbose": -9,
            "bounds": [((p.lower - x0) / p.steps).tolist(), ((p.upper - x0) / p.steps).tolist()],
            "popsize": self._popsize(p.n_dof),
        }
        self._es = cma.CMAEvolutionStrategy(np.zeros(p.n_dof), float(self.options["sigma"]), opts)

    def _ask(self) -> np.ndarray | None:
        if self._es.stop():
            return None
        self._z = np.asarray(self._es.ask())
        return self._x0 + self._z * self._scale

    def _tell(self, X: np.ndarray, f: np.ndarray) -> None:
        self._es.tell(list(self._z), f.tolist())
