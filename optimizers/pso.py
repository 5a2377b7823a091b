"""Particle swarm optimisation as in model-based hand trackers (Oikonomidis, Kyriazis, Argyros 2011).

Canonical PSO with Clerc's constriction factor: cognitive ``c1 = 2.8``, social ``c2 = 1.3``, constriction
``chi = 2 / |2 - psi - sqrt(psi^2 - 4 psi)|`` with ``psi = c1 + c2 > 4``. The swarm starts around the pose
carried in (Gaussian, ``spread`` steps), one particle exactly on it; a particle leaving the bounds is
clipped back and its velocity along that DOF zeroed.

Options beyond the canonical swarm, off by default: ``randomize`` re-draws that share of the particles
(never the best) around the swarm's best every ``randomize_every`` generations, Gaussian with ``spread``
steps, velocities zeroed and their own bests kept (FORTH's guard against premature convergence);
``hierarchical`` searches the problem's levels one after the other, root first: the frame's generations
are shared out between the levels in proportion to their DOFs, and in a level's generations the swarm
moves that level's DOFs only, re-seeded around the best pose when the level begins. Presets: ``forth``
(64 particles, a quarter re-randomised every 3 generations) and ``forth-hierarchical`` (the same, by levels).
"""

from __future__ import annotations

import numpy as np
from silenv.optimizers.base import Optimizer, OptionError, Problem, check_flags, check_positive, check_whole
from silenv.optimizers.registry import register

from silenv.core.checks import is_finite_number

__all__ = ["ParticleSwarm"]


@register("pso")
class ParticleSwarm(Optimizer):
    """Particle swarm with constriction (Clerc and Kennedy 2002), one generation per ask."""

    defaults = {"particles": 16, "spread": 3.0, "c1": 2.8, "c2": 1.3, "randomize": 0.0, "randomize_every": 3,
                "hierarchical": False}
    presets = {"forth": {"particles": 64, "randomize": 0.25},
               "forth-hierarchical": {"particles": 64, "randomize": 0.25, "hierarchical": True}}

    def __init__(self, preset: str | None = None, **options):
        super().__init__(preset, **options)
        check_whole(self.name, self.options, ["particles", "randomize_every"])
        check_positive(self.name, self.options, ["spread", "c1", "c2"])
        check_flags(self.name, self.options, ["hierarchical"])
        r = self.options["randomize"]
        if not is_finite_number(r) or not 0 <= r < 1:
            raise OptionError(f"{self.name}: option 'randomize' is a share of the particles in [0, 1), got {r!r}")
        psi = self.options["c1"] + self.options["c2"]
        if psi <= 4:
            raise OptionError(f"{self.name}: constriction needs c1 + c2 > 4, got {psi}")
        self._chi = 2.0 / abs(2.0 - psi - np.sqrt(psi * psi - 4.0 * psi))

    def min_renders_per_frame(self, problem: Problem) -> int:
        return int(self.options["particles"])

    def min_renders_reason(self, problem: Problem) -> str:
        return f"one generation of {self.options['particles']} particles"

    def _start(self, x0: np.ndarray, f0: float) -> None:
        self._gbest, self._gf = x0.copy(), f0
        self._generation = 0
        self._phases = self._plan_phases()
        self._phase = 0
        self._seed_swarm(x0, self._phases[0][0] if self._phases else None)

    def _plan_phases(self) -> list[tuple[np.ndarray, int]]:
        """(DOFs moved, first generation) of each level's phase; empty when not hierarchical."""
        if not self.options["hierarchical"]:
            return []
        p, n = self.problem, int(self.options["particles"])
        generations = max(len(p.levels), (self.renders_per_frame // n) if self.renders_per_frame else 25)
        sizes = np.array([lv.size for lv in p.levels], dtype=np.float64)
        counts = np.maximum(1, np.floor(generations * sizes / sizes.sum())).astype(int)
        starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
        return [(np.asarray(lv), int(s)) for lv, s in zip(p.levels, starts, strict=True)]

    def _seed_swarm(self, centre: np.ndarray, dofs: np.ndarray | None) -> None:
        p, n = self.problem, int(self.options["particles"])
        noise = self.rng.normal(0.0, 1.0, (n, p.n_dof)) * self.options["spread"] * p.steps
        if dofs is not None:
            mask = np.zeros(p.n_dof, dtype=bool)
            mask[dofs] = True
            noise[:, ~mask] = 0.0
        X = centre + noise
        X[0] = centre
        self._X = p.clip(X)
        self._V = np.zeros_like(self._X)
        self._pbest, self._pf = self._X.copy(), np.full(n, np.inf)
        self._moving = None if dofs is None else mask

    def _ask(self) -> np.ndarray:
        return self._X

    def _tell(self, X: np.ndarray, f: np.ndarray) -> None:
        better = f < self._pf
        np.copyto(self._pbest, X, where=better[:, None])
        np.copyto(self._pf, f, where=better)
        i = int(f.argmin())
        if f[i] < self._gf:
            self._gbest, self._gf = X[i].copy(), float(f[i])
        self._generation += 1
        o = self.options
        if self._phases and self._phase + 1 < len(self._phases) \
                and self._generation >= self._phases[self._phase + 1][1]:
            self._phase += 1
            self._seed_swarm(self._gbest, self._phases[self._phase][0])
            return
        # V = chi (V + c1 r1 (pbest - X) + c2 r2 (gbest - X)), in place (the swarm's update is per generation,
        # on whole arrays; the same arithmetic in the same order as written out)
        r1, r2 = self.rng.random((2, *X.shape))
        r1 *= o["c1"]
        r1 *= self._pbest - X
        r2 *= o["c2"]
        r2 *= self._gbest - X
        velocity = self._V
        velocity += r1
        velocity += r2
        velocity *= self._chi
        if self._moving is not None:
            velocity[:, ~self._moving] = 0.0
        moved = X + velocity
        clipped = self.problem.clip(moved)
        np.copyto(velocity, 0.0, where=clipped != moved)
        if o["randomize"] and self._generation % int(o["randomize_every"]) == 0:
            self._randomize(clipped, velocity)
        self._X = clipped

    def _randomize(self, X: np.ndarray, V: np.ndarray) -> None:
        """Re-draw a share of the particles (not the one nearest the best) around the best pose."""
        p, n = self.problem, X.shape[0]
        k = int(round(self.options["randomize"] * n))
        if not k:
            return
        keep = int(np.argmin(self._pf))
        pick = self.rng.permutation(np.delete(np.arange(n), keep))[:k]
        noise = self.rng.normal(0.0, 1.0, (k, p.n_dof)) * self.options["spread"] * p.steps
        if self._moving is not None:
            noise[:, ~self._moving] = 0.0
        X[pick] = p.clip(self._gbest + noise)
        V[pick] = 0.0
