"""Real target silhouettes: binary masks from a folder of images, or colour video segmented with OpenCV.

Mask folders (:class:`MaskFolderSequence`). ``DIR`` either holds the images itself (one camera, named
after ``DIR``) or one sub-folder per camera (cameras in natural name order, named after their folders;
hidden folders skipped). Images are ``.png``, ``.jpg`` or ``.jpeg`` files (hidden files skipped), one per
frame in natural name order (``2.png`` before ``10.png``); every camera needs the same number. Each image
is read as 8-bit grey and thresholded: a value above 127 is the object, anything else background. So any
image works, not only exactly binary ones: JPEG's ringing round the edges, anti-aliased borders and
grey-level masks are all cut at mid-grey. A 0/1 image (as numpy writes masks) is read as binary, colour
images as their grey level, and an RGBA image of one colour from its alpha channel. An all-background
image is a valid frame (the object out of view).

Letterboxing (:func:`letterbox_geometry`). Images of any size are brought to the tracking resolution
``width x height`` without distorting them: scaled to fit inside it (``cv2.INTER_AREA``, then thresholded
again at mid-grey, so a tracking pixel is the object when most of its footprint is), and centred, the
rest padded with background. Scale and padding are whole pixels, so the scale along x and y (``new_w /
src_w``, ``new_h / src_h``) can differ from the fit factor by the rounding; :func:`letterbox_camera`
uses those per-axis factors, so a calibrated camera projects onto the letterboxed image exactly where the
resized image shows the point.

Calibration. A camera folder (``DIR`` itself in the one-camera layout) may hold ``calibration.yaml``,
``.yml``, ``.xml`` or ``.json``: one camera in the OpenCV FileStorage format that
:meth:`silenv.model.cameras.CameraRig.load` reads, calibrated at the images' own size (or a size of the same
aspect ratio). When every camera has one, the sequence's ``rig`` holds them letterboxed to the tracking
resolution and named after their folders; when none has, ``rig`` is None and the caller supplies the
cameras.

Default camera (:func:`default_camera`). Uncalibrated input is seen through the scene's own camera
placement (the rig camera the run's ``cameras`` setting selects first: where it stands and looks) with
intrinsics from the image size: the rig camera's vertical field of view spread over the letterboxed
image's height, square pixels and the principal point at the image centre. Where the object really is, how
it is turned and how big it is are left to the initialisation (``init auto``), which places the model.

Colour video (:func:`segment_frames`, :class:`VideoSequence`): a background subtractor (MOG2 or KNN)
per frame, at the video's own resolution, keeping only certain foreground (shadows are dropped), cleaned
by a morphological opening (removes specks) then closing (fills small gaps), of which only the largest
connected blob is kept, then letterboxed as above. Background subtraction needs the background: the first
``warmup`` frames should show the scene without the object. What it cannot do: find an object that stops
moving for long (it fades into the background over about ``history`` frames), or one whose colour
matches the background behind it.
"""

from __future__ import annotations

import dataclasses
import itertools
import os
import re
from collections.abc import Iterable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any, NamedTuple

import cv2
import numpy as np

from silenv.core.checks import is_number, whole
from silenv.core.exceptions import CalibrationError, InputError, OptionError, OutputError
from silenv.core.limits import FPS_RANGE, check_memory, check_resolution
from silenv.input.sequences import DEFAULT_FPS, TargetSequence
from silenv.model.cameras import Camera, CameraRig

__all__ = ["Letterbox", "letterbox_geometry", "letterbox_camera", "letterbox_mask", "MaskFolderSequence",
           "segment_frames", "SEGMENT_OPTIONS", "VideoSequence", "save_masks", "IMAGE_SUFFIXES",
           "CALIBRATION_NAMES", "REAL_INPUTS", "real_input", "open_real_input", "default_camera", "calibrated_rig",
           "RealSequence"]

