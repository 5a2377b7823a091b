"""Automatic initialisation from the first frame: where the object is, how it is turned, how big it is.

The paper's section 2.5 starts a track with the object in a known start pose (for the hand: flat, fingers
together) at an unknown place, orientation and size. :func:`initialise` finds those from the first
frame's silhouettes, in stages, each a search the tracker's own optimiser could do:

1. **centre**: the global translation (and, when the shape is fitted, the global scale) that puts the
   model's silhouette centroid and area on the input's in every camera (Gauss-Newton on centroids and
   square-rooted areas, the Jacobian by finite differences);
2. **orient**: a coarse grid of global rotations (every combination of -60..60 degrees in 30-degree steps
   about each rotational root DOF, all round in 30-degree steps about the vertical, a free joint's
   ``_rz``: 300 orientations), the best eight re-centred and refined over the root level, the best two of
   those (or of them and the start) carried through stages 3 and 4. Given a learned first guess (a
   proposal network trained on the root's corrections, ``init_guess``), the grid is coarser (60-degree
   steps: 54 orientations, which the network's rounds close in from), and the start, then at its re-centred
   scale the grid's best eight, are moved by :data:`GUESS_ROUNDS` rounds of its proposals instead (each
   re-centred by one Gauss-Newton step and scored: about 25 renders where the search spends 300); the best
   four of those are refined over the root level (150 renders each) and the best two carried on;
3. **limbs**: the hierarchical greedy search over the first two levels of the tree (global pose, finger
   abductions and first flexions, or trunk and limb roots), then over every DOF, together with 4.;
4. **shape**: the shape parameters join the search (global ``scale`` in the root level beside the
   global pose, each segment's length scale in the next, within ``shape_range``): the greedy search runs
   over the first two levels, then over everything, and again until a round no longer lowers the error by
   ``min_gain`` (a share);
5. **restarts**: half the renders left after stage 2 go to stages 3-4 of the kept orientations (shared
   equally; at least the first 1,200 renders left, or all of them, where fewer than 2,400 are left, as at a
   third of the default budget: there half would not pay for two restarts); the rest, and whatever those
   did not use, to restarts from the best fit shaken by a few steps in every dimension and refined (600
   renders each), the better kept.

Every stage counts its renders; the whole initialisation stops when ``renders`` are spent (the search
running then finishes its batch: a few renders over). It runs before the first frame is tracked, so its
renders are not charged to any frame's budget (the summary reports them as ``init_renders``). A shape the
model refuses (a mesh shared by segments scaled apart) scores infinitely badly and costs one render.

What it cannot do: with a single camera, size and distance trade off (a bigger hand further away casts
the same silhouette), so the fitted scale then follows the start distance more than the input; give two
cameras for a scale to trust. Stage 2 is a grid, not a global search: a start more than about 75 degrees
away from the truth about a horizontal axis is not found, and a mirror pose (palm for back of the hand,
a person facing away) can win where the silhouettes of both are alike (one camera).
"""

from __future__ import annotations

import itertools
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

import silenv.optimizers as optimizers
from silenv.core.checks import is_whole
from silenv.core.exceptions import InputError, OptionError, SceneError, SilenvWarning
from silenv.model.pose_space import PoseSpace
from silenv.optimizers import Problem
from silenv.rendering import Renderer
from silenv.tracking.loop import problem_from_pose_space
from silenv.tracking.objective import Objective

__all__ = ["Initialisation", "initialise", "rotation_grid", "silhouette_moments", "FirstGuess", "SHAPE_RANGE",
           "GRID_DEG", "YAW_DEG", "GUESS_ROUNDS", "GUESS_GRID_DEG", "GUESS_YAW_DEG"]

