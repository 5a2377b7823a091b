"""The objective: silhouette error of poses against the current target frame, under a render budget.

One :class:`Objective` serves one frame at a time (``set_target`` starts the next). It is the budget
clock's counter: every pose it has not seen in this frame costs one render, a pose already evaluated in
this frame (to within 1e-9 in every DOF) costs none, and asking for more renders than are left raises
:class:`BudgetExhausted` before anything is rendered. The pose a tracker carries into a new frame keeps
its silhouettes, so evaluating it again in the new frame is free too.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from silenv.errors import ErrorMeasure, iou, make_error
from silenv.rendering import Renderer

__all__ = ["Objective", "BudgetExhausted"]

_KEY_QUANTUM = 1e-9
_UNBUDGETED_CACHE = 4096  # entries kept when there is no per-frame budget to bound the cache


class BudgetExhausted(RuntimeError):
    """More renders were asked for than the frame's budget has left."""


def _key(pose: np.ndarray) -> bytes:
    return np.round(pose / _KEY_QUANTUM).astype(np.int64).tobytes()


class Objective:
    """Error of poses against a target, counting renders against ``renders_per_frame`` (None = no limit)."""

    def __init__(self, renderer: Renderer, error: str | ErrorMeasure = "xor", renders_per_frame: int | None = 150):
        if renders_per_frame is not None and int(renders_per_frame) < 1:
            raise ValueError(f"renders_per_frame must be at least 1 (or None for no limit), got {renders_per_frame}")
        self.renderer = renderer
        self.pose_space = renderer.scene.pose_space
        self.measure = make_error(error)
        self.renders_per_frame = None if renders_per_frame is None else int(renders_per_frame)
        self.target: np.ndarray | None = None
        self._prepared: Any = None
        self._cache: dict[bytes, tuple[np.ndarray, np.ndarray, float]] = {}
        self.renders_used = 0
        self.total_renders = 0
        self.evaluations = 0
        self.best_pose: np.ndarray | None = None
        self.best_error = np.inf

    # --- frames ------------------------------------------------------------------------------------------
    def set_target(self, target: np.ndarray, carry: np.ndarray | None = None) -> None:
        """Start a frame with ``target`` silhouettes ``(n_cameras, H, W)``; reset the counter and the cache.

        ``carry``: a pose evaluated in the previous frame whose silhouettes are kept (free to evaluate).
        """
        target = np.asarray(target)
        if target.shape != self.renderer.shape:
            raise ValueError(
                f"target silhouettes must have shape {self.renderer.shape} (cameras, H, W), got {target.shape}"
            )
        kept = None
        if carry is not None:
            kept = self._cache.get(_key(np.asarray(carry, dtype=np.float64)))
        self.target = target.astype(bool, copy=False)
        self._prepared = self.measure.prepare(self.target)
        self._cache = {}
        self.renders_used = 0
        self.evaluations = 0
        self.best_pose, self.best_error = None, np.inf
        if kept is not None:
            pose, sil, _ = kept
            self._store(pose[None], sil[None], self.measure.score(sil[None], self._prepared))

    @property
    def renders_left(self) -> int | None:
        return None if self.renders_per_frame is None else self.renders_per_frame - self.renders_used

    @property
    def exhausted(self) -> bool:
        return self.renders_per_frame is not None and self.renders_used >= self.renders_per_frame

    # --- evaluation --------------------------------------------------------------------------------------
    def _new_rows(self, keys: list[bytes]) -> list[int]:
        seen: set[bytes] = set()
        rows = []
        for i, k in enumerate(keys):
            if k not in self._cache and k not in seen:
                seen.add(k)
                rows.append(i)
        return rows

    def affordable(self, poses: np.ndarray) -> int:
        """How many leading poses of a batch can be evaluated with the renders left."""
        arr, _ = self.pose_space.validate(poses, check_bounds=False)
        left = self.renders_left
        if left is None:
            return arr.shape[0]
        keys = [_key(p) for p in arr]
        new = self._new_rows(keys)
        return arr.shape[0] if len(new) <= left else new[left]

    def evaluate(self, poses: np.ndarray) -> np.ndarray | float:
        """Errors of one pose (a float) or a batch ``(B,)``; renders only poses new to this frame."""
        if self.target is None:
            raise RuntimeError("no target: call set_target() before evaluate()")
        arr, single = self.pose_space.validate(poses)
        keys = [_key(p) for p in arr]
        new = self._new_rows(keys)
        left = self.renders_left
        if left is not None and len(new) > left:
            raise BudgetExhausted(
                f"this batch needs {len(new)} new renders but the frame has {left} of {self.renders_per_frame} "
                "left; evaluate fewer poses (see Objective.affordable) or wait for the next frame"
            )
        if new:
            sils = self.renderer.render(arr[new])
            errs = self.measure.score(sils, self._prepared)
            self._store(arr[new], sils, errs)
            self.renders_used += len(new)
            self.total_renders += len(new)
        self.evaluations += arr.shape[0]
        out = np.array([self._cache[k][2] for k in keys])
        return float(out[0]) if single else out

    def _store(self, poses: np.ndarray, sils: np.ndarray, errs: np.ndarray) -> None:
        if self.renders_per_frame is None and len(self._cache) + len(poses) > _UNBUDGETED_CACHE:
            best = self._cache.get(_key(self.best_pose)) if self.best_pose is not None else None
            self._cache.clear()  # no budget bounds it: forget all but the best pose
            if best is not None:
                self._cache[_key(best[0])] = best
        for p, s, e in zip(poses, sils, errs, strict=True):
            self._cache[_key(p)] = (p.copy(), s, float(e))
            if e < self.best_error:
                self.best_error, self.best_pose = float(e), p.copy()

    def silhouettes(self, pose: np.ndarray) -> np.ndarray:
        """Silhouettes ``(n_cameras, H, W)`` of a pose already evaluated in this frame."""
        try:
            return self._cache[_key(np.asarray(pose, dtype=np.float64))][1]
        except KeyError:
            raise KeyError("this pose has not been evaluated in the current frame; call evaluate() first") from None

    def iou(self, pose: np.ndarray) -> float:
        """IoU between an evaluated pose's silhouettes and the target, over all cameras."""
        return float(iou(self.silhouettes(pose)[None], self.target)[0])
