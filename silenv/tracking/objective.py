"""The objective: silhouette error of poses against the current target frame, under a render budget.

One :class:`Objective` serves one frame at a time (``set_target`` starts the next). It is the budget
clock's counter: every pose it has not seen in this frame costs one render, a pose already evaluated in
this frame (to within 1e-9 in every DOF) costs none, and asking for more renders than are left raises
:class:`BudgetExhausted` before anything is rendered. The pose a tracker carries into a new frame is
free to evaluate in the new frame too.

What it keeps per evaluated pose is the error and the pixel counts (model pixels, overlap with the
target), from which IoU and the XOR count follow; silhouette images are kept only for poses evaluated
with ``keep_silhouettes=True`` (a few per frame). :meth:`silhouettes` of any other pose evaluated in
the frame draws it again, which costs time but no budget.

A frame may be given an :class:`Anchor` (a Gaussian prior on the pose, such as a network's guess from the target
silhouettes: :mod:`silenv.learning.anchor`): each pose's error is then its measure plus the anchor's cost, so
every search, the best pose and the frame's recorded error rank by both; :meth:`pixel_error` and :meth:`iou`
stay the silhouettes' own.
"""

from __future__ import annotations

import itertools
from typing import NamedTuple

import numpy as np

from silenv.core.checks import is_finite_number, is_whole
from silenv.core.exceptions import BudgetExhausted, InputError, OptionError, UsageError
from silenv.core.limits import MAX_RENDERS_PER_FRAME
from silenv.rendering import Renderer
from silenv.rendering.counts import Target, binary_silhouettes, iou_from_counts, xor_from_counts
from silenv.tracking.measures import ErrorMeasure, make_error

__all__ = ["Objective", "BudgetExhausted", "Anchor"]

_KEY_QUANTUM = 1e-9
_UNBUDGETED_CACHE = 4096  # entries kept when there is no per-frame budget to bound the cache
_KEPT_IMAGES = 8  # silhouette images kept per frame, most recent first


class _Batch(NamedTuple):
    """One rendered batch, as the cache holds it: each entry is a batch and a row, so a batch of 64 poses is
    remembered by 64 dictionary entries and no per-pose arrays (the cost of a population search's bookkeeping)."""

    poses: np.ndarray  # (B, n_dof), read-only
    errors: np.ndarray  # (B,)
    area: np.ndarray  # (B, C) model pixels per camera
    inter: np.ndarray  # (B, C) model-and-target pixels per camera


def _keys(poses: np.ndarray) -> list[bytes]:
    raw = np.rint(poses * (1.0 / _KEY_QUANTUM)).astype(np.int64).tobytes()
    width = 8 * poses.shape[1]
    return [raw[i : i + width] for i in range(0, len(raw), width)]


class Anchor(NamedTuple):
    """A Gaussian prior on one frame's pose: a pose costs ``weight * sum(((pose - mean) / spread) ** 2)`` pixels on top
    of its error (an :class:`Objective` converts them to its measure where that is a count of pixels scaled:
    ``ErrorMeasure.per_pixel``; ``normalized`` divides by the target's area). A DOF whose spread is infinite is not
    anchored."""

    mean: np.ndarray  # (n_dof,)
    spread: np.ndarray  # (n_dof,), positive; inf: not anchored
    weight: float = 1.0
    tail: float = np.inf  # inf: Gaussian; else each DOF's term is tail * log(1 + z ** 2 / tail) (see cost)

    def cost(self, poses: np.ndarray) -> np.ndarray:
        """The anchor's cost of each of ``poses`` ``(B, n_dof)``: ``(B,)``. With a finite ``tail`` each DOF's
        ``z ** 2`` (its distance in spreads, squared) becomes ``tail * log(1 + z ** 2 / tail)``: the same near the
        guess, but a pull that fades beyond about ``sqrt(tail)`` spreads (a Student-t's shape), so that silhouettes
        the guess does not fit (a pose far from any it was trained on) can overrule it."""
        z2 = ((poses - self.mean) / self.spread) ** 2
        if np.isinf(self.tail):
            return self.weight * z2.sum(axis=1)
        return self.weight * (self.tail * np.log1p(z2 / self.tail)).sum(axis=1)

    def checked(self, n_dof: int) -> Anchor:
        """This anchor as float arrays; OptionError for shapes other than ``(n_dof,)``, a mean that is not finite, a
        spread that is not positive, or a weight that is negative or not finite."""
        mean, spread = np.array(self.mean, dtype=np.float64), np.array(self.spread, dtype=np.float64)  # copies
        if mean.shape != (n_dof,) or spread.shape != (n_dof,):
            raise OptionError(f"an anchor's mean and spread are one value per DOF, shape ({n_dof},); got "
                              f"{mean.shape} and {spread.shape}")
        if not np.all(np.isfinite(mean)) or not np.all(spread > 0):
            raise OptionError("an anchor's mean must be finite and its spread positive (inf: that DOF is not "
                              "anchored)")
        if not is_finite_number(self.weight) or self.weight < 0:
            raise OptionError(f"an anchor's weight must be a finite number of at least 0, got {self.weight!r}")
        if not (is_finite_number(self.tail) or self.tail == np.inf) or self.tail <= 0:
            raise OptionError(f"an anchor's tail must be a positive number or inf (Gaussian), got {self.tail!r}")
        mean.flags.writeable = spread.flags.writeable = False  # the frame's cached errors were scored with them
        return Anchor(mean, spread, float(self.weight), float(self.tail))


