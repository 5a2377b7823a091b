"""Pixel counts of model silhouettes against a target: the contract between renderers and error measures.

A renderer turns a batch of poses into :class:`PixelCounts` against a prepared :class:`Target` (model
pixels and model-and-target pixels per pose and camera, and a weighted sum for weighted measures);
every error measure (:mod:`silenv.tracking.measures`) is computed from them, so a renderer that counts
inside its kernel (the ``fast`` backend) never has to write an image. :func:`count_pixels` gives the
same counts from images.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from silenv.core.exceptions import InputError

__all__ = ["Target", "PixelCounts", "count_pixels", "binary_silhouettes", "xor_count", "iou", "xor_from_counts",
           "iou_from_counts"]


def xor_from_counts(target_area: ArrayLike, area: ArrayLike, inter: ArrayLike) -> np.ndarray:
    """Differing pixels from the target's pixels, the model's pixels and their overlap (the one definition).

    Arrays and numbers are used as they are (this is every search's inner loop), anything else through
    ``np.asarray``.
    """
    def arr(v: ArrayLike) -> Any:
        return v if isinstance(v, (np.ndarray, int, np.integer)) else np.asarray(v)

    return arr(target_area) + arr(area) - 2 * arr(inter)


def iou_from_counts(target_area: ArrayLike, area: ArrayLike, inter: ArrayLike) -> np.ndarray:
    """Intersection over union from the same counts; 1.0 when model and target are both empty."""
    inter = np.asarray(inter)
    union = np.asarray(target_area) + np.asarray(area) - inter
    return np.where(union > 0, inter / np.maximum(union, 1), 1.0)


def xor_count(models: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Differing pixels per pose, summed over cameras: ``(B, C, H, W), (C, H, W) -> (B,)`` int64."""
    m = models.reshape(models.shape[0], -1)
    t = target.reshape(1, -1)
    return xor_from_counts(np.count_nonzero(t), np.count_nonzero(m, axis=1), np.count_nonzero(m & t, axis=1))


def iou(models: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Intersection over union per pose over all cameras' pixels (1.0 when both are empty).

    ``models`` is ``(B, C, H, W)``; ``target`` is one ``(C, H, W)`` for all, or ``(B, C, H, W)`` pairwise.
    """
    m = models.reshape(models.shape[0], -1)
    t = target.reshape(-1 if target.ndim == models.ndim else 1, m.shape[1])
    return iou_from_counts(np.count_nonzero(t, axis=1), np.count_nonzero(m, axis=1), np.count_nonzero(m & t, axis=1))


@dataclass(frozen=True)
class Target:
    """A target frame prepared for counting: its silhouettes and, for weighted measures, a weight map.

    ``mask`` ``(C, H, W)`` bool; ``area`` ``(C,)`` its pixels per camera; ``weights`` ``(C, H, W)``
    float32 or None: summed over the model's pixels into :attr:`PixelCounts.weighted`; ``offset`` is a
    constant of the measure (e.g. the cost of a model that covers nothing).
    """

    mask: np.ndarray
    area: np.ndarray
    weights: np.ndarray | None = None
    offset: float = 0.0

    @cached_property
    def total_area(self) -> int:
        """Target pixels over all cameras."""
        return int(self.area.sum())

    @cached_property
    def box(self) -> np.ndarray:
        """Per camera the rows and columns its target pixels span, ``(C, 4)`` int64: first row, last row, first
        column, last column (first > last where a camera's target is empty)."""
        out = np.empty((self.mask.shape[0], 4), dtype=np.int64)
        for c, image in enumerate(self.mask):
            rows, cols = np.flatnonzero(image.any(axis=1)), np.flatnonzero(image.any(axis=0))
            out[c] = (rows[0], rows[-1], cols[0], cols[-1]) if rows.size else (image.shape[0], -1, image.shape[1], -1)
        return out

    @cached_property
    def mask_bytes(self) -> np.ndarray:
        """:attr:`mask` viewed as ``uint8`` 0/1, as compiled kernels read it."""
        return self.mask.view(np.uint8)

    def __post_init__(self) -> None:
        if not isinstance(self.mask, np.ndarray) or self.mask.dtype != bool or self.mask.ndim != 3:
            raise InputError(f"a Target's mask must be a bool array (cameras, H, W), got "
                             f"{getattr(self.mask, 'dtype', type(self.mask))} {np.shape(self.mask)}; build one "
                             "with Target.of(mask) or ErrorMeasure.prepare(mask)")
        if not self.mask.flags.c_contiguous:
            raise InputError("a Target's mask must be C-contiguous; build one with Target.of(mask)")
        if np.shape(self.area) != self.mask.shape[:1]:
            raise InputError(f"a Target's area must hold one count per camera, shape {self.mask.shape[:1]}")
        if self.weights is not None and (self.weights.shape != self.mask.shape or self.weights.dtype != np.float32
                                         or not self.weights.flags.c_contiguous):
            raise InputError(f"a Target's weights must be a C-contiguous float32 array of the mask's shape "
                             f"{self.mask.shape}, got {self.weights.dtype} {self.weights.shape}")

    @classmethod
    def of(cls, mask: np.ndarray, weights: np.ndarray | None = None, offset: float = 0.0) -> Target:
        """A target from silhouettes ``(C, H, W)`` (anything non-zero is foreground) and optional weights."""
        mask = np.ascontiguousarray(binary_silhouettes(mask))
        if mask.ndim != 3:
            raise InputError(f"target silhouettes must be (cameras, H, W), got shape {mask.shape}")
        area = np.count_nonzero(mask.reshape(mask.shape[0], -1), axis=1).astype(np.int64)
        if weights is not None:
            weights = np.ascontiguousarray(weights, dtype=np.float32)
        return cls(mask, area, weights, float(offset))


class PixelCounts:
    """Per pose and camera ``(B, C)``: model pixels ``area``, model-and-target pixels ``inter``, and
    ``weighted``, the target's weights summed over model pixels (None for a target without weights).

    A plain class with its totals summed once when made: measures read them for every batch a search
    asks about, so this sits on the hottest path of tracking.
    """

    __slots__ = ("area", "inter", "target_area", "weighted", "total_area", "total_inter", "_target_total")

    def __init__(self, area: np.ndarray, inter: np.ndarray, target_area: np.ndarray,
                 weighted: np.ndarray | None = None):
        self.area, self.inter, self.target_area, self.weighted = area, inter, target_area, weighted
        self.total_area: np.ndarray = area.sum(axis=1)  # model pixels per pose, all cameras, (B,)
        self.total_inter: np.ndarray = inter.sum(axis=1)  # model-and-target pixels per pose, all cameras, (B,)
        self._target_total = int(target_area.sum())

    @classmethod
    def of_pairs(cls, counts: np.ndarray, target: Target, weighted: np.ndarray | None = None) -> PixelCounts:
        """Counts from one ``(B, C, 2)`` array of (model pixels, model-and-target pixels) per pose and camera,
        as a renderer's kernel writes them, summed over cameras in one pass."""
        out = cls.__new__(cls)
        totals = counts.sum(axis=1)
        out.area, out.inter, out.target_area, out.weighted = counts[..., 0], counts[..., 1], target.area, weighted
        out.total_area, out.total_inter, out._target_total = totals[:, 0], totals[:, 1], target.total_area
        return out

    @property
    def xor(self) -> np.ndarray:
        """Differing pixels per pose, summed over cameras, ``(B,)`` int64."""
        return xor_from_counts(self._target_total, self.total_area, self.total_inter)

    @property
    def iou(self) -> np.ndarray:
        """IoU per pose over all cameras' pixels ``(B,)`` (1.0 when model and target are both empty)."""
        return iou_from_counts(self._target_total, self.total_area, self.total_inter)


def binary_silhouettes(silhouettes: np.ndarray, what: str = "target silhouettes") -> np.ndarray:
    """``silhouettes`` as bool, if they are binary (bool, 0/1 or 0/255); anything else is refused.

    Masks of other values (0..255 grey levels, 0.5, NaN, -1) would be foreground wherever they are
    non-zero, which silently changes what is tracked.
    """
    arr = np.asarray(silhouettes)
    if arr.dtype == bool:
        return arr
    if not np.issubdtype(arr.dtype, np.number):
        raise InputError(f"{what} must be binary (bool, 0/1 or 0/255), got an array of {arr.dtype}")
    values = np.unique(arr)
    if np.all(np.isin(values, (0, 1))) or np.all(np.isin(values, (0, 255))):
        return arr != 0
    shown = ", ".join(f"{v:g}" for v in values[:6]) + (", ..." if values.size > 6 else "")
    raise InputError(f"{what} must be binary (bool, 0/1 or 0/255), got values {shown}; threshold them first, e.g. "
                     "mask > 127")


def count_pixels(models: np.ndarray, target: Target) -> PixelCounts:
    """The counts of model silhouettes ``(B, C, H, W)`` against ``target``, from the images (numpy)."""
    models = np.asarray(models, dtype=bool)
    b, c = models.shape[:2]
    flat = models.reshape(b, c, -1)
    area = np.count_nonzero(flat, axis=2).astype(np.int64)
    inter = np.count_nonzero(flat & target.mask.reshape(1, c, -1), axis=2).astype(np.int64)
    weighted = None
    if target.weights is not None:
        weighted = (flat * target.weights.reshape(1, c, -1)).sum(axis=2, dtype=np.float64)
    return PixelCounts(area, inter, target.area, weighted)
