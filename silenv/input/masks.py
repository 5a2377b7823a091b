"""Mask folders (:class:`MaskFolderSequence`). ``DIR`` either holds the images itself (one camera, named
after ``DIR``) or one sub-folder per camera (cameras in natural name order, named after their folders;
hidden folders skipped). Images are ``.png``, ``.jpg`` or ``.jpeg`` files (hidden files skipped), one per
frame in natural name order (``2.png`` before ``10.png``); every camera needs the same number. Each image
is read as 8-bit grey and thresholded: a value above 127 is the object, anything else background. So any
image works, not only exactly binary ones: JPEG's ringing round the edges, anti-aliased borders and
grey-level masks are all cut at mid-grey. A 0/1 image (as numpy writes masks) is read as binary, colour
images as their grey level, and an RGBA image of one colour from its alpha channel. An all-background
image is a valid frame (the object out of view).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

from silenv.core.exceptions import InputError, OptionError, OutputError
from silenv.core.limits import check_memory
from silenv.input.letterbox import letterbox_mask
from silenv.input.sequences import DEFAULT_FPS, TargetSequence
from silenv.input.stored import (
    CALIBRATION_NAMES,
    IMAGE_SUFFIXES,
    StoredTargets,
    calibrated_camera,
    calibration_file,
    check_fps,
    check_input_settings,
    folder_entries,
    image_files,
    read_grey,
)
from silenv.model.cameras import CameraRig

__all__ = ["MaskFolderSequence", "save_masks"]

class MaskFolderSequence(StoredTargets):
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
        width, height = check_input_settings(width, height, frames, start, step)
        fps = check_fps(fps)
        self.folder = Path(folder)
        camera_dirs = self.camera_folders(self.folder)
        files = [image_files(d) for d in camera_dirs]  # (as many for each camera: camera_folders checks)
        available = len(range(start, len(files[0]), step))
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
    def camera_folders(folder: Path) -> list[Path]:
        """The folders of ``folder``'s cameras (itself, or its sub-folders), each with as many images, read
        without any image: InputError naming what is wrong where the layout cannot be read (see the module), for
        checks before a run."""
        layout = "give a folder of PNG/JPEG masks, or of one sub-folder of them per camera"
        if not folder.exists():
            raise InputError(f"mask folder {folder} does not exist; {layout}")
        if not folder.is_dir():
            raise InputError(f"{folder} is a file, not a folder; {layout}")
        subdirs = [d for d in folder_entries(folder) if d.is_dir()]
        if image_files(folder):
            with_images = [d.name for d in subdirs if image_files(d)]
            if with_images:
                raise InputError(f"{folder} holds images and also camera sub-folders with images "
                                 f"({', '.join(with_images)}); put one camera's images directly in the folder, or "
                                 "every camera's in its own sub-folder")
            return [folder]
        if not subdirs:
            raise InputError(f"{folder} holds no images ({', '.join(IMAGE_SUFFIXES)}) and no camera sub-folders; "
                             f"{layout}")
        counts = [len(image_files(d)) for d in subdirs]
        empty = [d.name for d, n in zip(subdirs, counts, strict=True) if not n]
        if empty:
            raise InputError(f"camera folder(s) {', '.join(empty)} of {folder} hold no images "
                             f"({', '.join(IMAGE_SUFFIXES)}); every sub-folder is a camera: add its masks or move "
                             "it out")
        if len(set(counts)) > 1:
            listed = ", ".join(f"{d.name} {n}" for d, n in zip(subdirs, counts, strict=True))
            raise InputError(f"the camera folders of {folder} hold different numbers of images ({listed}); "
                             "every camera needs one image per frame")
        stray = calibration_file(folder)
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
            grey = read_grey(path)
            shape = (grey.shape[1], grey.shape[0])
            if i == 0:
                size = shape
            elif shape != size:
                raise InputError(f"image {path} is {shape[0]}x{shape[1]}, but {files[0].name} of the same camera is "
                                 f"{size[0]}x{size[1]}; all images of one camera must share one size")
            out[i] = letterbox_mask(grey, width, height)
        return size

    def _rig(self, camera_dirs: Sequence[Path], width: int, height: int) -> CameraRig | None:
        calibrations = [calibration_file(d) for d in camera_dirs]
        if all(c is None for c in calibrations):
            return None
        lacking = [n for n, c in zip(self.camera_names, calibrations, strict=True) if c is None]
        if lacking:
            raise InputError(f"camera folder(s) {', '.join(lacking)} of {self.folder} have no calibration file "
                             f"({' or '.join(CALIBRATION_NAMES)}) while the others have one; calibrate every "
                             "camera, or remove all calibration files to use a default camera")
        return CameraRig([calibrated_camera(path, name, size, width, height) for path, name, size
                          in zip(calibrations, self.camera_names, self.source_sizes, strict=True) if path is not None])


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
        if d.is_dir() and image_files(d):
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
