"""Particle swarm optimisation as in model-based hand trackers (Oikonomidis, Kyriazis, Argyros 2011).

Canonical PSO with Clerc's constriction factor: cognitive ``c1 = 2.8``, social ``c2 = 1.3``, constriction
``chi = 2 / |2 - psi - sqrt(psi^2 - 4 psi)|`` with ``psi = c1 + c2 > 4``. The swarm starts around the pose
carried in (Gaussian, ``spread`` steps), one particle exactly on it; a particle leaving the bounds is
clipped back and its velocity along that DOF zeroed.
"""

from __future__ import annotations

import numpy as np
from silenv.optimizers.base import Optimizer, OptionError, Problem, check_positive, check_whole
from silenv.optimizers.registry import register

__all__ = ["ParticleSwarm"]


@register("pso")
class ParticleSwarm(Optimizer):
    """Particle swarm with constriction (Clerc and Kennedy 2002), one generation per ask."""

    defaults = {"particles": 16, "spread": 3.0, "c1": 2.8, "c2": 1.3}

    def __init__(self, preset: str | None = None, **options):
        super().__init__(preset, **options)
        check_whole(self.name, self.options, ["particles"])
        check_positive(self.name, self.options, ["spread", "c1", "c2"])
        psi = self.options["c1"] + self.options["c2"]
        if psi <= 4:
            raise OptionError(f"{self.name}: constriction needs c1 + c2 > 4, got {psi}")
        self._chi = 2.0 / abs(2.0 - psi - np.sqrt(psi * psi - 4.0 * psi))

    def min_budget(self, problem: Problem) -> int:
        return int(self.options["particles"])

    def budget_reason(self, problem: Problem) -> str:
        return f"one generation of {self.options['particles']} particles"

    def _start(self, x0: np.ndarray, f0: float) -> None:
        p, n = self.problem, int(self.options["particles"])
        X = x0 + self.rng.normal(0.0, 1.0, (n, p.n_dof)) * self.options["spread"] * p.steps
        X[0] = x0
        self._X = p.clip(X)
        self._V = np.zeros_like(self._X)
        self._pbest, self._pf = self._X.copy(), np.full(n, np.inf)
        self._gbest, self._gf = x0.copy(), f0

    def _ask(self) -> np.ndarray:
        return self._X

    def _tell(self, X: np.ndarray, f: np.ndarray) -> None:
        better = f < self._pf
        np.copyto(self._pbest, X, where=better[:, None])
        np.copyto(self._pf, f, where=better)
        i = int(f.argmin())
        if f[i] < self._gf:
            self._gbest, self._gf = X[i].copy(), float(f[i])
        # V = chi (V + c1 r1 (pbest - X) + c2 r2 (gbest - X)), in place (the swarm's update is per generation,
        # on whole arrays; the same arithmetic in the same order as written out)
        r1, r2 = self.rng.random((2, *X.shape))
        o = self.options
        r1 *= o["c1"]
        r1 *= self._pbest - X
        r2 *= o["c2"]
        r2 *= self._gbest - X
        velocity = self._V
        velocity += r1
        velocity += r2
        velocity *= self._chi
        moved = X + velocity
        clipped = self.problem.clip(moved)
        np.copyto(velocity, 0.0, where=clipped != moved)
        self._X = clipped
