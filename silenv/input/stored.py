"""Real input read once and held in memory: its image and calibration files, and the base of its sequences.

Calibration. A camera folder (``DIR`` itself in the one-camera layout) may hold ``calibration.yaml``,
``.yml``, ``.xml`` or ``.json``: one camera in the OpenCV FileStorage format that
:meth:`silenv.model.cameras.CameraRig.load` reads, calibrated at the images' own size (or a size of the same
aspect ratio). When every camera has one, the sequence's ``rig`` holds them letterboxed to the tracking
resolution and named after their folders; when none has, ``rig`` is None and the caller supplies the cameras.

Images are read as 8-bit grey (16-bit images as their high byte unless their values fit in 8 bits, as
16-bit masks of 0/1 or 0/255 do; 0/1 masks as 0/255, colour images as their
grey level, an RGBA image of one colour from its alpha channel)."""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import cv2
import numpy as np

from silenv.core.checks import is_number, whole
from silenv.core.exceptions import CalibrationError, InputError, OptionError
from silenv.core.limits import FPS_RANGE, check_resolution
from silenv.input.letterbox import letterbox_camera
from silenv.input.sequences import TargetSequence
from silenv.model.cameras import Camera, CameraRig

__all__ = ["IMAGE_SUFFIXES", "CALIBRATION_NAMES", "natural_key", "folder_entries", "image_files", "calibration_file",
           "read_grey", "calibrated_camera", "letterboxed_calibration", "check_input_settings", "check_fps",
           "StoredTargets"]

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")


CALIBRATION_NAMES = ("calibration.yaml", "calibration.yml", "calibration.xml", "calibration.json")


def natural_key(name: str) -> tuple[tuple[str | int, ...], str]:
    parts = re.split(r"(\d+)", name)
    return tuple(int(p) if i % 2 else p.lower() for i, p in enumerate(parts)), name


def folder_entries(folder: Path) -> list[Path]:
    """What ``folder`` holds, hidden names left out, in natural name order."""
    try:
        entries = [p for p in folder.iterdir() if not p.name.startswith(".")]
    except OSError as exc:
        raise InputError(f"cannot list folder {folder}: {exc.strerror or exc}") from None
    return sorted(entries, key=lambda p: natural_key(p.name))


def image_files(folder: Path) -> list[Path]:
    return [p for p in folder_entries(folder) if p.suffix.lower() in IMAGE_SUFFIXES and p.is_file()]


def calibration_file(folder: Path) -> Path | None:
    found = [folder / n for n in CALIBRATION_NAMES if (folder / n).is_file()]
    if len(found) > 1:
        raise InputError(f"{folder} holds several calibration files ({', '.join(p.name for p in found)}); keep one")
    return found[0] if found else None


def read_grey(path: Path) -> np.ndarray:
    try:
        data = np.fromfile(path, dtype=np.uint8)
    except OSError as exc:
        raise InputError(f"cannot read image {path}: {exc.strerror or exc}") from None
    image = cv2.imdecode(data, cv2.IMREAD_UNCHANGED) if data.size else None
    if image is None:
        raise InputError(f"image {path} is empty or corrupt (OpenCV cannot decode it as PNG or JPEG); replace it "
                         "or remove it from the folder")
    if image.dtype == np.uint16:  # 16-bit masks: of 0/1 or 0/255 as they are, of 0..65535 by the high byte
        image = (image // 256).astype(np.uint8) if image.max() > 255 else image.astype(np.uint8)
    if image.ndim == 3:
        colour = image[..., :3]
        if image.shape[2] == 4 and colour.min() == colour.max():  # one colour: the mask is in the alpha channel
            image = np.ascontiguousarray(image[..., 3])
        else:
            image = cv2.cvtColor(np.ascontiguousarray(colour), cv2.COLOR_BGR2GRAY)
    if image.max() == 1:  # a 0/1 mask, as numpy writes them
        image = image * np.uint8(255)
    return image


def calibrated_camera(path: Path, name: str, size: tuple[int, int], width: int, height: int) -> Camera:
    """The one camera of calibration file ``path``, renamed ``name``, letterboxed from image ``size``."""
    rig = CameraRig.load(path)
    if len(rig) != 1:
        raise CalibrationError(f"{path} holds {len(rig)} cameras ({', '.join(rig.names)}); a camera's calibration "
                               "file holds that camera only")
    return letterboxed_calibration(dataclasses.replace(rig[0], name=name), str(path), size, width, height)


def letterboxed_calibration(camera: Camera, what: str, size: tuple[int, int], width: int, height: int) -> Camera:
    """``camera``, calibrated at images of ``size``'s aspect, made valid for them letterboxed to ``width x height``."""
    try:
        camera = camera.at_resolution(*size)
    except CalibrationError:
        raise CalibrationError(f"{what} is calibrated for {camera.width}x{camera.height} images, but the images "
                               f"it belongs to are {size[0]}x{size[1]}; calibrate at the images' size (or one of "
                               "the same aspect ratio)") from None
    return letterbox_camera(camera, width, height)


def check_input_settings(width: int, height: int, frames: int | None, start: int, step: int) -> tuple[int, int]:
    width, height = whole(width, "width", 1), whole(height, "height", 1)
    check_resolution(width, height)
    if frames is not None:
        whole(frames, "frames", 1)
    whole(start, "start (the first frame's index)", 0)
    whole(step, "step", 1)
    return width, height


def check_fps(fps: float) -> float:
    low, high = FPS_RANGE
    if not is_number(fps) \
            or not (np.isfinite(fps) and low <= fps <= high):
        raise OptionError(f"fps must be a number from {low:g} to {high:g}, got {fps!r}")
    return float(fps)


class StoredTargets(TargetSequence):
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
