"""Segmentation noise for synthetic targets, seeded, built on OpenCV morphology.

Three effects, applied per camera image in this order:

- ``boundary``: the silhouette is eroded or dilated (chosen at random) by up to this many pixels;
- ``missing_blobs``: this many elliptical holes, each ``blob_size`` times the silhouette's bounding-box
  size, are cut out where the silhouette is (as when part of the person matches the background);
- ``salt_pepper``: this fraction of all pixels is flipped.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass

import cv2
import numpy as np

from silenv.core.checks import is_number, is_whole
from silenv.core.exceptions import OptionError

__all__ = ["SegmentationNoise", "make_noise"]

_LEVELS = {
    "none": {},
    "low": {"boundary": 1, "salt_pepper": 0.002},
    "medium": {"boundary": 1, "salt_pepper": 0.01, "missing_blobs": 1},
    "high": {"boundary": 2, "salt_pepper": 0.03, "missing_blobs": 2},
}


@dataclass(frozen=True)
class SegmentationNoise:
    boundary: int = 0
    salt_pepper: float = 0.0
    missing_blobs: int = 0
    blob_size: float = 0.15

    def __post_init__(self) -> None:
        for name in ("boundary", "missing_blobs"):
            value = getattr(self, name)
            if not is_whole(value) or value < 0:
                raise OptionError(f"noise {name} must be a whole number of at least 0, got {value!r}")
        for name in ("salt_pepper", "blob_size"):
            value = getattr(self, name)
            if not is_number(value) or value != value:
                raise OptionError(f"noise {name} must be a number, got {value!r}")
        if not 0.0 <= self.salt_pepper <= 1.0:
            raise OptionError(f"noise salt_pepper is a fraction of pixels in [0, 1], got {self.salt_pepper}")
        if not 0.0 < self.blob_size <= 1.0:
            raise OptionError(f"noise blob_size is a fraction of the silhouette size in (0, 1], got {self.blob_size}")

    @property
    def active(self) -> bool:
        return bool(self.boundary or self.salt_pepper or self.missing_blobs)

    def apply(self, masks: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Noisy copy of boolean masks ``(n_cameras, H, W)``."""
        out = np.empty_like(masks, dtype=bool)
        for c, mask in enumerate(masks):
            m8 = mask.astype(np.uint8)
            if self.boundary:
                r = int(rng.integers(0, self.boundary + 1))
                if r:
                    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
                    m8 = cv2.dilate(m8, kernel) if rng.random() < 0.5 else cv2.erode(m8, kernel)
            if self.missing_blobs and m8.any():
                ys, xs = np.nonzero(m8)
                size = np.array([xs.max() - xs.min() + 1, ys.max() - ys.min() + 1], dtype=np.float64)
                for _ in range(self.missing_blobs):
                    k = int(rng.integers(len(xs)))
                    axes = np.maximum(1, np.round(size * self.blob_size / 2 * rng.uniform(0.6, 1.4, 2))).astype(int)
                    cv2.ellipse(m8, (int(xs[k]), int(ys[k])), tuple(int(a) for a in axes),
                                float(rng.uniform(0, 180)), 0, 360, 0, thickness=-1)
            out[c] = m8.astype(bool)
            if self.salt_pepper:
                out[c] ^= rng.random(mask.shape) < self.salt_pepper
        return out

    def to_dict(self) -> dict:
        return asdict(self)


def make_noise(spec: None | str | float | Mapping | SegmentationNoise) -> SegmentationNoise:
    """Noise from ``None``, a level name (none/low/medium/high), a dict of fields, or a SegmentationNoise."""
    if spec is None:
        return SegmentationNoise()
    if isinstance(spec, SegmentationNoise):
        return spec
    if isinstance(spec, str):
        if spec not in _LEVELS:
            raise OptionError(f"unknown noise level {spec!r}; use one of {list(_LEVELS)} or a dict of "
                             f"{list(SegmentationNoise.__dataclass_fields__)}")
        return SegmentationNoise(**_LEVELS[spec])  # type: ignore[arg-type]
    if isinstance(spec, Mapping):
        unknown = set(spec) - set(SegmentationNoise.__dataclass_fields__)
        if unknown:
            raise OptionError(f"unknown noise setting(s) {sorted(unknown)}; known: "
                             f"{list(SegmentationNoise.__dataclass_fields__)}")
        return SegmentationNoise(**spec)
    raise OptionError(f"noise must be None, a level name, a dict or SegmentationNoise, got {spec!r}")
