"""The hierarchical greedy search of De La Rivière and Guitton (2004, section 2.4), and its flat ablation.

Levels are visited from the root of the parameter tree down. Within a level each DOF is tried one step
up and one step down; if the better of the two lowers the error the DOF keeps moving that way, one step
at a time, while the error falls. A level is re-iterated while a pass over it still lowers the error,
then the next level follows. When all levels are done the sweep restarts from the root. A sweep that
lowers nothing has converged: every probe it would make again was already evaluated, so the search
returns and the frame's remaining budget is left (under the real-time clock the frame simply ends).

Options beyond the paper, all off in the ``paper`` preset (the default):
``probe="first"`` moves on the first improving direction without trying the other; ``refine`` halves
the steps after a sweep that found nothing, down to ``min_step`` of the original; ``momentum`` first
tries the pose extrapolated from the last two frame starts; ``restarts`` spends the budget a converged
search would leave: it restarts the descent from the best pose so far perturbed by Gaussian noise of
``restart_spread`` steps on a random ``restart_fraction`` of the DOFs (at least one), with steps
``restart_scale`` times the usual (coarser), refined as before, until the frame's budget is spent (the
``spend`` preset: refinement, momentum and restarts, probing both ways).

``parallel_chains`` (the ``chains`` preset: the paper's search otherwise) probes the DOFs of different leaf chains
(a body's head, arms and legs; a hand's fingers) at once where a level holds several: the k-th DOF of each leaf
chain in the level is moved one step up in one render and one step down in another, and each DOF takes the way
that lowers the differing pixels of its own chain (the driver's errors by chain,
:class:`~silenv.optimizers.base.ByChain`); the DOFs that gain move together, and keep moving one step a render
while their chains' pixels fall, each move kept only if the whole error falls (these probes are always both ways,
whatever ``probe`` says). A level's DOFs outside the leaf chains (a root, a trunk) are probed one at a time as the
paper does. A sweep of the body's 28 DOFs then takes
about 30 renders instead of 56, where the limbs do not overlap in the images. Where the driver gives no errors by
chain (a renderer that cannot count by group, an error measure that needs the images) the DOFs are probed one at
a time, in the paper's order.
"""

from __future__ import annotations

from collections.abc import Generator
from typing import Any

import numpy as np
from silenv.optimizers.base import (
    ByChain,
    OptionError,
    Problem,
    Search,
    SequentialOptimizer,
    check_flags,
    check_positive,
)
from silenv.optimizers.registry import register

__all__ = ["HierarchicalGreedy", "CoordinateDescent"]


