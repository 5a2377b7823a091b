"""CMA-ES from the ``cma`` library, restarted at every frame around the pose carried in.

The search runs in step units (``z = (x - x0) / steps``) so one ``sigma`` fits DOFs of any unit. The
bounds are kept by clipping the candidates (as every optimiser's asks are clipped), and ``cma`` is told
each sample's error at its clipped pose: ``cma``'s own box transformation costs about 40 microseconds
per candidate in Python (measured), several renders' worth, and the per-frame restart with a small
``sigma`` keeps the mean near the pose carried in, inside the bounds. Without a ``popsize`` the population follows the
budget (:func:`~optimizers.base.population_for`: 25 generations per frame, never fewer than cma's own
default ``4 + 3 ln n``): a large budget buys a wider search per generation, and the ``cma`` library's
bookkeeping (about 20-50 microseconds per candidate, more than a render) is shared by more candidates.
"""

from __future__ import annotations

import numpy as np
from silenv.optimizers.base import Optimizer, Problem, check_positive, check_whole, population_for
from silenv.optimizers.registry import register

__all__ = ["CmaEs"]


@register("cma-es")
class CmaEs(Optimizer):
    """Covariance matrix adaptation (Hansen), via ``cma.CMAEvolutionStrategy``; ``popsize=None``: sized to the
    budget, at least cma's default."""

    defaults = {"sigma": 2.0, "popsize": None}

    def __init__(self, preset: str | None = None, **options):
        super().__init__(preset, **options)
        check_positive(self.name, self.options, ["sigma"])
        if self.options["popsize"] is not None:
            check_whole(self.name, self.options, ["popsize"], least=2)

    def _popsize(self, n: int, renders_per_frame: int | None = None) -> int:
        if self.options["popsize"]:
            return int(self.options["popsize"])
        return population_for(renders_per_frame, 4 + int(3 * np.log(n)))

    def min_renders_per_frame(self, problem: Problem) -> int:
        return self._popsize(problem.n_dof)

    def min_renders_reason(self, problem: Problem) -> str:
        return f"one generation of {self._popsize(problem.n_dof)} candidates"

    def _start(self, x0: np.ndarray, f0: float) -> None:
        p = self.problem
        self._x0, self._scale = x0, p.steps
        opts = {
            "seed": int(self.rng.integers(1, 2**31 - 1)),
            "verbose": -9,
            "popsize": self._popsize(p.n_dof, self.renders_per_frame),
        }
        import cma  # on first use: importing it takes about a second, which every CLI command would wait for

        self._es = cma.CMAEvolutionStrategy(np.zeros(p.n_dof), float(self.options["sigma"]), opts)

    def _ask(self) -> np.ndarray | None:
        if self._es.stop():
            return None
        self._z = self._es.ask()
        return self._x0 + np.asarray(self._z) * self._scale  # clipped into the bounds by ask()

    def _tell(self, X: np.ndarray, f: np.ndarray) -> None:
        self._es.tell(self._z, f.tolist())
