"""Pieces the population searches of issue 18 share: a batched pattern search (the local polish), DOF groups,
annealing weights, resampling, and the carried motion of the last frames.

Nothing here is registered: these are the parts the optimisers in :mod:`.annealed_pf`, :mod:`.forth_pso` and
:mod:`.hybrid` are made of. Everything works in step units (``problem.steps``) and on whole batches.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from silenv.optimizers.base import OptionError, Problem, Search

from silenv.core.checks import is_whole

__all__ = ["pattern_search", "dof_groups", "annealing_weights", "systematic_resample", "MotionMemory"]


def pattern_search(problem: Problem, x: np.ndarray, fx: float, renders: int, scale: float = 1.0,
                   min_scale: float = 0.25, dofs: np.ndarray | None = None) -> Search:
    """Greedy coordinate descent asked for in whole batches: a generator yielding batches, receiving errors.

    Each round probes every DOF of ``dofs`` (default all) one step up and one down around ``x`` as one batch
    (``2 k`` candidates), then the pose that takes every improving probe at once (one candidate). The best of
    them replaces ``x`` when it lowers the error, and the round repeats with the same steps, moving the
    improving DOFs on (so a DOF keeps moving while its error falls, as in the greedy search); a round that
    finds nothing halves the steps, down to ``min_scale`` of a DOF step. Stops after ``budget`` candidates
    (never asking for more) or when the steps are as small as allowed and nothing improves. Returns nothing:
    the caller's best-so-far bookkeeping (the base class's) holds the result.
    """
    dofs = np.arange(problem.n_dof) if dofs is None else np.asarray(dofs, dtype=np.int64)
    k = dofs.size
    if k == 0:
        return
    step = problem.steps[dofs] * scale
    used = 0
    rows = np.arange(2 * k)
    while used + 2 * k <= renders:
        batch = np.repeat(x[None], 2 * k, axis=0)
        batch[rows[:k], dofs] += step
        batch[rows[k:], dofs] -= step
        batch = problem.clip(batch)
        errors = np.asarray((yield batch), dtype=np.float64)
        used += 2 * k
        up, down = errors[:k], errors[k:]
        gain = np.maximum(fx - up, fx - down)
        improving = gain > 0
        if not improving.any():
            if np.all(step * 0.5 < min_scale * problem.steps[dofs]):
                return
            step = step * 0.5
            continue
        best_row = int(errors.argmin())
        cand_x, cand_f = batch[best_row], float(errors[best_row])
        if improving.sum() > 1 and used + 1 <= renders:
            combined = x.copy()
            combined[dofs[improving]] += np.where(up < down, step, -step)[improving]
            combined = problem.clip(combined)
            fc = float(np.asarray((yield combined[None]), dtype=np.float64)[0])
            used += 1
            if fc < cand_f:
                cand_x, cand_f = combined, fc
        x, fx = cand_x.copy(), cand_f


def dof_groups(problem: Problem, groups: Sequence[Sequence[str | int]] | None, name: str) -> list[np.ndarray]:
    """Index arrays of DOF groups given by name or index (every DOF at most once); None: the problem's chains."""
    if groups is None:
        return [np.asarray(chain, dtype=np.int64) for chain in problem.chains]
    names = list(problem.names)
    out, seen = [], set()
    for group in groups:
        idx = []
        for item in group:
            if isinstance(item, str):
                if item not in names:
                    raise OptionError(f"{name}: groups names an unknown DOF {item!r}")
                i = names.index(item)
            elif is_whole(item) and 0 <= item < problem.n_dof:
                i = int(item)
            else:
                raise OptionError(f"{name}: groups holds DOF names or indices, got {item!r}")
            if i in seen:
                raise OptionError(f"{name}: DOF {item!r} is in more than one group")
            seen.add(i)
            idx.append(i)
        if idx:
            out.append(np.asarray(idx, dtype=np.int64))
    return out


def annealing_weights(errors: np.ndarray, survival: float) -> np.ndarray:
    """Normalised weights ``exp(-beta (E - E_min))`` with ``beta`` chosen so that the survival rate (effective
    particles over particles, ``(sum w)^2 / (N sum w^2)``) is ``survival`` (Deutscher, Blake and Reid 2000)."""
    e = np.asarray(errors, dtype=np.float64)
    e = e - e.min()
    n = e.size
    if n == 1 or not np.any(e > 0):
        return np.full(n, 1.0 / n)

    def rate(beta: float) -> float:
        w = np.exp(-beta * e)
        return float(w.sum() ** 2 / (n * (w * w).sum()))

    # the rate falls from 1 (beta 0) to (number of minima)/n (beta large): bisect log beta
    lo, hi = -12.0, 6.0
    scale = 1.0 / max(float(np.median(e[e > 0])), 1e-12)
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        if rate(scale * 10.0 ** mid) > survival:
            lo = mid
        else:
            hi = mid
    w = np.exp(-scale * 10.0 ** (0.5 * (lo + hi)) * e)
    return w / w.sum()


