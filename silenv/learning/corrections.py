"""Labelled pairs for learning pose corrections from the engine: the data stream of issue 21.

Each pair is the silhouettes of a true pose (the target a camera would see), the silhouettes of a perturbed
pose (where a tracker's model stands), and the correction that brings the second to the first, in DOF steps:
``(true - perturbed) / steps``. The true poses are frames of real or synthetic motion: ``random`` (a fresh
smooth random motion every ``motion_frames`` frames, each from a seed the stream draws at or above
:data:`TRAINING_SEEDS`, so that held-back evaluation motions, seeds 0, 1, ..., are never trained on), a scene's
scripted motion by name, or a recording (``bvh:FILE``, ``leap:FILE``) converted once. The perturbation is
Gaussian, ``spread`` steps per DOF (one number, or one per level of the parameter tree: :func:`spread_per_dof`),
optionally times a factor per pair drawn log-uniformly from ``scales`` (:func:`perturbation`), clipped to the
bounds; the label is computed after clipping, so
``model_pose + correction * steps == true_pose`` holds exactly (to rounding).

Both poses of every pair are rendered in one batch of the renderer (any backend), so the stream runs at the
engine's batch rate; ``experiments/correction_stream_rate.py`` prints it. Everything drawn comes from the
stream's own generator (``seed``): the same seed gives the same batches.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import numpy as np

from silenv.core.checks import is_finite_number, is_whole
from silenv.core.exceptions import OptionError
from silenv.input.leap import leap_trajectory
from silenv.input.mocap import bvh_trajectory
from silenv.input.sequences import DEFAULT_FPS, available_sequences, random_trajectory, recording, scripted_trajectory
from silenv.model.pose_space import PoseSpace
from silenv.rendering import Renderer

__all__ = ["CorrectionBatch", "CorrectionStream", "TRAINING_SEEDS", "spread_per_dof", "check_scales", "perturbation"]

TRAINING_SEEDS = 1_000_000  # random motions the stream draws have seeds from here up; evaluation uses 0, 1, ...


@dataclass(frozen=True)
class CorrectionBatch:
    """``B`` labelled pairs: silhouettes ``(B, C, H, W)`` bool of the true poses (``target``) and of the perturbed
    ones (``model``), the poses ``(B, n_dof)`` float64, and ``correction`` ``(B, n_dof)`` float32, in DOF steps."""

    target: np.ndarray
    model: np.ndarray
    true_pose: np.ndarray
    model_pose: np.ndarray
    correction: np.ndarray

    def __len__(self) -> int:
        return len(self.correction)


def spread_per_dof(space: PoseSpace, spread: float | Sequence[float]) -> np.ndarray:
    """The perturbation's standard deviation in steps for every DOF ``(n_dof,)``: ``spread`` for all, or one value
    per level of the parameter tree (the root's first; the last also for every deeper level), e.g. ``[10, 3]``:
    10 steps for the root, 3 for everything below it. OptionError for anything else, and for more values than the
    tree has levels."""
    values = [spread] if is_finite_number(spread) else list(spread) if isinstance(spread, (list, tuple)) else []
    if not values or not all(is_finite_number(v) and v > 0 for v in values):
        raise OptionError("spread is the perturbation in DOF steps: a positive number, or a list of them, one per "
                          f"level of the parameter tree from the root (e.g. [10, 3]); got {spread!r}")
    levels = len(space.levels)
    if len(values) > levels:
        raise OptionError(f"spread gives {len(values)} values, one per level of the parameter tree, but the "
                          f"scene's tree has {levels} levels: give at most {levels}; got {spread!r}")
    per_level = np.array([float(v) for v in values])
    return per_level[np.minimum(space.level, len(per_level) - 1)]


def check_scales(scales: Sequence[float] | None) -> tuple[float, float] | None:
    """``scales`` as ``(low, high)`` (None: every pair at ``spread``); OptionError unless two positive numbers,
    the first at most the second."""
    if scales is None:
        return None
    values = list(scales) if isinstance(scales, (list, tuple)) else []
    if len(values) != 2 or not all(is_finite_number(v) and v > 0 for v in values) or values[0] > values[1]:
        raise OptionError("scales is the range the perturbation's spread is scaled by per pair, two positive numbers "
                          f"low <= high (e.g. [0.5, 3]), or null for none; got {scales!r}")
    return float(values[0]), float(values[1])


def perturbation(rng: np.random.Generator, spread: np.ndarray, n: int,
                 scales: tuple[float, float] | None = None) -> np.ndarray:
    """``n`` perturbations ``(n, n_dof)`` in DOF steps: Gaussian of ``spread`` (per DOF) and, with ``scales``, each
    row times one factor drawn log-uniformly from ``[low, high]``.

    A tracker's own residual is heavy-tailed: mostly a few steps, and far off in the frames where it has lost
    the object. Scaling whole rows keeps the DOFs' proportions while covering both (meant to teach a network to
    pull a lost pose back; on the hand it tracked no better, README "Learned proposals"). A row is scaled before
    any clipping; without ``scales`` nothing is drawn for the factor, so the stream draws exactly what it did
    before scales existed. ``scales`` is taken as :func:`check_scales` returns it.
    """
    noise = rng.normal(0.0, spread, (n, len(spread)))
    if scales is not None:
        noise *= np.exp(rng.uniform(np.log(scales[0]), np.log(scales[1]), (n, 1)))
    return noise


class CorrectionStream:
    """An endless stream of :class:`CorrectionBatch` drawn from ``renderer``'s scene, cameras and resolution."""

    def __init__(self, renderer: Renderer, motion: str = "random", batch: int = 256,
                 spread: float | Sequence[float] = 3.0, scales: Sequence[float] | None = None,
                 seed: int = 0, motion_frames: int = 400, fps: float = DEFAULT_FPS):
        for name, value, least in (("batch", batch, 1), ("motion_frames", motion_frames, 2), ("seed", seed, 0)):
            if not is_whole(value) or value < least:
                raise OptionError(f"{name} must be a whole number of at least {least}, got {value!r}")
        if not is_finite_number(fps) or fps <= 0:
            raise OptionError(f"fps must be a positive number of frames per second, got {fps!r}")
        scene = renderer.scene
        if not isinstance(motion, str) or (motion != "random" and motion not in scene.sequences
                                           and recording(motion) is None):
            raise OptionError(f"motion must be 'random', one of scene {scene.name!r}'s motions "
                              f"{[m for m in available_sequences(scene) if m in scene.sequences]} or a recording "
                              f"(bvh:FILE, leap:FILE); got {motion!r}")
        self.renderer, self.motion, self.batch = renderer, motion, int(batch)
        self.spread = spread_per_dof(scene.pose_space, spread)  # steps, per DOF
        self.scales = check_scales(scales)
        self.motion_frames, self.fps = int(motion_frames), float(fps)
        self.rng = np.random.default_rng(seed)
        self._space = scene.pose_space
        self._pool = self._fixed_pool()
        self._drawn = 0  # true poses drawn from the current random motion

    def _fixed_pool(self) -> np.ndarray | None:
        """The frames true poses are drawn from, for a scripted motion or a recording (None: random motions)."""
        scene = self.renderer.scene
        source = recording(self.motion)
        if source is not None:
            convert = bvh_trajectory if source[0] == "bvh" else leap_trajectory
            return convert(scene, source[1], fps=self.fps).poses
        if self.motion in scene.sequences:
            return scripted_trajectory(scene, self.motion, fps=self.fps)
        return None

    def _true_poses(self) -> np.ndarray:
        pool = self._pool
        if pool is None:  # a fresh random motion once the last one has given motion_frames poses
            if self._drawn == 0 or self._drawn >= self.motion_frames:
                seed = int(self.rng.integers(TRAINING_SEEDS, 2**31 - 1))
                self._motion = random_trajectory(self.renderer.scene, self.motion_frames, self.fps, seed=seed)
                self._drawn = 0
            pool = self._motion
            self._drawn += self.batch
        return pool[self.rng.integers(0, len(pool), self.batch)]

    def next_batch(self) -> CorrectionBatch:
        """The next ``batch`` pairs (one renderer call for both poses of every pair)."""
        space = self._space
        true = self._true_poses()
        model = space.clip(true + perturbation(self.rng, self.spread, len(true), self.scales) * space.steps)
        images = self.renderer.render(np.concatenate([true, model]))
        correction = ((true - model) / space.steps).astype(np.float32)
        return CorrectionBatch(images[: self.batch], images[self.batch :], true, model, correction)

    def __iter__(self) -> Iterator[CorrectionBatch]:
        while True:
            yield self.next_batch()
