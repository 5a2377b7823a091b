"""Segmentation of colour video into masks: a background subtractor (MOG2 or KNN)
per frame, at the video's own resolution, keeping only certain foreground (shadows are dropped), cleaned
by a morphological opening (removes specks) then closing (fills small gaps), of which only the largest
connected blob is kept, then letterboxed as above. Background subtraction needs the background: the first
``warmup`` frames should show the scene without the object. What it cannot do: find an object that stops
moving for long (it fades into the background over about ``history`` frames), or one whose colour
matches the background behind it.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterable, Iterator, Sequence

import cv2
import numpy as np

from silenv.core.checks import is_number, whole
from silenv.core.exceptions import InputError, OptionError

__all__ = ["SEGMENT_OPTIONS", "segment_frames"]

SEGMENT_OPTIONS = ("method", "history", "threshold", "open_px", "close_px", "min_area", "warmup", "learning_rate")


def _subtractor(method: str, history: int, threshold: float | None) -> cv2.BackgroundSubtractor:
    if method == "mog2":
        return cv2.createBackgroundSubtractorMOG2(history, 16.0 if threshold is None else threshold, True)
    return cv2.createBackgroundSubtractorKNN(history, 400.0 if threshold is None else threshold, True)


def _largest_blob(mask: np.ndarray, min_area: int) -> np.ndarray:
    count, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    if count < 2:
        return np.zeros(mask.shape, dtype=bool)
    best = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    if stats[best, cv2.CC_STAT_AREA] < min_area:
        return np.zeros(mask.shape, dtype=bool)
    return labels == best


def segment_frames(frames: Iterable[np.ndarray], method: str = "mog2", history: int = 500,
                   threshold: float | None = None, open_px: int = 3, close_px: int = 5, min_area: int = 50,
                   warmup: int = 10, learning_rate: float | None = None) -> Iterator[np.ndarray]:
    """Bool foreground masks ``(H, W)``, one per colour (BGR) or grey ``uint8`` frame, by background subtraction.

    - ``method``: ``"mog2"`` (``cv2.createBackgroundSubtractorMOG2``) or ``"knn"``
      (``createBackgroundSubtractorKNN``), both with shadow detection: only certain foreground (255) is
      kept, shadows (127) are background. ``threshold`` is MOG2's ``varThreshold`` (default 16) or KNN's
      ``dist2Threshold`` (default 400); ``history`` the number of frames the model remembers.
    - Warm-up: the first ``warmup`` frames (at least 1) are read ahead and learned as the background, at
      OpenCV's automatic rate ``1 / min(2 * frames seen, history)`` (which falls as they add up so that
      none dominates), before anything is segmented; then segmentation starts again from the
      first frame, so every frame gets a mask and the first ones are judged against the learned
      background (the warm-up frames should show the scene without the object: what they show is
      background). Afterwards the model keeps learning at ``learning_rate`` per frame (default
      ``1 / history``; 0 freezes MOG2's model, while KNN needs a positive rate: OpenCV's KNN breaks at 0).
    - Cleaning: an opening with an elliptical kernel ``open_px`` pixels across, then a closing
      ``close_px`` across (0 skips either), in the frames' own pixels; then only the largest 8-connected
      blob is kept, and none (an empty mask) if it is smaller than ``min_area`` pixels.

    The options are checked at the call (OptionError); frames are read and checked as masks are asked for
    (InputError for a frame that is not a ``uint8`` image, or not of the first frame's size).
    """
    if method not in ("mog2", "knn"):
        raise OptionError(f"segmentation method must be 'mog2' or 'knn', got {method!r}")
    history = whole(history, "segmentation history", 1)
    open_px, close_px = whole(open_px, "open_px", 0), whole(close_px, "close_px", 0)
    min_area, warmup = whole(min_area, "min_area", 0), whole(warmup, "warmup", 1)
    if threshold is not None and (not is_number(threshold)
                                  or not (np.isfinite(threshold) and threshold > 0)):
        raise OptionError(f"segmentation threshold must be a positive number (or None for OpenCV's default), "
                          f"got {threshold!r}")
    rate = 1.0 / history if learning_rate is None else learning_rate
    if not is_number(rate) or not 0.0 <= rate <= 1.0:
        raise OptionError(f"learning_rate must be a number from 0 to 1 (or None for 1 / history), got {rate!r}")
    if method == "knn" and rate == 0:
        raise OptionError("learning_rate 0 breaks OpenCV's KNN model; give a small positive rate (e.g. 1e-6) to "
                          "nearly freeze it, or use method 'mog2'")
    kernels = [(op, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (px, px)))
               for op, px in ((cv2.MORPH_OPEN, open_px), (cv2.MORPH_CLOSE, close_px)) if px > 0]
    return _segmented(iter(frames), _subtractor(method, history, threshold), kernels, min_area, warmup, float(rate))


def _segmented(frames: Iterator[np.ndarray], subtractor: cv2.BackgroundSubtractor,
               kernels: Sequence[tuple[int, np.ndarray]], min_area: int, warmup: int,
               rate: float) -> Iterator[np.ndarray]:
    shape: tuple[int, ...] | None = None

    def checked(frame: np.ndarray) -> np.ndarray:
        nonlocal shape
        frame = np.asarray(frame)
        if frame.dtype != np.uint8 or frame.ndim not in (2, 3) or (frame.ndim == 3 and frame.shape[2] != 3):
            raise InputError(f"a video frame must be a uint8 image (H, W) or (H, W, 3), got {frame.dtype} "
                             f"{frame.shape}")
        if shape is None:
            shape = frame.shape
        elif frame.shape != shape:
            raise InputError(f"video frames changed size from {shape} to {frame.shape}; every frame must have the "
                             "first frame's size")
        return frame

    ahead = [checked(f) for f in itertools.islice(frames, warmup)]
    for frame in ahead:
        subtractor.apply(frame, learningRate=-1)  # -1: OpenCV's automatic rate
    for frame in itertools.chain(ahead, map(checked, frames)):
        mask = np.where(subtractor.apply(frame, learningRate=rate) == 255, np.uint8(1), np.uint8(0))
        for op, kernel in kernels:
            mask = cv2.morphologyEx(mask, op, kernel)
        yield _largest_blob(mask, min_area)
