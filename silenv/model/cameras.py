"""Calibrated pinhole cameras in OpenCV's convention, and rigs of them.

A camera maps a world point X to pixels as OpenCV does: ``x_cam = R @ X + t`` (x right, y down, z
forward), then ``u = fx * x / z + cx``, ``v = fy * y / z + cy``, then lens distortion. Pixel centres lie on
integer coordinates, so the image spans ``[-0.5, W - 0.5] x [-0.5, H - 0.5]``.

Rigs read and write OpenCV ``cv2.FileStorage`` files (YAML, XML or JSON, by extension) with either one
camera at the top level or a ``cameras`` sequence of maps. Each camera holds ``camera_matrix`` (3x3),
``distortion_coefficients`` (optional, defaults to none), ``R`` (3x3) or ``rvec`` (3x1),
``t`` or ``tvec`` (3x1), and ``image_width``/``image_height`` or ``image_size`` ([W, H]).
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import mujoco
import numpy as np

from silenv.core.exceptions import CalibrationError, OutputError

__all__ = ["Camera", "CameraRig", "CalibrationError"]


def _as_matrix(value: object, shape: tuple[int, ...], what: str) -> np.ndarray:
    array = np.asarray(value, dtype=np.float64)
    if array.size != int(np.prod(shape)):
        raise CalibrationError(f"{what} must have {int(np.prod(shape))} numbers {shape}, got shape {array.shape}")
    array = array.reshape(shape)
    if not np.all(np.isfinite(array)):
        raise CalibrationError(f"{what} contains NaN or infinite values: {array.tolist()}")
    return array


@dataclass(frozen=True)
class Camera:
    """One calibrated camera: intrinsics ``K``, distortion, extrinsics world -> camera ``(R, t)``, image size."""

    name: str
    K: np.ndarray
    R: np.ndarray
    t: np.ndarray
    width: int
    height: int
    dist: np.ndarray = field(default_factory=lambda: np.zeros(5))

    def __post_init__(self) -> None:
        object.__setattr__(self, "K", _as_matrix(self.K, (3, 3), f"camera {self.name!r} camera_matrix"))
        object.__setattr__(self, "R", _as_matrix(self.R, (3, 3), f"camera {self.name!r} R"))
        object.__setattr__(self, "t", _as_matrix(self.t, (3,), f"camera {self.name!r} t"))
        dist = np.asarray(self.dist, dtype=np.float64).ravel()
        if dist.size not in (0, 4, 5, 8, 12, 14):
            raise CalibrationError(
                f"camera {self.name!r}: distortion must have 0, 4, 5, 8, 12 or 14 coefficients (OpenCV), "
                f"got {dist.size}"
            )
        object.__setattr__(self, "dist", dist)
        if int(self.width) <= 0 or int(self.height) <= 0:
            raise CalibrationError(
                f"camera {self.name!r}: image size must be positive, got {self.width}x{self.height}"
            )
        object.__setattr__(self, "width", int(self.width))
        object.__setattr__(self, "height", int(self.height))
        if not np.allclose(self.R @ self.R.T, np.eye(3), atol=1e-6) or np.linalg.det(self.R) < 0:
            raise CalibrationError(f"camera {self.name!r}: R is not a rotation matrix (R R^T != I or det(R) < 0)")
        if self.K[0, 0] <= 0 or self.K[1, 1] <= 0:
            raise CalibrationError(
                f"camera {self.name!r}: focal lengths must be positive, got fx={self.K[0, 0]}, fy={self.K[1, 1]}"
            )

    # --- derived quantities -------------------------------------------------------------------------------
    @property
    def fx(self) -> float:
        return float(self.K[0, 0])

    @property
    def fy(self) -> float:
        return float(self.K[1, 1])

    @property
    def cx(self) -> float:
        return float(self.K[0, 2])

    @property
    def cy(self) -> float:
        return float(self.K[1, 2])

    @property
    def center(self) -> np.ndarray:
        """Optical centre in world coordinates, ``-R^T t``."""
        return -self.R.T @ self.t

    @property
    def has_distortion(self) -> bool:
        return bool(np.any(self.dist != 0))

    # --- constructors -------------------------------------------------------------------------------------
    @classmethod
    def look_at(
        cls,
        name: str,
        eye: Sequence[float],
        target: Sequence[float],
        width: int,
        height: int,
        fovy_deg: float | None = None,
        up: Sequence[float] = (0.0, 0.0, 1.0),
        fx: float | None = None,
        fy: float | None = None,
        cx: float | None = None,
        cy: float | None = None,
    ) -> Camera:
        """A camera at ``eye`` looking at ``target`` with ``up`` pointing up in the image.

        Give the focal length either as a vertical field of view ``fovy_deg`` or as ``fx``/``fy`` in pixels;
        the principal point defaults to the image centre ``((W - 1) / 2, (H - 1) / 2)``.
        """
        eye_v, target_v, up_v = (np.asarray(v, dtype=np.float64) for v in (eye, target, up))
        forward = target_v - eye_v
        if np.linalg.norm(forward) < 1e-12:
            raise CalibrationError(f"camera {name!r}: eye and target coincide at {eye_v.tolist()}")
        z = forward / np.linalg.norm(forward)
        x = np.cross(z, up_v)
        if np.linalg.norm(x) < 1e-9:
            raise CalibrationError(f"camera {name!r}: 'up' {up_v.tolist()} is parallel to the viewing direction")
        x /= np.linalg.norm(x)
        y = np.cross(z, x)
        R = np.stack([x, y, z])
        if fy is None:
            if fovy_deg is None:
                raise CalibrationError(f"camera {name!r}: give fovy_deg or fx/fy")
            fy = 0.5 * height / np.tan(np.radians(fovy_deg) / 2)
        fx = fy if fx is None else fx
        cx = (width - 1) / 2 if cx is None else cx
        cy = (height - 1) / 2 if cy is None else cy
        K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
        return cls(name=name, K=K, R=R, t=-R @ eye_v, width=width, height=height)

    # --- operations ---------------------------------------------------------------------------------------
    def at_resolution(self, width: int, height: int) -> Camera:
        """The same camera for an image rescaled to ``width x height`` (same aspect ratio only)."""
        if (width, height) == (self.width, self.height):
            return self
        sx, sy = width / self.width, height / self.height
        if abs(sx - sy) > 1e-9:
            raise CalibrationError(
                f"camera {self.name!r} is calibrated for {self.width}x{self.height}; {width}x{height} has another "
                f"aspect ratio. Use a resolution that scales the calibration uniformly (e.g. "
                f"{self.width // 2}x{self.height // 2}) or recalibrate at {width}x{height}."
            )
        K = self.K.copy()
        K[0, 0] *= sx
        K[1, 1] *= sx
        K[0, 2] = (K[0, 2] + 0.5) * sx - 0.5
        K[1, 2] = (K[1, 2] + 0.5) * sx - 0.5
        return Camera(self.name, K, self.R, self.t, width, height, self.dist)

    def project(self, points: np.ndarray) -> np.ndarray:
        """Pixel coordinates ``(N, 2)`` of world points ``(N, 3)``, through ``cv2.projectPoints``."""
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 1, 3)
        rvec, _ = cv2.Rodrigues(self.R)
        uv, _ = cv2.projectPoints(pts, rvec, self.t, self.K, self.dist)
        return uv.reshape(-1, 2)

    def normalized_coordinates(self) -> np.ndarray:
        """Undistorted normalised coordinates ``(x/z, y/z)`` of every pixel centre, ``(H, W, 2)``.

        Distortion is inverted with ``cv2.undistortPoints``, so the ray ``(x/z, y/z, 1)`` through pixel
        (u, v) hits the world points that ``project`` maps to (u, v).
        """
        u, v = np.meshgrid(np.arange(self.width, dtype=np.float64), np.arange(self.height, dtype=np.float64))
        if self.has_distortion:
            pix = np.stack([u.ravel(), v.ravel()], axis=1).reshape(-1, 1, 2)
            norm = cv2.undistortPoints(pix, self.K, self.dist).reshape(self.height, self.width, 2)
        else:
            norm = np.stack([(u - self.cx) / self.fx, (v - self.cy) / self.fy], axis=2)
        return norm

    def pixel_rays(self) -> np.ndarray:
        """Unit ray directions in world coordinates through every pixel centre, ``(H * W, 3)`` row-major."""
        norm = self.normalized_coordinates().reshape(-1, 2)
        dirs_cam = np.concatenate([norm, np.ones((norm.shape[0], 1))], axis=1)
        dirs_cam /= np.linalg.norm(dirs_cam, axis=1, keepdims=True)
        return dirs_cam @ self.R  # (R^T d)^T for each row


class CameraRig(Sequence[Camera]):
    """An ordered set of cameras that share one image size."""

    def __init__(self, cameras: Sequence[Camera]):
        cameras = tuple(cameras)
        if not cameras:
            raise CalibrationError("a camera rig needs at least one camera")
        sizes = {(c.width, c.height) for c in cameras}
        if len(sizes) > 1:
            raise CalibrationError(f"all cameras of a rig must share one image size, got {sorted(sizes)}")
        names = [c.name for c in cameras]
        if len(set(names)) != len(names):
            raise CalibrationError(f"camera names must be unique, got {names}")
        self._cameras = cameras

    def __getitem__(self, index):
        if isinstance(index, slice):
            return CameraRig(self._cameras[index])
        return self._cameras[index]

    def __len__(self) -> int:
        return len(self._cameras)

    def __iter__(self) -> Iterator[Camera]:
        return iter(self._cameras)

    def __repr__(self) -> str:
        return f"CameraRig({', '.join(self.names)}; {self.width}x{self.height})"

    @property
    def names(self) -> list[str]:
        return [c.name for c in self._cameras]

    @property
    def width(self) -> int:
        return self._cameras[0].width

    @property
    def height(self) -> int:
        return self._cameras[0].height

    def at_resolution(self, width: int, height: int) -> CameraRig:
        """The rig for images rescaled to ``width x height``; see :meth:`Camera.at_resolution`."""
        return CameraRig([c.at_resolution(width, height) for c in self._cameras])

    def select(self, which: int | Sequence[str]) -> CameraRig:
        """The first ``which`` cameras, or the cameras with the given names, in that order."""
        if isinstance(which, (int, np.integer)):
            if not 1 <= which <= len(self):
                raise CalibrationError(f"asked for {which} cameras; this rig has 1 to {len(self)}: {self.names}")
            return CameraRig(self._cameras[: int(which)])
        by_name = {c.name: c for c in self._cameras}
        missing = [n for n in which if n not in by_name]
        if missing:
            raise CalibrationError(f"unknown camera name(s) {missing}; this rig has {self.names}")
        return CameraRig([by_name[n] for n in which])

    # --- OpenCV calibration files ---------------------------------------------------------------------
    def save(self, path: str | Path) -> None:
        """Write the rig as an OpenCV FileStorage file (format from the extension: .yaml, .yml, .xml, .json)."""
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
        if not fs.isOpened():
            raise OutputError(f"cannot open calibration file {path} for writing; check that its folder exists and is "
                              "writable")
        fs.write("camera_count", len(self))
        fs.startWriteStruct("cameras", cv2.FileNode_SEQ)
        for cam in self._cameras:
            fs.startWriteStruct("", cv2.FileNode_MAP)
            fs.write("name", cam.name)
            fs.write("image_width", cam.width)
            fs.write("image_height", cam.height)
            fs.write("camera_matrix", cam.K)
            fs.write("distortion_coefficients", cam.dist.reshape(1, -1))
            fs.write("R", cam.R)
            fs.write("t", cam.t.reshape(3, 1))
            fs.endWriteStruct()
        fs.endWriteStruct()
        fs.release()

    @classmethod
    def load(cls, path: str | Path) -> CameraRig:
        """Read an OpenCV FileStorage calibration file (one camera at the top level, or a ``cameras`` list)."""
        path = Path(path)
        if not path.is_file():
            raise CalibrationError(f"calibration file {path} does not exist")
        try:
            fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
        except (cv2.error, SystemError) as exc:  # OpenCV's parser raises either on malformed files
            raise CalibrationError(f"{path} is not a readable OpenCV FileStorage file (YAML, XML or JSON written by "
                                   "cv2.FileStorage or CameraRig.save)") from exc
        if not fs.isOpened():
            raise CalibrationError(f"{path} is not a readable OpenCV FileStorage file (YAML/XML/JSON)")
        try:
            seq = fs.getNode("cameras")
            if seq.isSeq():
                cams = [_camera_from_node(seq.at(i), path, f"camera{i}") for i in range(seq.size())]
            else:
                cams = [_camera_from_node(fs.root(), path, path.stem)]
        except cv2.error as exc:  # a matrix whose data does not fill its rows x cols, a field of the wrong type
            reason = str(exc).strip().splitlines()[-1] if str(exc).strip() else "OpenCV cannot read it"
            raise CalibrationError(f"{path}: a matrix of the calibration cannot be read ({reason}); check that each "
                                   "matrix's data holds rows x cols numbers") from None
        finally:
            fs.release()
        return cls(cams)


def _camera_from_node(node: cv2.FileNode, path: Path, default_name: str) -> Camera:
    def first(*keys: str) -> cv2.FileNode | None:
        for key in keys:
            child = node.getNode(key)
            if not child.empty():
                return child
        return None

    def required(what: str, *keys: str) -> cv2.FileNode:
        child = first(*keys)
        if child is None:
            raise CalibrationError(
                f"{path}: camera {default_name!r} has no {what} (expected one of the keys {', '.join(keys)})"
            )
        return child

    name_node = first("name")
    name = name_node.string() if name_node is not None else default_name
    K = required("camera matrix", "camera_matrix", "K", "cameraMatrix").mat()
    dist_node = first("distortion_coefficients", "dist_coeffs", "D", "distCoeffs")
    dist = np.zeros(0) if dist_node is None else dist_node.mat()
    if dist is None:
        dist = np.zeros(0)
    r_node = first("R", "rotation_matrix")
    if r_node is not None:
        R = r_node.mat()
    else:
        rvec = required("rotation (R or rvec)", "rvec", "R").mat()
        R, _ = cv2.Rodrigues(np.asarray(rvec, dtype=np.float64).reshape(3, 1))
    t = required("translation", "t", "tvec", "T").mat()
    size_node = first("image_size")
    if size_node is not None:
        size = size_node.mat()
        if size is None:
            size = [size_node.at(i).real() for i in range(size_node.size())]
        width, height = (int(round(float(v))) for v in np.asarray(size).ravel()[:2])
    else:
        width = int(required("image width", "image_width").real())
        height = int(required("image height", "image_height").real())
    if K is None or t is None or R is None:
        raise CalibrationError(f"{path}: camera {name!r} has a matrix field that is not an OpenCV matrix")
    return Camera(name=name, K=K, R=R, t=np.asarray(t).ravel(), width=width, height=height, dist=dist)


def rig_from_mjcf(model: mujoco.MjModel, qpos: np.ndarray, width: int, height: int,
                  names: Sequence[str] | None = None) -> CameraRig:
    """The MJCF's own cameras (all, or those named), posed at ``qpos``, as OpenCV cameras of the given size."""
    if model.ncam == 0:
        raise CalibrationError("this MJCF defines no <camera>; pass cameras=1|2|3, a CameraRig or a calibration file")
    data = mujoco.MjData(model)
    data.qpos[:] = qpos
    mujoco.mj_kinematics(model, data)
    mujoco.mj_camlight(model, data)
    all_names = [model.camera(i).name or f"camera{i}" for i in range(model.ncam)]
    wanted = all_names if names is None else list(names)
    cams = []
    flip = np.diag([1.0, -1.0, -1.0])  # MuJoCo cameras look along -z with y up; OpenCV along +z with y down
    for name in wanted:
        if name not in all_names:
            raise CalibrationError(f"the MJCF has no camera {name!r}; it has {all_names}")
        i = all_names.index(name)
        if np.any(model.cam_sensorsize[i] > 0):
            raise CalibrationError(
                f"MJCF camera {name!r} uses sensorsize/focal intrinsics, which silenv does not read; "
                "give it a fovy, or pass an OpenCV calibration file instead"
            )
        R = flip @ data.cam_xmat[i].reshape(3, 3).T
        t = -R @ data.cam_xpos[i]
        fy = 0.5 * height / np.tan(np.radians(model.cam_fovy[i]) / 2)
        K = np.array([[fy, 0, (width - 1) / 2], [0, fy, (height - 1) / 2], [0, 0, 1.0]])
        cams.append(Camera(name=name, K=K, R=R, t=t, width=width, height=height))
    return CameraRig(cams)