class Objective:
    """Error of poses against a target, counting renders against ``renders_per_frame`` (None = no limit)."""

    def __init__(self, renderer: Renderer, error: str | ErrorMeasure = "xor", renders_per_frame: int | None = 150):
        if renders_per_frame is not None and (
                not is_whole(renders_per_frame)
                or not 1 <= renders_per_frame <= MAX_RENDERS_PER_FRAME):
            raise OptionError(f"renders_per_frame must be a whole number from 1 to {MAX_RENDERS_PER_FRAME:,} (or None "
                              f"for no limit), got {renders_per_frame!r}")
        self.renderer = renderer
        self.pose_space = renderer.scene.pose_space
        self.measure = make_error(error)
        self.renders_per_frame = None if renders_per_frame is None else int(renders_per_frame)
        self._target: np.ndarray | None = None
        self._prepared_target: Target | None = None
        self._target_area = 0
        # key -> (the batch it was rendered in, its row)
        self._cache: dict[bytes, tuple[_Batch, int]] = {}
        self._images: dict[bytes, np.ndarray] = {}
        self.renders_used = 0
        self._granted = 0  # renders added to this frame's budget by grant()
        self.total_renders = 0
        self.evaluations = 0
        self.best_pose: np.ndarray | None = None
        self.best_error = np.inf
        self._best_key: bytes | None = None
        self._last_lookup: tuple[bytes, bytes] = (b"", b"")
        self._geometry = renderer.scene.shape.version  # what the cached errors were rendered with
        self.anchor: Anchor | None = None  # this frame's (set_target)

    # --- frames ------------------------------------------------------------------------------------------
    def set_target(self, target: np.ndarray, carry: np.ndarray | None = None, anchor: Anchor | None = None) -> None:
        """Start a frame with ``target`` silhouettes ``(n_cameras, H, W)``; reset the counter and the cache.

        ``carry``: a pose evaluated in the previous frame; it is evaluated against the new target at no
        cost to the budget. ``anchor``: this frame's :class:`Anchor` (None: none), added to every error;
        :attr:`anchor` holds it with its weight in the measure's units. OptionError for an anchor under a measure
        that is not a count of pixels (``iou``, ``chamfer``).
        """
        target = self.check_target(target)
        carried = None
        if carry is not None:
            carry = np.asarray(carry, dtype=np.float64)
            if _keys(carry[None])[0] in self._cache:
                carried = carry
        checked = None if anchor is None else Anchor(*anchor).checked(self.pose_space.n_dof)
        binary = binary_silhouettes(target)
        prepared = self.measure.prepare(binary)
        per_pixel = None if checked is None else self.measure.per_pixel(prepared)
        if checked is not None and per_pixel is None:  # refused before anything changes: the frame stays as it was
            raise OptionError(f"an anchor's weight is in pixels and error measure {self.measure.name!r} is not a "
                              "count of them: anchor runs whose error is xor or normalized")
        self._target, self._prepared_target = binary, prepared
        self.anchor = None if checked is None or per_pixel is None else checked._replace(
            weight=checked.weight * per_pixel)  # in the measure's units
        self._target_area = self._prepared_target.total_area
        self._geometry = self.renderer.scene.shape.version
        self._cache = {}
        self._images = {}
        self.renders_used = 0
        self._granted = 0
        self.evaluations = 0
        self.best_pose, self.best_error, self._best_key = None, np.inf, None
        if carried is not None:
            self._render(carried[None].copy(), _keys(carried[None]), False)

    def check_target(self, target: np.ndarray) -> np.ndarray:
        """``target`` as an array; InputError where it is not ``(n_cameras, H, W)`` silhouettes for this renderer
        (:meth:`set_target` then also refuses values that are not binary)."""
        target = np.asarray(target)
        if target.shape != self.renderer.image_shape:
            raise InputError(
                f"target silhouettes must have shape {self.renderer.image_shape} (cameras, H, W), got {target.shape}"
            )
        return target

    @property
    def target(self) -> np.ndarray:
        """The current frame's target silhouettes ``(n_cameras, H, W)``."""
        if self._target is None:
            raise UsageError("no target: call set_target() first")
        return self._target

    @property
    def _prepared(self) -> Target:
        if self._prepared_target is None:
            raise UsageError("no target: call set_target() first")
        return self._prepared_target

    @property
    def empty_cameras(self) -> list[int]:
        """Cameras whose current target silhouette is empty (the object is out of their view)."""
        return [int(c) for c in np.flatnonzero(self._prepared.area == 0)]

    def grant(self, renders: int) -> None:
        """Raise this frame's budget by ``renders`` (until the next :meth:`set_target`)."""
        if not is_whole(renders) or renders < 0:
            raise OptionError(f"extra renders must be a whole number of at least 0, got {renders!r}")
        self._granted += int(renders)

    @property
    def frame_budget(self) -> int | None:
        """Renders this frame may use: ``renders_per_frame`` plus any granted (None: no limit)."""
        return None if self.renders_per_frame is None else self.renders_per_frame + self._granted

    @property
    def renders_left(self) -> int | None:
        budget = self.frame_budget
        return None if budget is None else budget - self.renders_used

    @property
    def renders_left_fraction(self) -> float:
        """The share of the frame's renders still left (1.0 without a budget)."""
        budget = self.frame_budget
        if budget is None:
            return 1.0
        return (budget - self.renders_used) / budget

    @property
    def exhausted(self) -> bool:
        budget = self.frame_budget
        return budget is not None and self.renders_used >= budget

    # --- evaluation --------------------------------------------------------------------------------------
    def _new_rows(self, keys: list[bytes]) -> list[int]:
        cache = self._cache
        rows = [i for i, k in enumerate(keys) if k not in cache]
        if len(rows) > 1 and len({keys[i] for i in rows}) < len(rows):  # a pose repeated within the batch
            seen: set[bytes] = set()
            rows = [i for i in rows if not (keys[i] in seen or seen.add(keys[i]))]  # type: ignore[func-returns-value]
        return rows

    def _affordable(self, new: list[int], n: int) -> int:
        if self.renders_per_frame is None:
            return n
        left = self.renders_per_frame + self._granted - self.renders_used
        return n if len(new) <= left else new[left]

    def affordable(self, poses: np.ndarray) -> int:
        """How many leading poses of a batch can be evaluated with the renders left."""
        arr, _ = self.pose_space.validate(poses, check_bounds=False)
        keys = _keys(arr)
        return self._affordable(self._new_rows(keys), len(keys))

    def evaluate(self, poses: np.ndarray, keep_silhouettes: bool = False) -> np.ndarray | float:
        """Errors of one pose (a float) or a batch ``(B,)``; renders only poses new to this frame.

        ``keep_silhouettes``: keep the poses' images for :meth:`silhouettes` (the env's observations).
        """
        arr, single, keys, new = self._prepare_batch(poses)
        left = self.renders_left
        if left is not None and len(new) > left:
            raise BudgetExhausted(
                f"this batch needs {len(new)} new renders but the frame has {left} of {self.frame_budget} "
                "left; evaluate fewer poses (see Objective.affordable) or wait for the next frame"
            )
        out = self._finish(arr, keys, new, keep_silhouettes)
        return float(out[0]) if single else out

    def evaluate_affordable(self, poses: np.ndarray) -> np.ndarray:
        """Errors of the leading poses of a batch that the renders left pay for (maybe none): ``(n,)``.

        Every search's inner loop: written as one function, with the common case (no pose repeated within the
        batch, no images to keep) taking no detour.
        """
        arr, _, keys, new = self._prepare_batch(poses)
        n = self._affordable(new, len(keys))
        if n < len(keys):
            arr, keys, new = arr[:n], keys[:n], [i for i in new if i < n]
        return self._finish(arr, keys, new, False)

    def evaluate_affordable_by_chain(self, poses: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """:meth:`evaluate_affordable`, and each evaluated pose's differing pixels (target XOR model) by
        kinematic chain, ``(n, n_chains + 1)`` (the pose space's chains; the last column is what falls to no
        chain): a model pixel outside the target counts for the lowest-numbered chain that covers it, a target
        pixel that no part covers for the chain nearest to it (see :meth:`Renderer.count_groups_valid`).

        Budget and cache as :meth:`evaluate_affordable` (the poses seen before in this frame cost no render but
        are drawn again for their split). None in place of the split where the renderer cannot count by group
        or the error measure needs the images; the errors are then those of :meth:`evaluate_affordable`. In a frame
        with an :class:`Anchor` the errors include its cost and the split does not: it stays a count of pixels,
        which the anchor's cost is not.
        """
        if not (self.renderer.counts_groups and self.measure.uses_counts):
            return self.evaluate_affordable(poses), None
        arr, _, keys, new = self._prepare_batch(poses)
        n = self._affordable(new, len(keys))
        arr, keys, new = arr[:n], keys[:n], [i for i in new if i < n]
        scene = self.renderer.scene
        prepared = self._prepared
        counts, by_chain = self.renderer.count_groups_valid(arr, prepared, scene.part_chain,
                                                            len(scene.pose_space.chains))
        errors = self._anchored(self.measure.from_counts(counts, prepared), arr)
        if new:
            self._trim_unbudgeted(keys, len(new))
            rows = np.asarray(new)
            self._store(arr[rows], [keys[i] for i in new], errors[rows], counts.area[rows], counts.inter[rows])
            self.renders_used += len(new)
            self.total_renders += len(new)
        self.evaluations += n
        return errors, by_chain

    def _prepare_batch(self, poses: np.ndarray) -> tuple[np.ndarray, bool, list[bytes], list[int]]:
        if self._target is None:
            raise UsageError("no target: call set_target() before evaluate()")
        if self._geometry != self.renderer.scene.shape.version:  # the model changed shape within the frame
            self._cache, self._images = {}, {}
            self.best_pose, self.best_error, self._best_key = None, np.inf, None
            self._geometry = self.renderer.scene.shape.version
        arr, single = self.pose_space.validate(poses)
        keys = _keys(arr)
        return arr, single, keys, self._new_rows(keys)

    def _trim_unbudgeted(self, keys: list[bytes], new: int) -> None:
        if self.renders_per_frame is None and len(self._cache) + new > _UNBUDGETED_CACHE:
            # no budget bounds the cache: forget all but the best pose and this batch's revisits
            kept = {*keys, self._best_key}
            self._cache = {k: v for k, v in self._cache.items() if k in kept}

    def _finish(self, arr: np.ndarray, keys: list[bytes], new: list[int], keep: bool) -> np.ndarray:
        self._trim_unbudgeted(keys, len(new))
        errors = None
        if new:
            if len(new) == len(keys):
                errors = self._render(arr.copy(), keys, keep)  # our own copy: its rows are kept
            else:
                self._render(arr[new], [keys[i] for i in new], keep)
            self.renders_used += len(new)
            self.total_renders += len(new)
        if keep:
            for k, p in zip(keys, arr, strict=True):
                if k not in self._images:
                    self._keep_image(k, self.renderer.render(p))
        self.evaluations += len(keys)
        if errors is not None:  # every pose was new: their errors are the batch's
            return errors.copy()
        cache = self._cache
        return np.array([float(batch.errors[row]) for batch, row in map(cache.__getitem__, keys)])

    def _anchored(self, errors: np.ndarray, poses: np.ndarray) -> np.ndarray:
        """The measure's ``errors`` of ``poses`` as float64, plus the frame's anchor's cost where it has one: the
        error every search ranks by."""
        errors = np.asarray(errors, dtype=np.float64)
        return errors if self.anchor is None else errors + self.anchor.cost(poses)

    def _render(self, poses: np.ndarray, keys: list[bytes], keep: bool) -> np.ndarray:
        """Render and score validated poses (not counted here), remember them, and return their errors."""
        measure, prepared = self.measure, self._prepared
        counts, images = self.renderer.count_valid(poses, prepared, images=keep or not measure.uses_counts)
        if measure.uses_counts:
            errors = measure.from_counts(counts, prepared)
        else:  # a measure that needs the silhouettes themselves
            assert images is not None
            errors = measure.score(images, prepared)
        errors = self._anchored(errors, poses)
        self._store(poses, keys, errors, counts.area, counts.inter)
        if images is not None and keep:
            for i, k in enumerate(keys):
                self._keep_image(k, images[i])
        return errors

    def _store(self, poses: np.ndarray, keys: list[bytes], errors: np.ndarray, area: np.ndarray,
               inter: np.ndarray) -> None:
        """Remember rendered poses (``poses`` becomes read-only: its rows are kept) and the best of them."""
        poses.flags.writeable = False  # the cache and best_pose hold its rows: nobody may change them
        batch = _Batch(poses, errors, area, inter)
        self._cache.update(zip(keys, zip(itertools.repeat(batch), range(len(keys))), strict=True))
        i = int(errors.argmin())
        if errors[i] < self.best_error:
            self.best_error, self.best_pose, self._best_key = float(errors[i]), poses[i], keys[i]

    def _keep_image(self, key: bytes, image: np.ndarray) -> None:
        self._images[key] = image
        if len(self._images) > _KEPT_IMAGES:
            del self._images[next(iter(self._images))]

    # --- what is known of evaluated poses ----------------------------------------------------------------
    def _entry(self, pose: np.ndarray) -> tuple[bytes, tuple[np.ndarray, float, np.ndarray, np.ndarray]]:
        """The cache key of an evaluated pose, and its (pose, error, area per camera, overlap per camera)."""
        key, (batch, row) = self._lookup(pose)
        return key, (batch.poses[row], float(batch.errors[row]), batch.area[row], batch.inter[row])

    def _lookup(self, pose: np.ndarray) -> tuple[bytes, tuple[_Batch, int]]:
        pose = np.asarray(pose, dtype=np.float64)
        raw = pose.tobytes()
        if raw != self._last_lookup[0]:  # callers ask about one pose several times in a row
            self._last_lookup = (raw, _keys(pose[None])[0])
        key = self._last_lookup[1]
        try:
            return key, self._cache[key]
        except KeyError:
            raise UsageError("this pose has not been evaluated in the current frame; call evaluate() first") from None

    def silhouettes(self, pose: np.ndarray) -> np.ndarray:
        """Silhouettes ``(n_cameras, H, W)`` of a pose already evaluated in this frame (drawn again if not kept)."""
        key, (stored, *_) = self._entry(pose)
        if key not in self._images:
            self._keep_image(key, self.renderer.render(stored))
        return self._images[key]

    def iou(self, pose: np.ndarray) -> float:
        """IoU between an evaluated pose's silhouettes and the target, over all cameras."""
        _, (_, _, area, inter) = self._entry(pose)
        return float(iou_from_counts(self._target_area, int(area.sum()), int(inter.sum())))

    def camera_ious(self, pose: np.ndarray) -> np.ndarray:
        """IoU per camera ``(n_cameras,)`` of an evaluated pose, from its counts (no image is drawn)."""
        _, (_, _, area, inter) = self._entry(pose)
        return iou_from_counts(self._prepared.area, area, inter)

    def pixel_error(self, pose: np.ndarray) -> int:
        """Pixels where an evaluated pose's silhouettes and the target differ, summed over cameras."""
        _, (_, _, area, inter) = self._entry(pose)
        return int(xor_from_counts(self._target_area, int(area.sum()), int(inter.sum())))