@register("hierarchical-greedy")
class HierarchicalGreedy(SequentialOptimizer):
    """Greedy descent DOF by DOF, level by level from the root, restarting from the root (paper 2.4)."""

    defaults = {"step_scale": 1.0, "probe": "both", "reiterate_levels": True, "restart": True, "refine": False,
                "min_step": 0.125, "momentum": False, "restarts": False, "restart_spread": 2.0,
                "restart_fraction": 0.3, "restart_scale": 2.0, "parallel_chains": False}
    presets = {"paper": {}, "fast": {"refine": True, "momentum": True, "probe": "first"},
               "spend": {"refine": True, "momentum": True, "restarts": True}, "chains": {"parallel_chains": True}}

    def __init__(self, preset: str | None = None, **options):
        super().__init__(preset, **options)
        check_positive(self.name, self.options, ["step_scale", "min_step", "restart_spread", "restart_scale"])
        check_flags(self.name, self.options, ["reiterate_levels", "restart", "refine", "momentum", "restarts",
                                              "parallel_chains"])
        if not 0 < self.options["restart_fraction"] <= 1:
            raise OptionError(f"{self.name}: restart_fraction is a share of the DOFs in (0, 1], got "
                              f"{self.options['restart_fraction']!r}")
        if self.options["probe"] not in ("both", "first"):
            raise OptionError(f"{self.name}: probe must be 'both' or 'first', got {self.options['probe']!r}")
        self._previous_start: np.ndarray | None = None
        self._plan: list[tuple[np.ndarray, np.ndarray, list[np.ndarray]]] = []
        self._chain_of = np.zeros(0, dtype=np.int64)
        self._split: tuple[bytes, np.ndarray] | None = None  # the current pose's errors by chain, where known
        self._splits = True  # whether the driver gives errors by chain (False once it gave none)

    def min_renders_per_frame(self, problem: Problem) -> int:
        return 2 * problem.n_dof

    def min_renders_reason(self, problem: Problem) -> str:
        return f"one step up and one down for each of the {problem.n_dof} DOFs, to probe every DOF once"

    def setup(self, problem: Problem, renders_per_frame: int | None = None) -> None:
        super().setup(problem, renders_per_frame)
        self._previous_start = None
        self._asked = 0
        self._chain_of = np.full(problem.n_dof, -1, dtype=np.int64)
        for c in problem.leaf_chains:
            self._chain_of[problem.chains[c]] = c
        self._plan = [self._level_plan(level) for level in self._levels()]
        self._split, self._splits = None, True

    def _level_plan(self, level: np.ndarray) -> tuple[np.ndarray, np.ndarray, list[np.ndarray]]:
        """A level, its DOFs probed one at a time and its groups probed at once (``parallel_chains``, where the
        driver gives errors by chain): the k-th DOF of each leaf chain the level holds, where it holds DOFs of two
        leaf chains or more."""
        chain = self._chain_of[level]
        leaves = list(dict.fromkeys(int(c) for c in chain if c >= 0))
        if not self.options["parallel_chains"] or len(leaves) < 2:
            return level, level, []
        own = [level[chain == c] for c in leaves]
        groups = [np.array([d[k] for d in own if k < len(d)]) for k in range(max(map(len, own)))]
        return level, level[chain < 0], groups

    def _tell(self, X: np.ndarray, f: np.ndarray) -> None:
        self._asked += len(X)  # candidates asked in this frame (restarts spend what the budget leaves)
        super()._tell(X, f)

    def _levels(self) -> tuple[np.ndarray, ...]:
        return self.problem.levels

    def _search(self, x: np.ndarray, fx: float) -> Search:
        o, p = self.options, self.problem
        fx = float(fx)
        self._asked = 0
        self._split, self._splits = None, True  # a new frame: a new target (and a door that may give splits again)
        previous, self._previous_start = self._previous_start, x.copy()
        if o["momentum"] and previous is not None:
            y = p.clip(2 * x - previous)
            if not np.array_equal(y, x):
                fy = float((yield y))
                if fy < fx:
                    x, fx = y, fy
        base_steps = p.steps * o["step_scale"]
        yield from self._converge(x, fx, base_steps)
        if not (o["restarts"] and self.renders_per_frame is not None):
            return
        n = p.n_dof
        while self.renders_per_frame - self._asked > 2 * n and self.best_x is not None:
            moved = self.rng.random(n) < o["restart_fraction"]
            moved[self.rng.integers(n)] = True
            y = p.clip(self.best_x + moved * self.rng.normal(0.0, o["restart_spread"], n) * p.steps)
            fy = float((yield y))
            yield from self._converge(y, fy, base_steps * o["restart_scale"])

    def _converge(self, x: np.ndarray, fx: float, base_steps: np.ndarray) -> Search:
        """The paper's sweeps (with ``refine``, step halving) from ``x`` until a sweep lowers nothing."""
        o = self.options
        steps = base_steps.copy()
        while True:
            sweep_improved = False
            for level, alone, groups in self._plan:
                while True:
                    level_improved = False
                    # the split of the pose at hand costs no render; without one, the paper's order
                    parallel = bool(groups) and (yield from self._split_of(x)) is not None
                    for i in alone if parallel else level:
                        moved, x, fx = yield from self._descend(x, fx, int(i), float(steps[i]))
                        level_improved |= moved
                    for group in groups if parallel else ():
                        moved, x, fx = yield from self._descend_chains(x, fx, group, steps)
                        level_improved |= moved
                    sweep_improved |= level_improved
                    if not (level_improved and o["reiterate_levels"]):
                        break
            if not sweep_improved:
                if not o["refine"] or np.all(steps / 2 < o["min_step"] * base_steps):
                    return
                steps = steps / 2
            elif not o["restart"]:
                return

    def _descend(self, x: np.ndarray, fx: float, i: int,
                 step: float) -> Generator[np.ndarray, Any, tuple[bool, np.ndarray, float]]:
        """Probe DOF ``i`` both ways, then keep moving the better way while the error falls.

        With ``probe="both"`` the two probes are asked for as one batch (a renderer draws them in one
        call); the choice between them is the same as probing one after the other: the lower error
        below ``fx`` wins, the upward probe on a tie.
        """
        lo, hi = float(self.problem.lower[i]), float(self.problem.upper[i])
        here = float(x[i])
        probes = [(direction, value) for direction in (1.0, -1.0)
                  if (value := min(max(here + direction * step, lo), hi)) != here]  # not at the bound
        if not probes:
            return False, x, fx
        best = None
        if self.options["probe"] == "both":
            batch = np.empty((len(probes), x.size))
            batch[:] = x
            for row, (_, value) in enumerate(probes):
                batch[row, i] = value
            errors = yield batch
            for row, ((direction, _), fy) in enumerate(zip(probes, errors, strict=True)):
                if fy < fx and (best is None or fy < best[2]):
                    best = (direction, batch[row], float(fy))
        else:
            for direction, value in probes:
                y = x.copy()
                y[i] = value
                fy = yield y
                if fy < fx:
                    best = (direction, y, fy)
                    break
        if best is None:
            return False, x, fx
        direction, x, fx = best
        x = x.copy()
        while True:
            value = min(max(float(x[i]) + direction * step, lo), hi)
            if value == x[i]:
                break
            z = x.copy()
            z[i] = value
            fz = yield z
            if not fz < fx:
                break
            x, fx = z, fz
        return True, x, fx


    def _split_of(self, x: np.ndarray) -> Generator[ByChain, Any, np.ndarray | None]:
        """``x``'s differing pixels by chain (asked for where not known: ``x`` was evaluated, so it costs no
        render), or None where the driver gives none."""
        key = x.tobytes()
        if self._split is not None and self._split[0] == key:
            return self._split[1]
        if not self._splits:
            return None
        _, split = yield ByChain(x[None])
        if split is None:
            self._splits = False
            return None
        self._split = (key, split[0])
        return split[0]

    def _descend_chains(self, x: np.ndarray, fx: float, dofs: np.ndarray,
                        steps: np.ndarray) -> Generator[np.ndarray | ByChain, Any, tuple[bool, np.ndarray, float]]:
        """Probe ``dofs`` (one per leaf chain) at once both ways, each scored by its own chain's pixels, then keep
        moving those that gain (see the module); one at a time where the driver gives no errors by chain (a driver
        of its own may give them for some asks only), or where their moves together do not lower the whole
        error."""
        split = yield from self._split_of(x)
        if split is None:
            return (yield from self._descend_each(x, fx, dofs, steps))
        p = self.problem
        chains, step = self._chain_of[dofs], steps[dofs]
        probes = np.repeat(x[None], 2, axis=0)
        probes[0, dofs] = np.minimum(x[dofs] + step, p.upper[dofs])
        probes[1, dofs] = np.maximum(x[dofs] - step, p.lower[dofs])
        f, chain_errors = yield ByChain(probes)
        if chain_errors is None:  # a driver that gave the pose's split and not the probes'
            self._splits = False
            return (yield from self._descend_each(x, fx, dofs, steps))
        # (2, k): the pixels each DOF's chain saves, up and down
        gain = split[chains].astype(np.float64) - chain_errors[:, chains]
        gain[probes[:, dofs] == x[dofs]] = -np.inf  # at a bound that way
        up = gain[0] >= gain[1]  # the upward probe on a tie, as _descend
        direction = np.where(up, 1.0, -1.0)
        moving = gain.max(axis=0) > 0
        candidate = x.copy()
        candidate[dofs[moving]] = np.where(up, probes[0, dofs], probes[1, dofs])[moving]
        moved = False
        while moving.any():
            same = np.flatnonzero((probes == candidate).all(axis=1))
            if same.size:
                fy, errors_y = float(f[same[0]]), chain_errors[same[0]]
            else:
                fc, ec = yield ByChain(candidate[None])
                if ec is None:
                    break
                fy, errors_y = float(fc[0]), ec[0]
            if not fy < fx:
                if not moved:  # the chains' moves interfere: each on its own
                    return (yield from self._descend_each(x, fx, dofs[moving], steps))
                break
            x, fx, split, moved = candidate, fy, errors_y, True
            self._split = (x.tobytes(), split)
            probes = x.copy()[None]
            probes[0, dofs[moving]] = np.minimum(np.maximum(x[dofs] + direction * step, p.lower[dofs]),
                                                 p.upper[dofs])[moving]
            moving &= probes[0, dofs] != x[dofs]
            if not moving.any():
                break
            f, chain_errors = yield ByChain(probes)
            if chain_errors is None:
                break
            moving &= chain_errors[0, chains] < split[chains]
            candidate = x.copy()
            candidate[dofs[moving]] = probes[0, dofs[moving]]
        return moved, x, fx

    def _descend_each(self, x: np.ndarray, fx: float, dofs: np.ndarray,
                      steps: np.ndarray) -> Generator[np.ndarray, Any, tuple[bool, np.ndarray, float]]:
        """:meth:`_descend` for each of ``dofs`` in turn."""
        moved = False
        for i in dofs:
            did, x, fx = yield from self._descend(x, fx, int(i), float(steps[i]))
            moved |= did
        return moved, x, fx


@register("coordinate-descent")
class CoordinateDescent(HierarchicalGreedy):
    """The same greedy descent over all DOFs as one level: the ablation without the hierarchy."""

    def _levels(self) -> tuple[np.ndarray, ...]:
        return (np.arange(self.problem.n_dof),)