REAL_INPUTS = ("masks", "video")  # sequence names KIND:PATH of real input

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")
CALIBRATION_NAMES = ("calibration.yaml", "calibration.yml", "calibration.xml", "calibration.json")
SEGMENT_OPTIONS = ("method", "history", "threshold", "open_px", "close_px", "min_area", "warmup", "learning_rate")
_OBJECT = 127  # grey levels above this are the object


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
    binary = np.where(grey > _OBJECT, np.uint8(255), np.uint8(0))
    if (box.new_w, box.new_h) != (src_w, src_h):
        binary = cv2.resize(binary, (box.new_w, box.new_h), interpolation=cv2.INTER_AREA)
    out = np.zeros((height, width), dtype=bool)
    out[box.pad_y:box.pad_y + box.new_h, box.pad_x:box.pad_x + box.new_w] = binary > _OBJECT
    return out


def _natural_key(name: str) -> tuple[tuple[str | int, ...], str]:
    parts = re.split(r"(\d+)", name)
    return tuple(int(p) if i % 2 else p.lower() for i, p in enumerate(parts)), name


def _entries(folder: Path) -> list[Path]:
    """What ``folder`` holds, hidden names left out, in natural name order."""
    try:
        entries = [p for p in folder.iterdir() if not p.name.startswith(".")]
    except OSError as exc:
        raise InputError(f"cannot list folder {folder}: {exc.strerror or exc}") from None
    return sorted(entries, key=lambda p: _natural_key(p.name))


def _images(folder: Path) -> list[Path]:
    return [p for p in _entries(folder) if p.suffix.lower() in IMAGE_SUFFIXES and p.is_file()]


def _calibration_file(folder: Path) -> Path | None:
    found = [folder / n for n in CALIBRATION_NAMES if (folder / n).is_file()]
    if len(found) > 1:
        raise InputError(f"{folder} holds several calibration files ({', '.join(p.name for p in found)}); keep one")
    return found[0] if found else None


