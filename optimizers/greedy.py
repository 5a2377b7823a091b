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
"""

from __future__ import annotations

from collections.abc import Generator
from typing import Any

import numpy as np
from silenv.optimizers.base import OptionError, Problem, Search, SequentialOptimizer, check_flags, check_positive
from silenv.optimizers.registry import register

__all__ = ["HierarchicalGreedy", "CoordinateDescent"]


@register("hierarchical-greedy")
class HierarchicalGreedy(SequentialOptimizer):
    """Greedy descent DOF by DOF, level by level from the root, restarting from the root (paper 2.4)."""

    defaults = {"step_scale": 1.0, "probe": "both", "reiterate_levels": True, "restart": True, "refine": False,
                "min_step": 0.125, "momentum": False, "restarts": False, "restart_spread": 2.0,
                "restart_fraction": 0.3, "restart_scale": 2.0}
    presets = {"paper": {}, "fast": {"refine": True, "momentum": True, "probe": "first"},
               "spend": {"refine": True, "momentum": True, "restarts": True}}

    def __init__(self, preset: str | None = None, **options):
        super().__init__(preset, **options)
        check_positive(self.name, self.options, ["step_scale", "min_step", "restart_spread", "restart_scale"])
        check_flags(self.name, self.options, ["reiterate_levels", "restart", "refine", "momentum", "restarts"])
        if not 0 < self.options["restart_fraction"] <= 1:
            raise OptionError(f"{self.name}: restart_fraction is a share of the DOFs in (0, 1], got "
                              f"{self.options['restart_fraction']!r}")
        if self.options["probe"] not in ("both", "first"):
            raise OptionError(f"{self.name}: probe must be 'both' or 'first', got {self.options['probe']!r}")
        self._previous_start: np.ndarray | None = None

    def min_renders_per_frame(self, problem: Problem) -> int:
        return 2 * problem.n_dof

    def min_renders_reason(self, problem: Problem) -> str:
        return f"one step up and one down for each of the {problem.n_dof} DOFs, to probe every DOF once"

    def setup(self, problem: Problem, renders_per_frame: int | None = None) -> None:
        super().setup(problem, renders_per_frame)
        self._previous_start = None
        self._asked = 0

    def _tell(self, X: np.ndarray, f: np.ndarray) -> None:
        self._asked += len(X)  # candidates asked in this frame (restarts spend what the budget leaves)
        super()._tell(X, f)

    def _levels(self) -> tuple[np.ndarray, ...]:
        return self.problem.levels

    def _search(self, x: np.ndarray, fx: float) -> Search:
        o, p = self.options, self.problem
        fx = float(fx)
        self._asked = 0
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
            for level in self._levels():
                while True:
                    level_improved = False
                    for i in level:
                        moved, x, fx = yield from self._descend(x, fx, int(i), float(steps[i]))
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


@register("coordinate-descent")
class CoordinateDescent(HierarchicalGreedy):
    """The same greedy descent over all DOFs as one level: the ablation without the hierarchy."""

    def _levels(self) -> tuple[np.ndarray, ...]:
        return (np.arange(self.problem.n_dof),)
