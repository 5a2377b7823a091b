"""Real target silhouettes: binary masks from a folder of images, or colour video segmented with OpenCV.

Mask folders (:class:`silenv.input.masks.MaskFolderSequence`), letterboxing (:mod:`silenv.input.letterbox`),
calibration files (:mod:`silenv.input.stored`), segmentation of colour video (:mod:`silenv.input.segmentation`,
:class:`silenv.input.video.VideoSequence`).

Default camera (:func:`default_camera`). Uncalibrated input is seen through the scene's own camera
placement (the rig camera the run's ``cameras`` setting selects first: where it stands and looks) with
intrinsics from the image size: the rig camera's vertical field of view spread over the letterboxed
image's height, square pixels and the principal point at the image centre. Where the object really is, how
it is turned and how big it is are left to the initialisation (``init auto``), which places the model.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from silenv.core.exceptions import CalibrationError, OptionError
from silenv.input.letterbox import letterbox_geometry
from silenv.input.masks import MaskFolderSequence
from silenv.input.segmentation import SEGMENT_OPTIONS
from silenv.input.sequences import DEFAULT_FPS
from silenv.input.stored import letterboxed_calibration
from silenv.input.video import VideoSequence, native_fps
from silenv.model.cameras import Camera, CameraRig

__all__ = ["REAL_INPUTS", "RealSequence", "real_input", "open_real_input", "calibrated_rig", "default_camera"]

REAL_INPUTS = ("masks", "video")  # sequence names KIND:PATH of real input


RealSequence = MaskFolderSequence | VideoSequence


def real_input(name: str) -> tuple[str, str] | None:
    """``(kind, path)`` of a sequence name that names real input (``masks:DIR``, ``video:FILE``), else None."""
    kind, sep, path = name.partition(":")
    return (kind, path) if sep and kind in REAL_INPUTS else None


def open_real_input(kind: str, path: str, width: int, height: int, frames: int | None = None,
                    start_s: float = 0.0, fps: float | None = None,
                    segmentation: Mapping[str, Any] | None = None) -> RealSequence:
    """The sequence of real input ``kind:path`` at the tracking resolution, from ``start_s`` seconds in.

    ``fps`` is the input's frame rate; None: a video's own (``CAP_PROP_FPS``), 25 for a mask folder.
    """
    if not path.strip():
        raise OptionError(f"sequence '{kind}:' names no {'folder' if kind == 'masks' else 'file'}; give {kind}:PATH")
    if kind == "masks" and segmentation:
        raise OptionError("segmentation options are for video input (video:FILE); mask folders are already "
                          "segmented")
    if kind not in REAL_INPUTS:
        raise OptionError(f"unknown real input kind {kind!r}; use one of {', '.join(REAL_INPUTS)}")
    if kind == "masks":
        rate = DEFAULT_FPS if fps is None else fps
    else:
        rate = fps if fps is not None else native_fps(path) if start_s else DEFAULT_FPS
    start = int(round(start_s * rate))
    try:
        if kind == "masks":
            return MaskFolderSequence(path, width, height, frames=frames, start=start, fps=rate)
        return VideoSequence(path, width, height, frames=frames, start=start, fps=fps, segmentation=segmentation)
    except OptionError as exc:  # in the run's own terms: seconds, and how to ask for every frame
        message = str(exc)
        if "start=" in message:
            message = f"start_s={start_s:g} s (frame {start} at {rate:g} Hz): {message}"
        if "runs past the end" in message:
            message += " (frames null, or silenv track --frames all: to the end)"
        if message.split(" ", 1)[0] in SEGMENT_OPTIONS:
            message = f"segmentation option {message}"
        raise OptionError(message) from None


def calibrated_rig(rig: CameraRig, sequence: RealSequence) -> CameraRig:
    """The input's cameras from a calibration ``rig`` of them (one camera per input camera, in order, each
    calibrated at its images' size or one of the same aspect), letterboxed to the tracking images."""
    n_cameras, height, width = sequence.image_shape
    if len(rig) != n_cameras:
        raise CalibrationError(f"the calibration holds {len(rig)} camera(s) ({', '.join(rig.names)}) but the input "
                               f"has {n_cameras} ({', '.join(sequence.camera_names)}); give one per input camera")
    return CameraRig([letterboxed_calibration(camera, f"camera {camera.name!r}", size, width, height)
                      for camera, size in zip(rig, sequence.source_sizes, strict=True)])


def default_camera(placement: Camera, source_size: tuple[int, int], width: int, height: int,
                   name: str | None = None) -> Camera:
    """A camera for uncalibrated images of ``source_size`` (W, H) letterboxed to ``width x height``: where
    ``placement`` stands and looks, with its vertical field of view over the letterboxed image height."""
    fovy = 2.0 * np.arctan(0.5 * placement.height / placement.fy)
    box = letterbox_geometry(source_size[0], source_size[1], width, height)
    focal = 0.5 * box.new_h / np.tan(fovy / 2)
    K = np.array([[focal, 0.0, (width - 1) / 2], [0.0, focal, (height - 1) / 2], [0.0, 0.0, 1.0]])
    return Camera(placement.name if name is None else name, K, placement.R, placement.t, width, height)
