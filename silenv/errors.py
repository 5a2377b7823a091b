"""Silhouette error measures between model silhouettes and a target, vectorised over a batch.

Each measure is prepared once per target frame (``prepare``), then scores a batch of model silhouettes
``(B, n_cameras, H, W)`` against it, summing over cameras:

- ``xor``: the number of pixels that differ (the paper's error);
- ``normalized``: ``xor`` divided by the number of target pixels (1.0 = as wrong as the target is big);
- ``iou``: ``1 - IoU`` of the union of all cameras' pixels;
- ``chamfer``: each differing pixel weighted by its distance (OpenCV distance transform) to the target's
  boundary: a model pixel outside the target by how far it is from the target, a missed target pixel by
  how deep inside the target it lies. It falls smoothly as the model approaches, where ``xor`` plateaus.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any, ClassVar

import cv2
import numpy as np

__all__ = ["ErrorMeasure", "make_error", "available_errors", "xor_count", "iou"]


def xor_count(models: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Differing pixels per pose, summed over cameras: ``(B, C, H, W), (C, H, W) -> (B,)`` int64."""
    diff = np.not_equal(models, target[None])
    return np.count_nonzero(diff.reshape(diff.shape[0], -1), axis=1).astype(np.int64)


def iou(models: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Intersection over union per pose over all cameras' pixels (1.0 when both are empty).

    ``models`` is ``(B, C, H, W)``; ``target`` is one ``(C, H, W)`` for all, or ``(B, C, H, W)`` pairwise.
    """
    m = models.reshape(models.shape[0], -1)
    t = target.reshape(-1 if target.ndim == models.ndim else 1, m.shape[1])
    inter = np.count_nonzero(m & t, axis=1)
    union = np.count_nonzero(m | t, axis=1)
    return np.where(union > 0, inter / np.maximum(union, 1), 1.0)


class ErrorMeasure(ABC):
    """A silhouette error; ``prepare(target)`` once per frame, then ``score(models, prepared)``."""

    name: ClassVar[str]

    def prepare(self, target: np.ndarray) -> Any:
        return target

    @abstractmethod
    def score(self, models: np.ndarray, prepared: Any) -> np.ndarray:
        """Errors ``(B,)`` for model silhouettes ``(B, C, H, W)``."""


class XorError(ErrorMeasure):
    name = "xor"

    def score(self, models: np.ndarray, prepared: np.ndarray) -> np.ndarray:
        return xor_count(models, prepared).astype(np.float64)


class NormalizedError(ErrorMeasure):
    name = "normalized"

    def prepare(self, target: np.ndarray) -> tuple[np.ndarray, int]:
        return target, max(int(np.count_nonzero(target)), 1)

    def score(self, models: np.ndarray, prepared: tuple[np.ndarray, int]) -> np.ndarray:
        target, area = prepared
        return xor_count(models, target) / area


class IouError(ErrorMeasure):
    name = "iou"

    def score(self, models: np.ndarray, prepared: np.ndarray) -> np.ndarray:
        return 1.0 - iou(models, prepared)


class ChamferError(ErrorMeasure):
    name = "chamfer"

    def prepare(self, target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        outside = np.empty(target.shape, dtype=np.float32)  # distance to the nearest target pixel
        inside = np.empty(target.shape, dtype=np.float32)  # distance to the nearest background pixel
        for c, mask in enumerate(target):
            m8 = mask.astype(np.uint8)
            if m8.any():
                outside[c] = cv2.distanceTransform(1 - m8, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
            else:
                outside[c] = float(max(mask.shape))
            inside[c] = cv2.distanceTransform(m8, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
        return target, np.where(target, inside, outside)

    def score(self, models: np.ndarray, prepared: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
        target, weight = prepared
        diff = np.not_equal(models, target[None])
        return (diff * weight[None]).reshape(diff.shape[0], -1).sum(axis=1, dtype=np.float64)


_MEASURES: dict[str, type[ErrorMeasure]] = {c.name: c for c in (XorError, NormalizedError, IouError, ChamferError)}


def available_errors() -> list[str]:
    return sorted(_MEASURES)


def make_error(name: str | ErrorMeasure) -> ErrorMeasure:
    """An error measure by name (``xor``, ``normalized``, ``iou``, ``chamfer``) or the measure itself."""
    if isinstance(name, ErrorMeasure):
        return name
    try:
        return _MEASURES[name]()
    except KeyError:
        raise ValueError(f"unknown error measure {name!r}; available: {available_errors()}") from None