def _read_grey(path: Path) -> np.ndarray:
    try:
        data = np.fromfile(path, dtype=np.uint8)
    except OSError as exc:
        raise InputError(f"cannot read image {path}: {exc.strerror or exc}") from None
    image = cv2.imdecode(data, cv2.IMREAD_UNCHANGED) if data.size else None
    if image is None:
        raise InputError(f"image {path} is empty or corrupt (OpenCV cannot decode it as PNG or JPEG); replace it "
                         "or remove it from the folder")
    if image.dtype == np.uint16:
        image = (image // 256).astype(np.uint8) if image.max() > 1 else image.astype(np.uint8)
    if image.ndim == 3:
        colour = image[..., :3]
        if image.shape[2] == 4 and colour.min() == colour.max():  # one colour: the mask is in the alpha channel
            image = np.ascontiguousarray(image[..., 3])
        else:
            image = cv2.cvtColor(np.ascontiguousarray(colour), cv2.COLOR_BGR2GRAY)
    if image.max() == 1:  # a 0/1 mask, as numpy writes them
        image = image * np.uint8(255)
    return image


def _calibrated(path: Path, name: str, size: tuple[int, int], width: int, height: int) -> Camera:
    """The one camera of calibration file ``path``, renamed ``name``, letterboxed from image ``size``."""
    rig = CameraRig.load(path)
    if len(rig) != 1:
        raise CalibrationError(f"{path} holds {len(rig)} cameras ({', '.join(rig.names)}); a camera's calibration "
                               "file holds that camera only")
    return _letterboxed_calibration(dataclasses.replace(rig[0], name=name), str(path), size, width, height)


def _letterboxed_calibration(camera: Camera, what: str, size: tuple[int, int], width: int, height: int) -> Camera:
    """``camera``, calibrated at images of ``size``'s aspect, made valid for them letterboxed to ``width x height``."""
    try:
        camera = camera.at_resolution(*size)
    except CalibrationError:
        raise CalibrationError(f"{what} is calibrated for {camera.width}x{camera.height} images, but the images "
                               f"it belongs to are {size[0]}x{size[1]}; calibrate at the images' size (or one of "
                               "the same aspect ratio)") from None
    return letterbox_camera(camera, width, height)


def _check_common(width: int, height: int, frames: int | None, start: int, step: int) -> tuple[int, int]:
    width, height = whole(width, "width", 1), whole(height, "height", 1)
    check_resolution(width, height)
    if frames is not None:
        whole(frames, "frames", 1)
    whole(start, "start (the first frame's index)", 0)
    whole(step, "step", 1)
    return width, height


def _check_fps(fps: float) -> float:
    low, high = FPS_RANGE
    if not is_number(fps) \
            or not (np.isfinite(fps) and low <= fps <= high):
        raise OptionError(f"fps must be a number from {low:g} to {high:g}, got {fps!r}")
    return float(fps)


class _StoredTargets(TargetSequence):
    """Targets held in memory as one read-only bool array ``(n_frames, n_cameras, H, W)``."""

    _targets: np.ndarray
    camera_names: list[str]
    source_sizes: tuple[tuple[int, int], ...]  # (W, H) of each camera's original images
    rig: CameraRig | None

    def _store(self, targets: np.ndarray) -> None:
        self._targets = targets
        self._targets.flags.writeable = False

    @property
    def n_frames(self) -> int:
        return self._targets.shape[0]

    @property
    def image_shape(self) -> tuple[int, int, int]:
        n_cam, height, width = self._targets.shape[1:]
        return n_cam, height, width

    @property
    def aspect(self) -> tuple[float, ...]:
        """Width / height of each camera's original images (the tracking images keep it, letterboxed)."""
        return tuple(w / h for w, h in self.source_sizes)

    def target(self, frame: int) -> np.ndarray:
        return self._targets[self._check(frame)]


class MaskFolderSequence(_StoredTargets):
    """Binary masks from a folder of images (see the module docstring), letterboxed to ``width x height``.

    Frames ``start, start + step, ...`` of the folder are kept, ``frames`` of them (None: to the end);
    ``fps`` is the rate of the image files, so the sequence plays at ``fps / step``. All kept images are
    read when the sequence is made (their targets estimated first and refused above the memory limit), so
    a bad file shows up at once; targets are read-only arrays. Errors a user can cause are
    :class:`~silenv.core.exceptions.InputError` (the folder and its files), ``OptionError`` (the arguments) and
    ``CalibrationError`` (a calibration file).
    """

    empty_view_hint = ("that camera's first mask is all background (below mid-grey): start at a frame where the "
                       "object is in view (start_s), or check the masks are white on black")

    def __init__(self, folder: str | Path, width: int, height: int, frames: int | None = None, start: int = 0,
                 fps: float = DEFAULT_FPS, step: int = 1):
        width, height = _check_common(width, height, frames, start, step)
        fps = _check_fps(fps)
        self.folder = Path(folder)
        camera_dirs = self._camera_folders(self.folder)
        files = [_images(d) for d in camera_dirs]
        counts = {len(f) for f in files}
        if len(counts) > 1:
            listed = ", ".join(f"{d.name} {len(f)}" for d, f in zip(camera_dirs, files, strict=True))
            raise InputError(f"the camera folders of {self.folder} hold different numbers of images ({listed}); "
                             "every camera needs one image per frame")
        available = len(range(start, counts.pop(), step))
        if available == 0:
            raise OptionError(f"start={start} is past the last image of {self.folder} ({len(files[0])} images, "
                              f"indices 0 to {len(files[0]) - 1})")
        if frames is not None and frames > available:
            raise OptionError(f"frames={frames} from start={start} with step={step} runs past the end of "
                              f"{self.folder}: at most {available} frames")
        n = available if frames is None else frames
        check_memory(f"{n:,} frames of {self.folder} (target images)", n * len(camera_dirs) * width * height,
                     "track fewer frames (frames=)")
        self.files = tuple(tuple(f[start:start + n * step:step]) for f in files)
        self.camera_names = [d.resolve().name for d in camera_dirs]
        self.name = f"masks:{self.folder.resolve().name}"
        self.fps = fps / step
        targets = np.empty((n, len(camera_dirs), height, width), dtype=bool)
        self.source_sizes = tuple(self._read_camera(f, targets[:, c]) for c, f in enumerate(self.files))
        self._store(targets)
        self.rig = self._rig(camera_dirs, width, height)

    @staticmethod
    def _camera_folders(folder: Path) -> list[Path]:
        layout = "give a folder of PNG/JPEG masks, or of one sub-folder of them per camera"
        if not folder.exists():
            raise InputError(f"mask folder {folder} does not exist; {layout}")
        if not folder.is_dir():
            raise InputError(f"{folder} is a file, not a folder; {layout}")
        subdirs = [d for d in _entries(folder) if d.is_dir()]
        if _images(folder):
            with_images = [d.name for d in subdirs if _images(d)]
            if with_images:
                raise InputError(f"{folder} holds images and also camera sub-folders with images "
                                 f"({', '.join(with_images)}); put one camera's images directly in the folder, or "
                                 "every camera's in its own sub-folder")
            return [folder]
        if not subdirs:
            raise InputError(f"{folder} holds no images ({', '.join(IMAGE_SUFFIXES)}) and no camera sub-folders; "
                             f"{layout}")
        empty = [d.name for d in subdirs if not _images(d)]
        if empty:
            raise InputError(f"camera folder(s) {', '.join(empty)} of {folder} hold no images "
                             f"({', '.join(IMAGE_SUFFIXES)}); every sub-folder is a camera: add its masks or move "
                             "it out")
        stray = _calibration_file(folder)
        if stray is not None:
            raise InputError(f"{stray} is not read when {folder} has one sub-folder per camera: put each camera's "
                             f"calibration in its own folder ({subdirs[0].name}/{stray.name}, ...)")
        return subdirs

    @staticmethod
    def _read_camera(files: Sequence[Path], out: np.ndarray) -> tuple[int, int]:
        """Read one camera's masks letterboxed into ``out`` ``(n_frames, H, W)``; its images' size ``(W, H)``."""
        height, width = out.shape[1:]
        size = (0, 0)
        for i, path in enumerate(files):
            grey = _read_grey(path)
            shape = (grey.shape[1], grey.shape[0])
            if i == 0:
                size = shape
            elif shape != size:
                raise InputError(f"image {path} is {shape[0]}x{shape[1]}, but {files[0].name} of the same camera is "
                                 f"{size[0]}x{size[1]}; all images of one camera must share one size")
            out[i] = letterbox_mask(grey, width, height)
        return size

    def _rig(self, camera_dirs: Sequence[Path], width: int, height: int) -> CameraRig | None:
        calibrations = [_calibration_file(d) for d in camera_dirs]
        if all(c is None for c in calibrations):
            return None
        lacking = [n for n, c in zip(self.camera_names, calibrations, strict=True) if c is None]
        if lacking:
            raise InputError(f"camera folder(s) {', '.join(lacking)} of {self.folder} have no calibration file "
                             f"({' or '.join(CALIBRATION_NAMES)}) while the others have one; calibrate every "
                             "camera, or remove all calibration files to use a default camera")
        return CameraRig([_calibrated(path, name, size, width, height) for path, name, size
                          in zip(calibrations, self.camera_names, self.source_sizes, strict=True) if path is not None])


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


def _camera_index(source: str | Path | int) -> int | None:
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


class VideoSequence(_StoredTargets):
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

    empty_view_hint = ("the segmentation found no object: background subtraction learns the background from the "
                       "first 'warmup' frames, which must show the scene without the object (start the video "
                       "earlier, lower the warmup, or check 'min_area' in the segmentation options)")

    def __init__(self, source: str | Path | int, width: int, height: int, frames: int | None = None,
                 start: int = 0, step: int = 1, fps: float | None = None, calibration: str | Path | None = None,
                 segmentation: Mapping[str, Any] | None = None):
        width, height = _check_common(width, height, frames, start, step)
        if fps is not None:
            fps = _check_fps(fps)
        options = dict(segmentation or {})
        unknown = sorted(set(options) - set(SEGMENT_OPTIONS))
        if unknown:
            raise OptionError(f"unknown segmentation option(s) {unknown}; known: {list(SEGMENT_OPTIONS)}")
        # FFmpeg's own messages ("moov atom not found") would print before silenv's one-line errors, which
        # say what is wrong; OPENCV_FFMPEG_LOGLEVEL set by the user wins
        os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")
        index = _camera_index(source)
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
            native = _capture_fps(capture)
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
            [_calibrated(Path(calibration), camera_name, self.source_sizes[0], width, height)])