SHAPE_RANGE = (0.7, 1.4)  # shape scales searched by default
_SHAPE_STEP = 0.02
_SHAKE_STEPS = 3.0  # spread of a restart, in steps per dimension
_MAX_RESTARTS = 100
_RESTART_RENDERS = 600  # renders of each restart's search
GRID_DEG = (-60.0, -30.0, 0.0, 30.0, 60.0)  # root rotation offsets tried about each axis
YAW_DEG = tuple(float(d) for d in range(-150, 181, 30))  # about the vertical (a free joint's _rz): all round
_KEEP_ORIENTATIONS = 8  # grid orientations refined over the root level (or moved by a learned guess)
_REFINED_ORIENTATIONS = 2  # of those, refined over everything
_ROOT_RENDERS = 300  # renders of each refinement over the root level in stage 2
GUESS_ROUNDS = 4  # rounds of a learned first guess, each re-centred (a few renders) and scored (one)
# With a learned first guess, a coarser grid: a network trained on 10 steps (20 deg) of spread pulls in starts
# up to half a 60-degree cell off, and the renders a finer grid would cost go to the searches after it.
GUESS_GRID_DEG = (-60.0, 0.0, 60.0)
GUESS_YAW_DEG = tuple(float(d) for d in range(-120, 181, 60))
_GUESS_ROOT_SEARCHES = 4  # of the guessed poses, searched over the root level (the best two then carried on)
_GUESS_ROOT_RENDERS = 150  # renders of each of those searches


class FirstGuess(Protocol):
    """A learned proposal for stage 2 (:meth:`silenv.learning.proposal.ProposalModel.first_guess` makes one):
    from the target silhouettes ``(n_cameras, H, W)``, the model's at ``pose`` and ``pose`` itself, a better
    pose (it is clipped to the bounds and scored)."""

    def __call__(self, target: np.ndarray, model: np.ndarray, pose: np.ndarray) -> np.ndarray: ...


@dataclass
class Initialisation:
    """What :func:`initialise` found: the start pose and shape, its fit, and what it cost."""

    pose: np.ndarray
    shape: dict[str, float]
    error: float  # XOR pixels, summed over cameras
    iou: float
    renders: int
    seconds: float
    stages: list[dict[str, Any]] = field(default_factory=list)  # name, renders, error after the stage

    def summary(self) -> dict[str, Any]:
        """The run summary's ``init_*`` entries (see :data:`silenv.output.glossary.SUMMARY_KEYS`)."""
        return {"init_renders": self.renders, "init_seconds": self.seconds, "init_iou": self.iou,
                "init_pixel_error": self.error, "init_shape": dict(self.shape)}


class _Budget:
    """The renders of the whole initialisation: those spent, and those left."""

    def __init__(self, renders: int):
        self.renders = renders
        self.spent = 0

    @property
    def left(self) -> int:
        return self.renders - self.spent

    def spend(self, n: int) -> None:
        self.spent += n


def _descend(problem: Problem, x0: np.ndarray, f0: float, errors: Callable[[np.ndarray], np.ndarray],
             renders: int, rng: np.random.Generator) -> tuple[np.ndarray, float, int]:
    """The greedy search (refining its steps) from ``x0`` until it converges or ``renders`` are spent."""
    opt = optimizers.make("hierarchical-greedy", "fast")
    opt.setup(problem, None)
    opt.start(x0, f0, rng)
    used = 0
    while used < renders:
        asked = opt.ask()
        if asked is None:
            break
        asked = asked[: renders - used]
        f = errors(asked)
        used += len(asked)
        opt.tell(asked, f)
    assert opt.best_x is not None
    return opt.best_x.copy(), float(opt.best_f), used


