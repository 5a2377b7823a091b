"""Silhouette error measures between model silhouettes and a target, computed from pixel counts.

A measure prepares each target frame once (``prepare``: a :class:`~silenv.rendering.counts.Target`),
then turns per-camera :class:`~silenv.rendering.counts.PixelCounts` of model silhouettes into errors,
summed over cameras. Counts are all a measure needs, so a renderer that counts inside its kernel (the
``fast`` backend) never has to write an image; ``score`` gives the same errors from images.

- ``xor``: the number of pixels that differ (the paper's error);
- ``normalized``: ``xor`` divided by the number of target pixels (1.0 = as wrong as the target is big);
- ``iou``: ``1 - IoU`` of the union of all cameras' pixels;
- ``chamfer``: each differing pixel weighted by its distance (OpenCV distance transform) to the target's
  boundary: a model pixel outside the target by how far it is from the target, a missed target pixel by
  how deep inside the target it lies. It falls smoothly as the model approaches, where ``xor`` plateaus.
"""

from __future__ import annotations

from typing import ClassVar

import cv2
import numpy as np

from silenv.core.exceptions import InputError, OptionError
from silenv.rendering.counts import PixelCounts, Target, binary_silhouettes, count_pixels

__all__ = ["ErrorMeasure", "make_error", "available_errors"]


class ErrorMeasure:
    """A silhouette error; ``prepare(target)`` once per frame, then ``from_counts`` (or ``score`` on images).

    A measure implements :meth:`from_counts` (then renderers that count in their kernel need not draw
    images), :meth:`score` (it sees the model's silhouettes), or both. :attr:`uses_counts` tells which.
    """

    name: ClassVar[str]

    def prepare(self, target: np.ndarray) -> Target:
        """The target silhouettes ``(C, H, W)`` ready for counting."""
        return Target.of(target)

    @property
    def uses_counts(self) -> bool:
        """Whether this measure works from pixel counts alone (it overrides :meth:`from_counts`)."""
        return type(self).from_counts is not ErrorMeasure.from_counts

    def per_pixel(self, prepared: Target) -> float | None:
        """What one more differing pixel (target XOR model) adds to this measure, where the measure is that count
        scaled (an :class:`~silenv.tracking.objective.Anchor`'s weight, in pixels, is converted by it); None for
        a measure that is not (the default)."""
        return None

    def from_counts(self, counts: PixelCounts, prepared: Target) -> np.ndarray:
        """Errors ``(B,)`` from the counts of a batch of model silhouettes."""
        raise NotImplementedError(f"error measure {self.name!r} works on images: use score()")

    def score(self, models: np.ndarray, prepared: Target | np.ndarray) -> np.ndarray:
        """Errors ``(B,)`` for model silhouettes ``(B, C, H, W)`` against a prepared or a plain target."""
        if not isinstance(prepared, Target):
            prepared = self.prepare(prepared)
        if not self.uses_counts:
            raise NotImplementedError(f"error measure {type(self).__name__} implements neither from_counts() nor "
                                      "score()")
        return self.from_counts(count_pixels(models, prepared), prepared)


class XorError(ErrorMeasure):
    name = "xor"

    def per_pixel(self, prepared: Target) -> float | None:
        return 1.0

    def from_counts(self, counts: PixelCounts, prepared: Target) -> np.ndarray:
        return counts.xor.astype(np.float64)


class NormalizedError(ErrorMeasure):
    name = "normalized"

    def per_pixel(self, prepared: Target) -> float | None:
        return 1.0 / max(prepared.total_area, 1)

    def from_counts(self, counts: PixelCounts, prepared: Target) -> np.ndarray:
        return counts.xor / max(prepared.total_area, 1)


class IouError(ErrorMeasure):
    name = "iou"

    def from_counts(self, counts: PixelCounts, prepared: Target) -> np.ndarray:
        return 1.0 - counts.iou


class ChamferError(ErrorMeasure):
    name = "chamfer"

    def prepare(self, target: np.ndarray) -> Target:
        target = binary_silhouettes(target)
        outside = np.empty(target.shape, dtype=np.float32)  # distance to the nearest target pixel
        inside = np.empty(target.shape, dtype=np.float32)  # distance to the nearest background pixel
        for c, mask in enumerate(target):
            m8 = mask.astype(np.uint8)
            if m8.any():
                outside[c] = cv2.distanceTransform(1 - m8, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
            else:
                outside[c] = float(max(mask.shape))
            # beyond the image counts as background, so a target filling the image still has finite depths
            padded = cv2.distanceTransform(np.pad(m8, 1), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
            inside[c] = padded[1:-1, 1:-1]
        # a model pixel outside the target costs its distance; one inside saves the cost of missing it
        weights = np.where(target, -inside, outside)
        return Target.of(target, weights, offset=float(inside[target].sum(dtype=np.float64)))

    def from_counts(self, counts: PixelCounts, prepared: Target) -> np.ndarray:
        if counts.weighted is None:
            raise InputError("chamfer needs weighted counts: prepare the target with this measure's prepare()")
        return prepared.offset + counts.weighted.sum(axis=1)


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
        raise OptionError(f"unknown error measure {name!r}; available: {available_errors()}") from None