def save_masks(sequence: TargetSequence, folder: str | Path) -> Path:
    """Write ``sequence``'s targets as 0/255 PNGs that :class:`MaskFolderSequence` reads back; returns ``folder``.

    One camera's frames go in ``folder`` itself, several cameras' in one sub-folder each, named after the
    sequence's ``camera_names`` (``camera0``, ... when it has none); frames are ``00000.png``, ... A
    sequence with a calibrated ``rig`` gets each camera's ``calibration.yaml`` beside its images, valid
    for the saved size. So a video is segmented once and then tracked as a mask folder. A folder that
    already holds images is refused (frames of two sequences would mix).
    """
    folder = Path(folder)
    first = sequence.target(0)
    names = list(getattr(sequence, "camera_names", None) or (f"camera{c}" for c in range(first.shape[0])))
    dirs = [folder] if len(names) == 1 else [folder / n for n in names]
    for d in dirs:
        if d.exists() and not d.is_dir():
            raise OutputError(f"{d} is a file, not a folder; give a folder for the masks")
        if d.is_dir() and _images(d):
            raise OutputError(f"{d} already holds images; give an empty or new folder, so two sequences' frames "
                              "do not mix")
        try:
            d.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise OutputError(f"cannot create mask folder {d}: {exc.strerror or exc}") from None
    digits = max(5, len(str(sequence.n_frames - 1)))
    for i in range(sequence.n_frames):
        for d, mask in zip(dirs, sequence.target(i), strict=True):
            path = d / f"{i:0{digits}d}.png"
            if not cv2.imwrite(str(path), np.where(mask, np.uint8(255), np.uint8(0))):
                raise OutputError(f"OpenCV could not write {path}; check that the folder is writable")
    rig = getattr(sequence, "rig", None)
    if rig is not None:
        for d, camera in zip(dirs, rig, strict=True):
            CameraRig([camera]).save(d / CALIBRATION_NAMES[0])
    return folder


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
        rate = fps if fps is not None else _native_fps(path) if start_s else DEFAULT_FPS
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