def silhouette_moments(masks: np.ndarray) -> np.ndarray:
    """Per camera ``(n_cameras, 3)``: centroid x, y and the square root of the area (NaN where empty)."""
    ys, xs = np.arange(masks.shape[1], dtype=np.float64), np.arange(masks.shape[2], dtype=np.float64)
    area = masks.sum(axis=(1, 2)).astype(np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        cx = (masks.sum(axis=1) * xs).sum(axis=1) / area
        cy = (masks.sum(axis=2) * ys).sum(axis=1) / area
    out = np.stack([cx, cy, np.sqrt(area)], axis=1)
    out[area == 0] = np.nan
    return out


class _Fit:
    """The pose and shape being fitted against one frame's silhouettes, with the renders they cost.

    Searches run over one joint vector: the pose's DOFs, then (when the shape is fitted) the shape
    parameters, with ``scale`` in the root level beside the global pose and the segments in the next.
    """

    def __init__(self, renderer: Renderer, target: np.ndarray, renders: int, seed: int, fit_shape: bool,
                 shape_range: tuple[float, float]):
        self.renderer = renderer
        self.space = renderer.scene.pose_space
        self.shape = renderer.scene.shape
        self.objective = Objective(renderer, "xor", None)
        self.objective.set_target(target)
        self.target_moments = silhouette_moments(self.objective.target)
        self.budget = _Budget(renders)
        self.rng = np.random.default_rng(seed)
        self.stages: list[dict[str, Any]] = []
        self.shape_names = self.shape.names if fit_shape else []
        n, k = self.space.n_dof, len(self.shape_names)
        pose_problem = problem_from_pose_space(self.space)
        levels = [list(level) for level in pose_problem.levels]
        if k:
            levels[0].append(n)
            (levels[1] if len(levels) > 1 else levels[0]).extend(range(n + 1, n + k))
        lo, hi = shape_range
        self.problem = Problem(np.concatenate([pose_problem.lower, np.full(k, lo)]),
                               np.concatenate([pose_problem.upper, np.full(k, hi)]),
                               np.concatenate([pose_problem.steps, np.full(k, _SHAPE_STEP)]),
                               tuple(np.array(sorted(level)) for level in levels),
                               (*pose_problem.names, *self.shape_names))

    @property
    def renders(self) -> int:
        return self.budget.spent

    def joint(self, pose: np.ndarray) -> np.ndarray:
        """The joint vector of ``pose`` and the scene's current shape."""
        values = self.shape.values
        return np.concatenate([pose, [values[name] for name in self.shape_names]])

    def errors(self, x: np.ndarray) -> np.ndarray:
        """XOR errors of joint vectors ``(B, n)``: each distinct shape applied once, its poses evaluated."""
        x = self.problem.clip(np.atleast_2d(x))
        n = self.space.n_dof
        out = np.empty(len(x))
        if len(x) == 1:  # the greedy search's usual ask: no grouping to do
            shapes, group = x[:, n:], np.zeros(1, dtype=np.int64)
        else:
            shapes, group = np.unique(x[:, n:], axis=0, return_inverse=True)
        for g, values in enumerate(shapes):
            rows = np.flatnonzero(group.reshape(-1) == g)
            if values.size:  # (apply does nothing when these are the values the model has now)
                try:
                    self.shape.apply(dict(zip(self.shape_names, values.tolist(), strict=True)))
                except SceneError:  # a shape this model refuses (a mesh shared by differently scaled segments):
                    out[rows] = np.inf  # charged one render each, so a search among refusals still ends
                    self.budget.spend(len(rows))
                    continue
            before = self.objective.total_renders
            out[rows] = np.asarray(self.objective.evaluate(x[rows, :n]), dtype=np.float64).reshape(-1)
            self.budget.spend(self.objective.total_renders - before)
        return out

    def adopt(self, x: np.ndarray) -> np.ndarray:
        """Give the scene the shape of joint vector ``x``; returns its pose."""
        n = self.space.n_dof
        if self.shape_names:
            self.shape.apply(dict(zip(self.shape_names, x[n:].tolist(), strict=True)))
        return x[:n].copy()

    def record(self, name: str, start_renders: int, error: float) -> None:
        self.stages.append({"stage": name, "renders": self.renders - start_renders, "pixel_error": error})

    def refine(self, x: np.ndarray, dims: np.ndarray, renders: int) -> tuple[np.ndarray, float]:
        """The greedy search over joint dimensions ``dims`` only, the others held."""
        dims = np.sort(dims)

        def errors(sub: np.ndarray) -> np.ndarray:
            full = np.repeat(x[None], len(sub), axis=0)
            full[:, dims] = sub
            return self.errors(full)

        f0 = float(errors(x[dims][None])[0])
        best, f, _ = _descend(_sub_problem(self.problem, dims), x[dims], f0, errors,
                              max(min(renders, self.budget.left), 1), self.rng)
        out = x.copy()
        out[dims] = best
        return out, f

    # --- stage 1 ---------------------------------------------------------------------------------------
    def centre(self, pose: np.ndarray, translation: np.ndarray, iterations: int = 8,
               scale: bool = False) -> np.ndarray:
        """Gauss-Newton on the centroids and square-rooted areas over the translation DOFs (and, with
        ``scale``, the global shape scale, which the scene keeps)."""
        n = translation.size + int(scale)
        if n == 0:
            return pose
        space, shape = self.space, self.shape
        for _ in range(iterations):
            if self.budget.left < n + 1:
                break
            probes, offsets = _probes(space, pose, translation)
            moved = list(offsets)
            moments = [silhouette_moments(image) for image in self.renderer.render(probes)]
            if scale:
                s0 = shape.values["scale"]
                shape.apply({"scale": s0 * 1.02})
                moments.append(silhouette_moments(self.renderer.render(pose)))
                shape.apply({"scale": s0})
                moved.append(0.02 * s0)
            self.budget.spend(n + 1)
            m = np.stack(moments)
            ok = self._seen(m)
            if not np.any(ok):
                break
            residual = (m[0, ok] - self.target_moments[ok]).ravel()
            jac = _jacobian(m, moved, ok, slice(None))
            delta = np.linalg.lstsq(jac, -residual, rcond=None)[0]
            pose = space.clip(_added(pose, translation, delta[: translation.size]))
            small = bool(np.all(np.abs(delta[: translation.size]) < 0.25 * space.steps[translation]))
            if scale:
                s1 = float(np.clip(shape.values["scale"] + delta[-1], *self.problem_shape_range))
                small = small and abs(s1 - shape.values["scale"]) < 0.25 * _SHAPE_STEP
                shape.apply({"scale": s1})
            if small:
                break
        return pose

    @property
    def problem_shape_range(self) -> tuple[float, float]:
        n = self.space.n_dof
        return float(self.problem.lower[n]), float(self.problem.upper[n])

    # --- stage 2 ---------------------------------------------------------------------------------------
    def guess(self, x: np.ndarray, error: float, first_guess: FirstGuess, rounds: int, translation: np.ndarray,
              scale: bool) -> tuple[np.ndarray, float]:
        """Rounds of ``first_guess`` from joint vector ``x`` (its error ``error``): each takes the proposal's
        rotations and articulations, re-centres it (translation, and scale with ``scale``: what the silhouettes'
        centroids and areas measure, which a network trained at one size does not: one Gauss-Newton step of one
        render per parameter and one; the rounds after it go on from there) and scores it (one render); the best
        of them and ``x``, with its error."""
        n = self.space.n_dof
        best, best_error = x, error
        for _ in range(rounds):
            if self.budget.left <= 0:
                break
            model = self.objective.silhouettes(x[:n])  # scored already: drawn again, not charged
            proposed = self.space.clip(first_guess(self.objective.target, model, x[:n]))
            proposed[translation] = x[translation]
            x = self.joint(self.centre(proposed, translation, iterations=1, scale=scale))
            e = float(self.errors(x)[0])
            if e < best_error:
                best, best_error = x, e
        return best, best_error

    def orient(self, pose: np.ndarray, rotation: np.ndarray, translation: np.ndarray,
               guess: tuple[FirstGuess, int] | None = None, scale: bool = False) -> list[tuple[np.ndarray, float]]:
        """The best few of a grid of global rotations, each re-centred and refined over the root level; or,
        given a learned ``guess`` (the proposal and its rounds; ``scale``: re-centre the scale too), each moved
        by :meth:`guess` instead, the start pose too, a few renders each where a search spends hundreds (the
        grid then coarser: :data:`GUESS_GRID_DEG`, :data:`GUESS_YAW_DEG`), and only the best
        :data:`_GUESS_ROOT_SEARCHES` of those refined over the root level.

        A rotation about the root also moves the silhouette's centroid: each grid pose is shifted by one
        linear centroid step (the translation Jacobian of the start pose) before it is scored. Returns
        joint vectors with their errors, best first (the start among them).
        """
        space = self.space
        tilt, yaw = (GRID_DEG, YAW_DEG) if guess is None else (GUESS_GRID_DEG, GUESS_YAW_DEG)
        grid = rotation_grid([yaw if space.names[i].endswith("_rz") else tilt for i in rotation])
        candidates = np.repeat(pose[None], len(grid), axis=0)
        candidates[:, rotation] += grid
        candidates = space.clip(candidates)
        if translation.size and self.budget.left > 2 * len(candidates) + translation.size + 1:
            candidates = self._shift_centroids(pose, candidates, translation)
        f = self.errors(np.stack([self.joint(c) for c in candidates]))
        start = self.joint(pose)
        found = [(start, float(self.errors(start)[0]))]
        if guess is not None:  # the start moved (or kept, when no round beats it), and the grid's poses moved
            found = [self.guess(*found[0], *guess, translation=translation, scale=scale)]
            self.adopt(found[0][0])  # at its scale: re-centred on the silhouettes' areas at a better orientation
        shape_now = self.shape.values
        for i in np.argsort(f, kind="stable")[:_KEEP_ORIENTATIONS]:
            if self.budget.left <= 0:
                break
            self.shape.apply(shape_now)
            if guess is None:
                centred = self.joint(self.centre(candidates[i], translation, iterations=4))
                found.append(self.refine(centred, self.problem.levels[0], _ROOT_RENDERS))
            else:  # scored again: changing the shape back and forth forgets the poses scored
                x = self.joint(candidates[i])
                found.append(self.guess(x, float(self.errors(x)[0]), *guess, translation=translation, scale=scale))
        found.sort(key=lambda pair: pair[1])
        if guess is not None:
            found = sorted((self.refine(x, self.problem.levels[0], _GUESS_ROOT_RENDERS) if self.budget.left > 0
                            else (x, e) for x, e in found[:_GUESS_ROOT_SEARCHES]), key=lambda pair: pair[1])
        return found

    def _seen(self, probed: np.ndarray) -> np.ndarray:
        """Cameras ``(n_cameras,)`` whose input and every probe's silhouette ``(k, n_cameras, 3)`` show the
        object."""
        return ~np.isnan(probed).any(axis=(0, 2)) & ~np.isnan(self.target_moments).any(axis=1)

    def _shift_centroids(self, pose: np.ndarray, candidates: np.ndarray, translation: np.ndarray) -> np.ndarray:
        space = self.space
        probes, moved = _probes(space, pose, translation)
        images = self.renderer.render(np.concatenate([probes, candidates]))
        m = np.stack([silhouette_moments(image) for image in images])
        self.budget.spend(len(probes) + len(candidates))
        base, grid = m[: len(probes)], m[len(probes):]
        ok = self._seen(base)
        if not np.any(ok):
            return candidates
        # centroids only: the area is the depth's and the scale's business, fitted later
        jac = _jacobian(base, moved, ok, slice(0, 2))
        out = candidates.copy()
        for i, moments in enumerate(grid):
            if np.isnan(moments[ok]).any():
                continue
            residual = (moments[ok, :2] - self.target_moments[ok, :2]).ravel()
            out[i] = space.clip(_added(candidates[i], translation, np.linalg.lstsq(jac, -residual, rcond=None)[0]))
        return out


def _jacobian(probed: np.ndarray, moved: Sequence[float] | np.ndarray, cameras: np.ndarray,
              columns: slice) -> np.ndarray:
    """Finite-difference Jacobian of the moments (``columns`` of them, in ``cameras``) by the parameters:
    ``probed[0]`` is the base, ``probed[i]`` the base with parameter ``i - 1`` moved by ``moved[i - 1]``."""
    change = probed[1:, cameras][..., columns] - probed[0, cameras][..., columns]
    return (change.reshape(len(moved), -1) / np.asarray(moved, dtype=np.float64)[:, None]).T


def rotation_grid(degrees: Sequence[Sequence[float]]) -> np.ndarray:
    """Every combination of offsets, one list of ``degrees`` per rotational DOF, in radians:
    ``(product of the lists' lengths, number of lists)``."""
    if not degrees:  # no rotational DOF: the one (empty) orientation
        return np.zeros((1, 0))
    combos = np.array(list(itertools.product(*degrees)), dtype=np.float64)
    return np.radians(combos.reshape(-1, len(degrees)))


def _probes(space: PoseSpace, pose: np.ndarray, dofs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``pose`` and one copy per DOF moved by two steps (away from the nearer bound), with the moves."""
    h = 2.0 * space.steps[dofs]
    h = np.where(pose[dofs] + h > space.upper[dofs], -h, h)
    probes = np.repeat(pose[None], dofs.size + 1, axis=0)
    probes[np.arange(1, dofs.size + 1), dofs] += h
    probes = space.clip(probes)
    return probes, (probes[1:, dofs] - pose[dofs]).diagonal().copy()


def _added(pose: np.ndarray, index: np.ndarray, delta: np.ndarray) -> np.ndarray:
    out = pose.copy()
    out[index] += delta
    return out


def _sub_problem(problem: Problem, dofs: np.ndarray) -> Problem:
    """The problem restricted to ``dofs``, levels kept in order (empty ones dropped)."""
    where = {int(d): i for i, d in enumerate(dofs)}
    levels = tuple(np.array([where[int(d)] for d in level if int(d) in where]) for level in problem.levels)
    return Problem(problem.lower[dofs], problem.upper[dofs], problem.steps[dofs],
                   tuple(level for level in levels if level.size), tuple(problem.names[int(d)] for d in dofs))


def _can_reshape(renderer: Renderer) -> bool:
    """Whether the model's global scale can change (warns with the reason when not). Segments that cannot
    change are found during the search: their candidates score infinitely badly."""
    shape = renderer.scene.shape
    now = shape.values
    try:
        shape.apply({"scale": now["scale"] * 1.01})
    except SceneError as exc:
        warnings.warn(f"the shape is not initialised: {exc}", SilenvWarning, stacklevel=3)
        return False
    shape.apply(now)
    return True


def initialise(renderer: Renderer, target: np.ndarray, start: np.ndarray | None = None, fit_shape: bool = True,
               shape_range: tuple[float, float] = SHAPE_RANGE, renders: int = 6000, min_gain: float = 0.01,
               seed: int = 0, first_guess: FirstGuess | None = None, guess_rounds: int = GUESS_ROUNDS
               ) -> Initialisation:
    """Fit pose and (with ``fit_shape``) shape of ``renderer``'s model to one frame's ``target`` silhouettes.

    ``start``: the known start pose, placed anywhere (default: the scene's default pose); its global DOFs
    are what the search moves first. The model's scene keeps the fitted shape (or, when the fit raises or is
    interrupted, the shape it had). Renders are counted, not
    budgeted per frame: ``renders`` bounds the whole initialisation. ``first_guess`` (a learned proposal,
    :class:`FirstGuess`) moves the start and the orientation grid's best poses in stage 2 by ``guess_rounds``
    rounds of its proposals (a scene without root rotations: the start alone). See the module docstring.
    """
    t0 = time.perf_counter()
    space = renderer.scene.pose_space
    if not is_whole(renders) or renders < 1:
        raise OptionError(f"renders must be a whole number of at least 1, got {renders!r}")
    lo, hi = shape_range
    if not 0 < lo < 1 < hi:
        raise OptionError(f"shape_range must be (low, high) with 0 < low < 1 < high, got {shape_range!r}")
    target = np.asarray(target)
    if target.shape != renderer.image_shape:
        raise InputError(f"the first frame's silhouettes have shape {target.shape}; the model's cameras give "
                         f"{renderer.image_shape} (cameras, H, W)")
    if not target.any():
        raise InputError("the first frame's silhouettes are empty in every camera: there is nothing to initialise "
                         "on. Start the sequence at a frame where the object is in view")
    if not is_whole(guess_rounds) or guess_rounds < 1:
        raise OptionError(f"guess_rounds must be a whole number of at least 1, got {guess_rounds!r}")
    pose = space.clip(space.default.copy() if start is None else np.asarray(start, dtype=np.float64))
    before = renderer.scene.shape.values
    guess = None if first_guess is None else (first_guess, int(guess_rounds))
    try:
        return _initialise(renderer, target, pose, fit_shape, shape_range, int(renders), min_gain, seed, t0, guess)
    except BaseException:  # an error or Ctrl-C mid-search: the model keeps the shape it came with
        renderer.scene.shape.apply(before)
        raise


def _initialise(renderer: Renderer, target: np.ndarray, pose: np.ndarray, fit_shape: bool,
                shape_range: tuple[float, float], renders: int, min_gain: float, seed: int,
                t0: float, guess: tuple[FirstGuess, int] | None) -> Initialisation:
    space = renderer.scene.pose_space
    scalable = fit_shape and _can_reshape(renderer)
    fit = _Fit(renderer, target, renders, seed, scalable, shape_range)
    root = space.levels[0]
    translation = root[~space.is_rotation[root]]
    rotation = root[space.is_rotation[root]]

    mark = fit.renders
    pose = fit.centre(pose, translation, scale=scalable)
    x = fit.joint(pose)
    error = float(fit.errors(x)[0])
    fit.record("centre", mark, error)
    candidates = [(x, error)]
    if rotation.size and fit.budget.left > 0:
        mark = fit.renders
        candidates = fit.orient(pose, rotation, translation, guess, scalable)[:_REFINED_ORIENTATIONS]
        fit.record("orient", mark, candidates[0][1])
    elif guess is not None and fit.budget.left > 0:
        mark = fit.renders
        candidates = [fit.guess(x, error, *guess, translation=translation, scale=scalable)]
        fit.record("guess", mark, candidates[0][1])
    upper = np.concatenate(fit.problem.levels[:2])
    every = np.arange(fit.problem.n_dof)
    best, best_error = x, np.inf
    left = fit.budget.left  # these take all of the first 1,200, and half where over 2,400 are left; restarts the rest
    reserve = int(np.clip(left - 2 * _RESTART_RENDERS, 0, left // 2))
    share = (left - reserve) // len(candidates)
    for x, error in candidates:  # each refined in full: the abductions can change the order
        first = fit.renders
        while fit.renders - first < share:
            mark, before = fit.renders, error
            x, error = fit.refine(x, upper, min(600, share - (fit.renders - first)))
            x, error = fit.refine(x, every, min(900, max(share - (fit.renders - first), 1)))
            fit.record("pose and shape" if scalable else "pose", mark, error)
            if before - error <= min_gain * max(before, 1.0):
                break
        if error < best_error:
            best, best_error = x, error
    for _ in range(_MAX_RESTARTS):  # restarts from the best, shaken by a few steps per dimension
        if fit.budget.left <= 0 or best_error == 0:
            break
        mark = fit.renders
        shaken = fit.problem.clip(best + fit.rng.normal(0.0, _SHAKE_STEPS, best.size) * fit.problem.steps)
        x, error = fit.refine(shaken, every, _RESTART_RENDERS)
        fit.record("restart", mark, error)
        if error < best_error:
            best, best_error = x, error
    x = best
    pose = fit.adopt(x)
    final_error = float(fit.errors(x)[0])
    return Initialisation(pose, renderer.scene.shape.values, final_error, float(fit.objective.iou(pose)),
                          fit.renders, time.perf_counter() - t0, fit.stages)