def systematic_resample(weights: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """Indices of ``n`` draws by systematic resampling (one uniform offset, low variance)."""
    positions = (rng.random() + np.arange(n)) / n
    cumulative = np.cumsum(weights)
    cumulative[-1] = 1.0
    return np.searchsorted(cumulative, positions, side="right").clip(0, len(weights) - 1)


class MotionMemory:
    """The poses a search started its last frames from, for a constant-velocity prediction."""

    def __init__(self) -> None:
        self.starts: list[np.ndarray] = []

    def reset(self) -> None:
        self.starts = []

    def push(self, x0: np.ndarray) -> None:
        self.starts = [*self.starts[-1:], np.array(x0, dtype=np.float64)]

    def velocity(self) -> np.ndarray | None:
        """The last frame's motion (start minus previous start), or None before two frames."""
        if len(self.starts) < 2:
            return None
        return self.starts[-1] - self.starts[-2]


def smoothed_descent(problem: Problem, x: np.ndarray, fx: float, renders: int, rng: np.random.Generator,
                     samples: int = 32, scale: float = 2.0, min_scale: float = 0.25, shrink: float = 0.5,
                     line: Sequence[float] = (0.5, 1.0, 2.0, 4.0), dofs: np.ndarray | None = None,
                     restart: bool = False, grow: bool = True) -> Search:
    """Descent on the Gaussian-smoothed error: a generator yielding batches, receiving errors.

    Each round draws ``samples`` mirrored random directions (pairs ``+d``, ``-d``, ``d`` of rms 1 step over
    ``dofs``), evaluates ``x + scale d`` as one batch, estimates the gradient of the error smoothed at that
    scale from the pairs' differences, and tries a line of steps ``scale * line`` along the descent
    direction as a second batch. The best pose of both batches replaces ``x`` when it lowers the error; a
    round that finds nothing shrinks the scale by ``shrink``; below ``min_scale`` steps the descent ends, or
    with ``restart`` begins again at the first scale while the budget lasts. With ``grow``, a round whose
    best pose is the line's longest step doubles the scale (up to 4 times the first). The silhouette
    error is piecewise constant and cone-shaped around the truth (an L1-like sum of boundary shifts), where
    one-DOF probes stall on the kinks; the smoothed gradient moves every DOF at once.
    """
    dofs = np.arange(problem.n_dof) if dofs is None else np.asarray(dofs, dtype=np.int64)
    steps = problem.steps[dofs]
    half = max(1, samples // 2)
    ladder = np.asarray(line, dtype=np.float64)
    first = scale
    used = 0
    while used + 2 * half + ladder.size <= renders:
        if scale < min_scale:
            if not restart:
                return
            scale = first
        d = rng.normal(0.0, 1.0, (half, dofs.size))
        d /= np.sqrt((d * d).mean(axis=1, keepdims=True))
        probes = np.repeat(x[None], 2 * half, axis=0)
        probes[:half, dofs] += scale * d * steps
        probes[half:, dofs] -= scale * d * steps
        probes = problem.clip(probes)
        f = np.asarray((yield probes), dtype=np.float64)
        used += 2 * half
        g = ((f[:half] - f[half:])[:, None] * d).mean(axis=0)
        best_row = int(f.argmin())
        cand_x, cand_f = probes[best_row], float(f[best_row])
        norm = np.sqrt((g * g).mean())
        longest = False
        if norm > 0:
            direction = -g / norm
            ray = np.repeat(x[None], ladder.size, axis=0)
            ray[:, dofs] += (scale * ladder)[:, None] * direction[None] * steps
            ray = problem.clip(ray)
            fl = np.asarray((yield ray), dtype=np.float64)
            used += ladder.size
            j = int(fl.argmin())
            if fl[j] < cand_f:
                cand_x, cand_f = ray[j], float(fl[j])
                longest = j == ladder.size - 1
        if cand_f < fx:
            x, fx = cand_x.copy(), cand_f
            if grow and longest:
                scale = min(2 * scale, 4 * first)
        else:
            scale *= shrink


class CmaState:
    """Covariance, step size and evolution paths of a CMA-ES (Hansen's tutorial, rank-one plus rank-mu updates)
    in step units, kept by the optimiser that owns it, so the shape of the error's valleys learnt in one frame
    carries into the next.

    Not the ``cma`` library (which :mod:`~silenv.optimizers.cmaes` wraps): its ask/tell takes 1.8 ms a
    generation for 28 DOFs and 32 candidates on the 2-core machine, this 0.11 ms; the staged search runs
    about 75 generations a frame, 135 ms against 8, and a frame at 10 Hz has 100 ms in all. The library also
    starts each frame's covariance afresh (or needs its internals set), where this one carries it over."""

    def __init__(self, n: int, popsize: int, sigma: float, decompose_every: int = 8):
        self.n, self.popsize, self.sigma0 = n, popsize, sigma
        # numpy's eigh on a 28x28 matrix takes 0.08 ms idle but 11-16 ms when OpenBLAS's threads find a core
        # taken by another process (measured on the 2-core machine beside a busy process); its Cholesky takes
        # 0.01-0.05 ms either way. So the covariance is factored by Cholesky, every few generations.
        self.decompose_every, self._updates = int(decompose_every), 0
        mu = popsize // 2
        w = np.log(mu + 0.5) - np.log(np.arange(1, mu + 1))
        self.weights = w / w.sum()
        self.mu, self.mueff = mu, 1.0 / (self.weights ** 2).sum()
        me = self.mueff
        self.cs = (me + 2) / (n + me + 5)
        self.ds = 1 + 2 * max(0.0, np.sqrt((me - 1) / (n + 1)) - 1) + self.cs
        self.cc = (4 + me / n) / (n + 4 + 2 * me / n)
        self.c1 = 2 / ((n + 1.3) ** 2 + me)
        self.cmu = min(1 - self.c1, 2 * (me - 2 + 1 / me) / ((n + 2) ** 2 + me))
        self.chi = np.sqrt(n) * (1 - 1 / (4 * n) + 1 / (21 * n * n))
        self.C = np.eye(n)
        self.reset_paths()

    def reset_paths(self) -> None:
        self.ps, self.pc = np.zeros(self.n), np.zeros(self.n)
        self.sigma = self.sigma0
        self._decompose()

    def _decompose(self) -> None:
        self.C = (self.C + self.C.T) / 2
        try:
            self.L = np.linalg.cholesky(self.C)
        except np.linalg.LinAlgError:  # lost positive definiteness to rounding: start the shape again
            self.C = np.eye(self.n) * max(float(np.trace(self.C)) / self.n, 1e-6)
            self.L = np.linalg.cholesky(self.C)
        self.L_inv = np.linalg.inv(self.L)

    def forget(self, share: float) -> None:
        """Blend the covariance toward its mean scale by ``share`` (keeps it able to learn new valleys)."""
        if share > 0:
            self.C = (1 - share) * self.C + share * np.eye(self.n) * np.trace(self.C) / self.n
        self.reset_paths()

    def sample(self, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        z = rng.normal(0.0, 1.0, (self.popsize, self.n))
        return z, z @ self.L.T

    def update(self, y_sorted: np.ndarray, generation: int) -> np.ndarray:
        """Update from the steps ``y`` of the best ``mu`` samples, best first; returns the mean's step ``sigma yw``."""
        yw = self.weights @ y_sorted[: self.mu]
        # L^-1 whitens as C^-1/2 does (another square root of C^-1: the path's length, which sets sigma, is the same
        # in distribution)
        self.ps = (1 - self.cs) * self.ps + np.sqrt(self.cs * (2 - self.cs) * self.mueff) * (self.L_inv @ yw)
        norm = np.linalg.norm(self.ps)
        hs = norm / np.sqrt(1 - (1 - self.cs) ** (2 * (generation + 1))) < (1.4 + 2 / (self.n + 1)) * self.chi
        self.pc = (1 - self.cc) * self.pc + hs * np.sqrt(self.cc * (2 - self.cc) * self.mueff) * yw
        ym = y_sorted[: self.mu]
        rank_mu = (ym * self.weights[:, None]).T @ ym
        self.C = ((1 - self.c1 - self.cmu) * self.C + self.c1 * (np.outer(self.pc, self.pc)
                  + (1 - hs) * self.cc * (2 - self.cc) * self.C) + self.cmu * rank_mu)
        step = self.sigma * yw
        self.sigma *= float(np.exp((self.cs / self.ds) * (norm / self.chi - 1)))
        self._updates += 1
        if self._updates % self.decompose_every == 0:
            self._decompose()
        return step


def cma_search(problem: Problem, x: np.ndarray, renders: int, rng: np.random.Generator, state: CmaState,
               min_sigma: float = 0.05, max_sigma: float = 8.0) -> Search:
    """CMA-ES generations from mean ``x`` (step units), ``state.popsize`` candidates each, within ``budget``."""
    steps = problem.steps
    mean = x.copy()
    g = 0
    while (g + 1) * state.popsize <= renders:
        _, y = state.sample(rng)
        X = problem.clip(mean[None] + state.sigma * y * steps)
        f = np.asarray((yield X), dtype=np.float64)
        # the step actually taken after clipping, in step units, is what the update learns from
        y_taken = (X - mean[None]) / (steps * state.sigma)
        order = np.argsort(f, kind="stable")
        mean = problem.clip(mean + state.update(y_taken[order], g) * steps)
        state.sigma = float(np.clip(state.sigma, min_sigma, max_sigma))
        g += 1
