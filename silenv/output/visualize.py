"""Pictures of silhouettes for people: camera strips, part colours, input/model overlays, labelled views.

All functions return RGB ``uint8`` images. Overlay colours follow the paper's figures: pixels in both
the input and the model are white, input only red, model only cyan, neither black.
:class:`ComparisonView` is what people watch (report videos, the env's render): per camera the input,
the model and their overlay, with column titles, camera names, a caption line and the colour legend.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

from silenv.core.exceptions import OutputError
from silenv.output.files import atomic_path

__all__ = ["silhouette_strip", "parts_image", "overlay", "comparison_panel", "ComparisonView", "save_png", "BOTH",
           "INPUT_ONLY", "MODEL_ONLY", "LEGEND"]

BOTH = (255, 255, 255)
INPUT_ONLY = (230, 40, 40)
MODEL_ONLY = (40, 200, 230)
LEGEND = (("input and model", BOTH), ("input only", INPUT_ONLY), ("model only", MODEL_ONLY))
_GAP = 2
_GAP_COLOUR = 90


def _upscale(img: np.ndarray, scale: int) -> np.ndarray:
    if scale == 1:
        return img
    return cv2.resize(img, None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST)


def _stack(images: list[np.ndarray], axis: int) -> np.ndarray:
    """``images`` side by side (``axis`` 1) or one above the other (``axis`` 0), with a gap between them."""
    shape = list(images[0].shape)
    shape[axis] = _GAP
    gap = np.full(shape, _GAP_COLOUR, dtype=np.uint8)
    parts: list[np.ndarray] = []
    for img in images:
        parts.extend([img, gap])
    return np.concatenate(parts[:-1], axis=axis)


def _mask_rgb(mask: np.ndarray) -> np.ndarray:
    return np.repeat((mask.astype(np.uint8) * 255)[..., None], 3, axis=2)


def silhouette_strip(silhouettes: np.ndarray, scale: int = 1) -> np.ndarray:
    """Cameras ``(C, H, W)`` side by side, white on black."""
    return _stack([_upscale(_mask_rgb(s), scale) for s in silhouettes], 1)


def parts_image(parts: np.ndarray, scale: int = 1) -> np.ndarray:
    """Part ids ``(C, H, W)`` (``-1`` background) coloured per part, cameras side by side."""
    n = int(parts.max()) + 1 if parts.size else 1
    hues = (np.arange(max(n, 1)) * 180 / max(n, 1) * 7) % 180
    hsv = np.stack([hues, np.full(n, 200), np.full(n, 255)], axis=1).astype(np.uint8)[None]
    palette = np.concatenate([np.zeros((1, 3), np.uint8), cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)[0]])
    return _stack([_upscale(palette[p.astype(np.int64) + 1], scale) for p in parts], 1)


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
        _stack([_upscale(_mask_rgb(t), scale), _upscale(_mask_rgb(m), scale), _upscale(overlay(t, m), scale)], 1)
        for t, m in zip(target, model, strict=True)
    ]
    return _stack(rows, 0)


_FONT = cv2.FONT_HERSHEY_SIMPLEX
_TEXT = (235, 235, 235)
_BACKGROUND = 40
_PAD = 6
_BAND = 20  # height of a line of text


def _text_width(text: str, size: float) -> int:
    return cv2.getTextSize(text, _FONT, size, 1)[0][0]


def _put(img: np.ndarray, text: str, x: int, y_band: int, size: float = 0.45,
         colour: tuple[int, int, int] = _TEXT) -> None:
    """Text whose band (``_BAND`` high) starts at ``y_band``, left edge at ``x``."""
    cv2.putText(img, text, (x, y_band + _BAND - 6), _FONT, size, colour, 1, cv2.LINE_AA)


class ComparisonView:
    """Labelled input / model / overlay picture of every camera, drawn frame after frame on one layout.

    The titles, camera names and legend are drawn once; :meth:`draw` fills in the silhouettes and the
    caption (e.g. the frame number and its error). Cells are the silhouettes magnified ``scale`` times.
    """

    COLUMNS = ("input", "model", "overlay")

    def __init__(self, camera_names: Sequence[str], image_size: tuple[int, int], scale: int = 2):
        height, width = image_size
        self.scale = int(scale)
        self.names = list(camera_names)
        ch, cw = height * self.scale, width * self.scale
        legend_width = sum(_text_width(label, 0.4) + 34 for label, _ in LEGEND)
        inner = max(3 * cw + 2 * _GAP, legend_width)
        self._cells: list[list[tuple[int, int, int, int]]] = []
        y = 3 * _BAND  # the caption, the legend, the column titles
        for _ in self.names:
            y += _BAND
            self._cells.append([(y, y + ch, _PAD + j * (cw + _GAP), _PAD + j * (cw + _GAP) + cw) for j in range(3)])
            y += ch + _GAP
        base = np.full((y + _PAD, inner + 2 * _PAD, 3), _BACKGROUND, dtype=np.uint8)
        x = _PAD
        for label, colour in LEGEND:
            top = _BAND + 4
            cv2.rectangle(base, (x, top), (x + 11, top + 11), colour, thickness=-1)
            cv2.rectangle(base, (x, top), (x + 11, top + 11), (140, 140, 140), thickness=1)
            _put(base, label, x + 17, _BAND, size=0.4)
            x += _text_width(label, 0.4) + 34
        for j, title in enumerate(self.COLUMNS):
            _, _, x0, x1 = self._cells[0][j]
            _put(base, title, x0 + (x1 - x0 - _text_width(title, 0.45)) // 2, 2 * _BAND)
        for name, cells in zip(self.names, self._cells, strict=True):
            _put(base, f"camera {name}", _PAD, cells[0][0] - _BAND, colour=(250, 210, 90))
        self._base = base

    @property
    def shape(self) -> tuple[int, int, int]:
        """``(height, width, 3)`` of every picture drawn."""
        return self._base.shape

    def cell(self, camera: int, column: str) -> tuple[slice, slice]:
        """Where camera ``camera``'s ``column`` (input, model or overlay) sits in a picture: ``img[rows, cols]``."""
        y0, y1, x0, x1 = self._cells[camera][self.COLUMNS.index(column)]
        return slice(y0, y1), slice(x0, x1)

    def draw(self, target: np.ndarray, model: np.ndarray, caption: str = "") -> np.ndarray:
        """The picture of input and model silhouettes ``(n_cameras, H, W)``, with ``caption`` on top."""
        if target.shape != model.shape or target.shape[0] != len(self.names):
            raise ValueError(f"need input and model silhouettes of {len(self.names)} cameras of one shape, got "
                             f"{target.shape} and {model.shape}")
        img = self._base.copy()
        for cells, t, m in zip(self._cells, target, model, strict=True):
            for (y0, y1, x0, x1), picture in zip(cells, (_mask_rgb(t), _mask_rgb(m), overlay(t, m)), strict=True):
                img[y0:y1, x0:x1] = _upscale(picture, self.scale)
        if caption:
            _put(img, caption, _PAD, 0)
        return img


def save_png(path: str | Path, rgb: np.ndarray) -> None:
    """Write an RGB image whole or not at all (creates the folder)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as temp:
        if not cv2.imwrite(str(temp), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)):
            raise OutputError(f"could not write image {path}; check that its folder exists and is writable, and "
                              "that the name ends in an image extension such as .png")
