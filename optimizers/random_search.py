"""Local random search: Gaussian perturbations of a few DOFs around the best pose so far."""

from __future__ import annotations

import numpy as np
from silenv.optimizers.base import Optimizer, OptionError, check_positive, check_whole, population_for
from silenv.optimizers.registry import register

__all__ = ["RandomSearch"]


@register("random-search")
class RandomSearch(Optimizer):
    """Each candidate moves a random ``fraction`` of the DOFs (at least one) by ``sigma`` steps (Gaussian), around
    the best pose so far; ``batch`` candidates per ask (None: sized to the budget, 25 batches per frame, at
    least 8)."""

    defaults = {"batch": None, "sigma": 2.0, "fraction": 0.3}

    def __init__(self, preset: str | None = None, **options):
        super().__init__(preset, **options)
        if self.options["batch"] is not None:
            check_whole(self.name, self.options, ["batch"])
        check_positive(self.name, self.options, ["sigma", "fraction"])
        if self.options["fraction"] > 1:
            raise OptionError(f"{self.name}: fraction is a share of the DOFs in (0, 1], got {self.options['fraction']}")

    def _start(self, x0: np.ndarray, f0: float) -> None:
        pass

    def _ask(self) -> np.ndarray:
        k, n = int(self.options["batch"] or population_for(self.renders_per_frame, 8)), self.problem.n_dof
        mask = self.rng.random((k, n)) < self.options["fraction"]
        mask[np.arange(k), self.rng.integers(0, n, k)] = True
        noise = self.rng.normal(0.0, self.options["sigma"], (k, n)) * self.problem.steps
        return self.best_x + mask * noise

    def _tell(self, X: np.ndarray, f: np.ndarray) -> None:
        pass  # the base class keeps the best, which the next batch is centred on