def _native_fps(source: str) -> float:
    """The frame rate a video file reports (see :func:`_capture_fps`), read before the sequence opens it
    to turn a start in seconds into a frame."""
    if _camera_index(source) is not None or not Path(source).is_file():
        return DEFAULT_FPS  # a live camera, or a file VideoSequence will refuse with the reason
    capture = cv2.VideoCapture(source)
    try:
        return _capture_fps(capture)
    finally:
        capture.release()


def _capture_fps(capture: cv2.VideoCapture) -> float:
    """The frame rate an opened capture reports, or 25 where it reports none it can be trusted with."""
    native = float(capture.get(cv2.CAP_PROP_FPS)) if capture.isOpened() else 0.0
    return native if FPS_RANGE[0] <= native <= FPS_RANGE[1] else DEFAULT_FPS


def calibrated_rig(rig: CameraRig, sequence: RealSequence) -> CameraRig:
    """The input's cameras from a calibration ``rig`` of them (one camera per input camera, in order, each
    calibrated at its images' size or one of the same aspect), letterboxed to the tracking images."""
    n_cameras, height, width = sequence.image_shape
    if len(rig) != n_cameras:
        raise CalibrationError(f"the calibration holds {len(rig)} camera(s) ({', '.join(rig.names)}) but the input "
                               f"has {n_cameras} ({', '.join(sequence.camera_names)}); give one per input camera")
    return CameraRig([_letterboxed_calibration(camera, f"camera {camera.name!r}", size, width, height)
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
