"""Partitioned random search with a greedy polish: the DOF groups searched one at a time, each by a whole
batch of random candidates, coarse to fine, then a batched greedy descent.

Per frame: the pose carried in and its constant-velocity prediction (``velocity`` times the last frame's
motion) are tried first. Then ``rounds`` rounds go through the DOF groups (the problem's levels, or
``groups``: e.g. the kinematic tree's chains, one per limb), root first. For a group, ``batch`` candidates
change only that group's DOFs around the best pose so far (Gaussian, ``spread`` steps per DOF, shrinking by
``shrink`` each round), and the best of the batch is kept if it lowers the error (elitist). With
``global_share`` a share of each batch moves every DOF a little (``global_spread`` steps) so that the
couplings between groups (a limb's error hiding a root offset) can move too. ``polish``: the share of the
budget kept for :func:`~.local.pattern_search` from the best pose. What remains of the budget after the
planned rounds and the polish goes to further rounds at the finest spread.
"""

from __future__ import annotations

import numpy as np

from .base import OptionError, Problem, Search, SequentialOptimizer, check_positive, check_whole
from .local import MotionMemory, dof_groups, pattern_search, smoothed_descent
from .registry import register

__all__ = ["BlockSearch"]


def _share(name: str, options: dict, key: str, top: float = 1.0) -> None:
    value = options[key]
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0 <= value <= top:
        raise OptionError(f"{name}: option {key!r} must be a number in [0, {top:g}], got {value!r}")


@register("block-search")
class BlockSearch(SequentialOptimizer):
    """Random search one DOF group at a time (root first), coarse to fine, then a batched greedy polish."""

    defaults = {"batch": 64, "rounds": 3, "spread": 4.0, "shrink": 0.5, "groups": None, "velocity": 0.8,
                "global_share": 0.25, "global_spread": 1.0, "polish": 0.2, "pairs": 0, "pair_levels": 1,
                "pair_scales": [4.0, 2.0, 1.0],
                "descent": 0.0, "descent_scale": 2.0, "descent_samples": 32,
                "descent_line": [0.5, 1.0, 2.0, 4.0]}

    def __init__(self, preset: str | None = None, **options):
        super().__init__(preset, **options)
        o = self.options
        check_whole(self.name, o, ["batch", "rounds"])
        check_whole(self.name, o, ["pairs"], least=0)
        check_whole(self.name, o, ["pair_levels"])
        check_positive(self.name, o, ["spread", "shrink", "global_spread"])
        for key in ("velocity", "global_share"):
            _share(self.name, o, key, 1.5 if key == "velocity" else 1.0)
        _share(self.name, o, "polish", 0.99)
        if o["groups"] is not None and not isinstance(o["groups"], (list, tuple)):
            raise OptionError(f"{self.name}: groups is a list of lists of DOF names, got {o['groups']!r}")
        self._motion = MotionMemory()
        self._asked = 0

    def _tell(self, X: np.ndarray, f: np.ndarray) -> None:
        self._asked += len(X)
        super()._tell(X, f)

    def min_budget(self, problem: Problem) -> int:
        return int(self.options["batch"])

    def budget_reason(self, problem: Problem) -> str:
        return f"one batch of {self.options['batch']} candidates"

    def setup(self, problem: Problem, budget: int | None = None) -> None:
        super().setup(problem, budget)
        self._groups = dof_groups(problem, self.options["groups"], self.name)
        self._motion.reset()

    def _search(self, x0: np.ndarray, f0: float) -> Search:
        o, p, rng = self.options, self.problem, self.rng
        self._motion.push(x0)
        budget = self.budget if self.budget is not None else 10 * int(o["batch"]) * len(self._groups)
        used = 0
        velocity = self._motion.velocity()
        if velocity is not None and o["velocity"] > 0 and np.any(velocity):
            yield p.clip(x0 + o["velocity"] * velocity)[None]
            used += 1
        polish = int(budget * o["polish"]) + int(budget * o["descent"])
        k = int(o["batch"])
        n_global = int(round(k * o["global_share"]))
        spread = float(o["spread"])
        rnd = 0
        if o["pairs"]:
            for scale in list(o["pair_scales"])[: int(o["pairs"])]:
                batch = self._pair_moves(self.best_x, scale)
                if used + len(batch) > budget - polish:
                    break
                yield batch
                used += len(batch)
        while used + k <= budget - polish:
            for group in self._groups:
                if used + k > budget - polish:
                    break
                x = self.best_x
                assert x is not None
                sd = np.zeros(p.n_dof)
                sd[group] = spread * p.steps[group]
                noise = rng.normal(0.0, 1.0, (k, p.n_dof)) * sd
                if n_global:
                    noise[:n_global] += rng.normal(0.0, 1.0, (n_global, p.n_dof)) * (o["global_spread"] * p.steps)
                yield p.clip(x + noise)
                used += k
            rnd += 1
            if rnd < int(o["rounds"]):
                spread *= o["shrink"]
        if o["descent"]:
            share = int(budget * o["descent"])
            before = self._asked
            yield from smoothed_descent(p, self.best_x.copy(), self.best_f, share, rng, int(o["descent_samples"]),
                                        float(o["descent_scale"]), restart=True,
                                        line=tuple(o["descent_line"]))
            used += self._asked - before
        if self.best_x is not None and budget - used > 0:
            yield from pattern_search(p, self.best_x.copy(), self.best_f, budget - used)

    def _pair_moves(self, x: np.ndarray, scale: float) -> np.ndarray:
        """Coupled moves of a root DOF and a DOF of the next level, both signs of each: ``x + s (e_i +- e_j)`` in
        steps, the moves that turn a parent while its child turns back (a valley no one-DOF move crosses)."""
        p = self.problem
        roots = p.levels[0]
        deeper = p.levels[1 : 1 + int(self.options["pair_levels"])]
        children = np.concatenate(deeper) if deeper else roots
        i, j = np.meshgrid(roots, children, indexing="ij")
        i, j = i.ravel(), j.ravel()
        m = i.size
        batch = np.repeat(x[None], 4 * m, axis=0)
        r = np.arange(m)
        for q, (si, sj) in enumerate(((1, 1), (1, -1), (-1, 1), (-1, -1))):
            batch[q * m + r, i] += si * scale * p.steps[i]
            batch[q * m + r, j] += sj * scale * p.steps[j]
        return p.clip(batch)
