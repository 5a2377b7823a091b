"""Pictures of silhouettes for people: camera strips, part colours, and input/model overlays.

All functions return RGB ``uint8`` images. Overlay colours follow the paper's figures: pixels in both
the input and the model are white, input only red, model only cyan, neither black.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from silenv.exceptions import OutputError
from silenv.output import atomic_path

__all__ = ["silhouette_strip", "parts_image", "overlay", "comparison_panel", "save_png", "BOTH", "INPUT_ONLY",
           "MODEL_ONLY"]

BOTH = (255, 255, 255)
INPUT_ONLY = (230, 40, 40)
MODEL_ONLY = (40, 200, 230)
_GAP = 2
_GAP_COLOUR = 90


def _upscale(img: np.ndarray, scale: int) -> np.ndarray:
    if scale == 1:
        return img
    return cv2.resize(img, None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST)


def _hstack(images: list[np.ndarray]) -> np.ndarray:
    h = images[0].shape[0]
    gap = np.full((h, _GAP, 3), _GAP_COLOUR, dtype=np.uint8)
    parts: list[np.ndarray] = []
    for img in images:
        parts.extend([img, gap])
    return np.concatenate(parts[:-1], axis=1)


def _vstack(images: list[np.ndarray]) -> np.ndarray:
    w = images[0].shape[1]
    gap = np.full((_GAP, w, 3), _GAP_COLOUR, dtype=np.uint8)
    parts: list[np.ndarray] = []
    for img in images:
        parts.extend([img, gap])
    return np.concatenate(parts[:-1], axis=0)


def _mask_rgb(mask: np.ndarray) -> np.ndarray:
    return np.repeat((mask.astype(np.uint8) * 255)[..., None], 3, axis=2)


def silhouette_strip(silhouettes: np.ndarray, scale: int = 1) -> np.ndarray:
    """Cameras ``(C, H, W)`` side by side, white on black."""
    return _hstack([_upscale(_mask_rgb(s), scale) for s in silhouettes])


def parts_image(parts: np.ndarray, scale: int = 1) -> np.ndarray:
    """Part ids ``(C, H, W)`` (``-1`` background) coloured per part, cameras side by side."""
    n = int(parts.max()) + 1 if parts.size else 1
    hues = (np.arange(max(n, 1)) * 180 / max(n, 1) * 7) % 180
    hsv = np.stack([hues, np.full(n, 200), np.full(n, 255)], axis=1).astype(np.uint8)[None]
    palette = np.concatenate([np.zeros((1, 3), np.uint8), cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)[0]])
    return _hstack([_upscale(palette[p.astype(np.int64) + 1], scale) for p in parts])


def overlay(target: np.ndarray, model: np.ndarray) -> np.ndarray:
    """One camera's input and model silhouettes ``(H, W)`` in one RGB picture (colours above)."""
    img = np.zeros((*target.shape, 3), dtype=np.uint8)
    img[target & model] = BOTH
    img[target & ~model] = INPUT_ONLY
    img[~target & model] = MODEL_ONLY
    return img


def comparison_panel(target: np.ndarray, model: np.ndarray, scale: int = 2) -> np.ndarray:
    """One row per camera: input, model, overlay; as the paper shows tracking results."""
    rows = [
        _hstack([_upscale(_mask_rgb(t), scale), _upscale(_mask_rgb(m), scale), _upscale(overlay(t, m), scale)])
        for t, m in zip(target, model, strict=True)
    ]
    return _vstack(rows)


def save_png(path: str | Path, rgb: np.ndarray) -> None:
    """Write an RGB image whole or not at all (creates the folder)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as temp:
        if not cv2.imwrite(str(temp), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)):
            raise OutputError(f"could not write image {path}; check that its folder exists and is writable, and "
                              "that the name ends in an image extension such as .png")
