"""One camera's masks from colour video (a file or a live camera), segmented by
:func:`silenv.input.segmentation.segment_frames` and letterboxed (:mod:`silenv.input.letterbox`).
"""

from __future__ import annotations

import os
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from silenv.core.exceptions import InputError, OptionError
from silenv.core.limits import FPS_RANGE, check_memory
from silenv.input.letterbox import letterbox_mask
from silenv.input.segmentation import SEGMENT_OPTIONS, segment_frames
from silenv.input.sequences import DEFAULT_FPS
from silenv.input.stored import StoredTargets, calibrated_camera, check_fps, check_input_settings
from silenv.model.cameras import CameraRig

__all__ = ["VideoSequence", "native_fps", "capture_fps", "camera_index"]

def camera_index(source: str | Path | int) -> int | None:
    if isinstance(source, (bool, np.bool_)):
        return None
    if isinstance(source, (int, np.integer)):
        return int(source)
    return int(source) if isinstance(source, str) and source.isdigit() else None


class _Reader:
    """Every colour frame of a capture up to the last one kept (``start + (frames - 1) * step``, or the end).

    The frames before ``start`` and between kept ones are read too: the background model learns from them.
    """

    def __init__(self, capture: cv2.VideoCapture, frames: int | None, start: int, step: int):
        self.last = None if frames is None else start + (frames - 1) * step
        self.capture = capture
        self.decoded = 0  # frames read from the capture so far

    def __iter__(self) -> Iterator[np.ndarray]:
        while self.last is None or self.decoded <= self.last:
            ok, image = self.capture.read()
            if not ok:
                return
            self.decoded += 1
            yield image


class VideoSequence(StoredTargets):
    """One camera's masks from a colour video file or a live camera, segmented by :func:`segment_frames`.

    ``source`` is a file path, or a camera index (an int or a string of digits) for
    ``cv2.VideoCapture``; a live camera never ends, so ``frames`` must then be given. Frames ``start,
    start + step, ...`` of the video are kept, ``frames`` of them (None: to the end of the file), segmented
    (every frame from the first is shown to the background model, so frames before ``start`` that show
    the empty scene are what it learns the background from) with the options in ``segmentation`` (those
    of :func:`segment_frames`, named in :data:`SEGMENT_OPTIONS`), and letterboxed to ``width x height``.
    ``fps`` defaults to the video's (``CAP_PROP_FPS``; 25 when it reports none) and the sequence plays at
    ``fps / step``.
    ``calibration`` names a calibration file of the camera (as a mask folder's, at the video's size); the
    camera is named after the video file's stem (``camera<N>`` for a live camera). The whole video is read
    and segmented when the sequence is made; the targets' memory is checked first where the frame count
    is known (``frames``, or what the file reports). Targets are read-only arrays.
    """

    empty_view_hint = ("the segmentation found no object: if the object comes into view later, start there "
                       "(a later start, --start SECONDS); background subtraction learns the background from the "
                       "first 'warmup' frames, so if the object is there from the video's first frame, lower the "
                       "warmup or check 'min_area' in the segmentation options")

    def __init__(self, source: str | Path | int, width: int, height: int, frames: int | None = None,
                 start: int = 0, step: int = 1, fps: float | None = None, calibration: str | Path | None = None,
                 segmentation: Mapping[str, Any] | None = None):
        width, height = check_input_settings(width, height, frames, start, step)
        if fps is not None:
            fps = check_fps(fps)
        options = dict(segmentation or {})
        unknown = sorted(set(options) - set(SEGMENT_OPTIONS))
        if unknown:
            raise OptionError(f"unknown segmentation option(s) {unknown}; known: {list(SEGMENT_OPTIONS)}")
        # FFmpeg's own messages ("moov atom not found") would print before silenv's one-line errors, which
        # say what is wrong; OPENCV_FFMPEG_LOGLEVEL set by the user wins
        os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")
        index = camera_index(source)
        if index is None:
            if not isinstance(source, (str, Path)):
                raise OptionError(f"a video source is a file path or a camera index, got {source!r}")
            path = Path(source)
            if not path.is_file():
                raise InputError(f"video file {path} does not exist" if not path.exists() else
                                 f"{path} is not a file; give a video file or a camera index")
            capture = cv2.VideoCapture(str(path))
            what, camera_name = f"video {path}", path.stem
            trouble = "not a video, or in a codec this OpenCV cannot decode; convert it (e.g. to H.264 MP4)"
        else:
            if frames is None:
                raise OptionError(f"camera {index} is live and never ends: give frames= (how many to record; "
                                  "silenv track --frames N)")
            capture = cv2.VideoCapture(index)
            what, camera_name, trouble = f"camera {index}", f"camera{index}", "no such camera, or it is busy"
        try:
            if not capture.isOpened():
                raise InputError(f"OpenCV cannot open {what}: {trouble}")
            native = capture_fps(capture)
            reported = int(capture.get(cv2.CAP_PROP_FRAME_COUNT)) if index is None else 0
            expected = frames if frames is not None else len(range(start, max(reported, 0), step))
            check_memory(f"{expected:,} frames of {what} (target images)", expected * width * height,
                         "track fewer frames (frames=)")
            reader = _Reader(capture, frames, start, step)
            masks, size = [], (0, 0)
            for i, mask in enumerate(segment_frames(reader, **options)):  # each kept one letterboxed at once
                if i >= start and (i - start) % step == 0:
                    size = (mask.shape[1], mask.shape[0])
                    masks.append(letterbox_mask(mask, width, height))
            if not masks:
                raise InputError(f"{what} yields no frames" + (
                    f" from start={start}: it has {reader.decoded}" if reader.decoded else
                    "; it is empty or cannot be decoded"))
        finally:
            capture.release()
        if frames is not None and len(masks) < frames:
            raise OptionError(f"frames={frames} from start={start} with step={step} runs past the end of {what}: "
                              f"it has {reader.decoded} frames, so at most {len(masks)} fit")
        self.source = source
        self.name = f"video:{camera_name}"
        self.camera_names = [camera_name]
        self.source_sizes = (size,)
        if fps is None:
            fps = native
        self.fps = fps / step
        self._store(np.stack(masks)[:, None])
        self.rig = None if calibration is None else CameraRig(
            [calibrated_camera(Path(calibration), camera_name, self.source_sizes[0], width, height)])


def native_fps(source: str) -> float:
    """The frame rate a video file reports (see :func:`capture_fps`), read before the sequence opens it
    to turn a start in seconds into a frame."""
    if camera_index(source) is not None or not Path(source).is_file():
        return DEFAULT_FPS  # a live camera, or a file VideoSequence will refuse with the reason
    capture = cv2.VideoCapture(source)
    try:
        return capture_fps(capture)
    finally:
        capture.release()


def capture_fps(capture: cv2.VideoCapture) -> float:
    """The frame rate an opened capture reports, or 25 where it reports none it can be trusted with."""
    native = float(capture.get(cv2.CAP_PROP_FPS)) if capture.isOpened() else 0.0
    return native if FPS_RANGE[0] <= native <= FPS_RANGE[1] else DEFAULT_FPS
