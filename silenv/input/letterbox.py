"""Letterboxing (:func:`letterbox_geometry`). Images of any size are brought to the tracking resolution
``width x height`` without distorting them: scaled to fit inside it (``cv2.INTER_AREA``, then thresholded
again at mid-grey, so a tracking pixel is the object when most of its footprint is), and centred, the
rest padded with background. Scale and padding are whole pixels, so the scale along x and y (``new_w /
src_w``, ``new_h / src_h``) can differ from the fit factor by the rounding; :func:`letterbox_camera`
uses those per-axis factors, so a calibrated camera projects onto the letterboxed image exactly where the
resized image shows the point.
"""

from __future__ import annotations

from typing import NamedTuple

import cv2
import numpy as np

from silenv.core.checks import whole
from silenv.model.cameras import Camera

__all__ = ["OBJECT_LEVEL", "Letterbox", "letterbox_geometry", "letterbox_camera", "letterbox_mask"]

OBJECT_LEVEL = 127  # grey levels above this are the object


class Letterbox(NamedTuple):
    """How an image of one size sits in another: ``scale`` fit factor, top-left padding, scaled size."""

    scale: float
    pad_x: int
    pad_y: int
    new_w: int
    new_h: int


def letterbox_geometry(src_w: int, src_h: int, width: int, height: int) -> Letterbox:
    """The largest fit of a ``src_w x src_h`` image inside ``width x height``, centred (whole pixels)."""
    src_w, src_h = whole(src_w, "source width", 1), whole(src_h, "source height", 1)
    width, height = whole(width, "width", 1), whole(height, "height", 1)
    scale = min(width / src_w, height / src_h)
    new_w = min(width, max(1, round(src_w * scale)))
    new_h = min(height, max(1, round(src_h * scale)))
    return Letterbox(scale, (width - new_w) // 2, (height - new_h) // 2, new_w, new_h)


def letterbox_camera(camera: Camera, width: int, height: int) -> Camera:
    """``camera`` (calibrated at its own ``width x height``) for its images letterboxed to ``width x height``.

    Pixel centres map as ``cv2.resize`` maps them, ``u' = (u + 0.5) * new_w / src_w - 0.5 + pad_x`` (and
    likewise ``v'``), which is a matrix applied to ``K``; distortion acts before ``K`` and stays as it is.
    """
    box = letterbox_geometry(camera.width, camera.height, width, height)
    sx, sy = box.new_w / camera.width, box.new_h / camera.height
    to_box = np.array([[sx, 0.0, 0.5 * sx - 0.5 + box.pad_x], [0.0, sy, 0.5 * sy - 0.5 + box.pad_y], [0.0, 0.0, 1.0]])
    return Camera(camera.name, to_box @ camera.K, camera.R, camera.t, width, height, camera.dist)


def letterbox_mask(image: np.ndarray, width: int, height: int) -> np.ndarray:
    """A bool ``(height, width)`` mask of a grey ``uint8`` or bool image: thresholded, fitted, padded."""
    grey = image.astype(np.uint8) * 255 if image.dtype == bool else image
    src_h, src_w = grey.shape
    box = letterbox_geometry(src_w, src_h, width, height)
    binary = np.where(grey > OBJECT_LEVEL, np.uint8(255), np.uint8(0))
    if (box.new_w, box.new_h) != (src_w, src_h):
        binary = cv2.resize(binary, (box.new_w, box.new_h), interpolation=cv2.INTER_AREA)
    out = np.zeros((height, width), dtype=bool)
    out[box.pad_y:box.pad_y + box.new_h, box.pad_x:box.pad_x + box.new_w] = binary > OBJECT_LEVEL
    return out
