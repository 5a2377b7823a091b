"""Silhouettes from MuJoCo's own OpenGL segmentation rendering (EGL or OSMesa when headless).

Multisampling is turned off on the model (``vis.quality.offsamples = 0``) so every pixel carries exactly
one geom id: the silhouettes are binary with no blended edges. The OpenGL camera is set from the OpenCV
calibration (position, orientation and an off-centre frustum for the principal point). OpenGL draws a
pinhole with square pixels, so cameras with lens distortion or ``fx != fy`` are refused: use the
``raycast`` backend for them, or undistort the masks and calibrate with square pixels.

The OpenGL backend is chosen where the context is made: ``MUJOCO_GL`` (``egl``, ``osmesa``, ``glfw``) when
set, else EGL on Linux without a display (MuJoCo's default, GLFW, needs one), else MuJoCo's default.
Importing silenv sets nothing in the environment.
"""

from __future__ import annotations

import importlib
import os
import sys

import mujoco
import numpy as np

from silenv.core.exceptions import CalibrationError, RendererError
from silenv.model.cameras import Camera
from silenv.model.kinematics import GeomFrames
from silenv.model.scene import Scene
from silenv.rendering.base import Renderer, register_backend

__all__ = ["MujocoRenderer", "gl_context_class"]

_SQUARE_PIXEL_TOL = 1e-6
_gl_process: int | None = None  # the process that made the first OpenGL context


def gl_context_class() -> type:
    """The class of OpenGL context to make: ``MUJOCO_GL``'s when set, EGL on headless Linux, else MuJoCo's."""
    backend = os.environ.get("MUJOCO_GL", "").strip().lower()
    if not backend and sys.platform.startswith("linux") and not os.environ.get("DISPLAY"):
        backend = "egl"
    if backend in ("egl", "osmesa"):
        return importlib.import_module(f"mujoco.{backend}").GLContext
    return mujoco.GLContext


@register_backend("mujoco")
class MujocoRenderer(Renderer):
    """MuJoCo segmentation rendering; the GL context is made on first render, in the rendering process."""

    def __init__(self, scene: Scene, resolution: tuple[int, int] | str = (80, 60)):
        super().__init__(scene, resolution)
        for cam in self.rig:
            if cam.has_distortion:
                raise CalibrationError(
                    f"camera {cam.name!r} has lens distortion, which the 'mujoco' backend cannot draw; use "
                    "backend='raycast', or undistort the masks (cv2.undistort) and drop the coefficients"
                )
            if abs(cam.fx - cam.fy) > _SQUARE_PIXEL_TOL * cam.fy:
                raise CalibrationError(
                    f"camera {cam.name!r} has fx={cam.fx:.4f} != fy={cam.fy:.4f}; OpenGL renders square pixels. "
                    "Use backend='raycast' for this calibration."
                )
        extent = float(scene.model.stat.extent) or 1.0
        self._near = 0.02 * extent
        self._far = 100.0 * extent + max(float(np.linalg.norm(c.center)) for c in self.rig)
        self._ctx = None
        self._pid = os.getpid()

    def _setup(self) -> None:
        global _gl_process
        if _gl_process is not None and _gl_process != os.getpid():
            raise RendererError(
                f"this process was forked from process {_gl_process} after that one made an OpenGL context, and "
                "EGL cannot be used across fork (it hangs or draws garbage). Start workers with the 'spawn' method "
                "(multiprocessing.get_context('spawn'); gymnasium: vector_kwargs={'context': 'spawn'}), or fork "
                "before the first 'mujoco' render; the 'raycast' backend has no such limit."
            )
        m = self.scene.model
        m.vis.global_.offwidth = max(m.vis.global_.offwidth, self.width)
        m.vis.global_.offheight = max(m.vis.global_.offheight, self.height)
        m.vis.quality.offsamples = 0
        try:
            gl = gl_context_class()(self.width, self.height)
            gl.make_current()
        except Exception as exc:  # the GL backends raise a variety of errors
            raise RendererError(
                f"could not create an OpenGL context for the 'mujoco' backend ({exc}). On a headless machine use "
                "EGL (the default there; MUJOCO_GL=egl) or MUJOCO_GL=osmesa, and install libegl1 libegl-mesa0 "
                "libgl1-mesa-dri; or use backend='raycast', which needs no OpenGL."
            ) from exc
        self._gl, self._pid = gl, os.getpid()
        _gl_process = self._pid
        self._ctx = mujoco.MjrContext(m, mujoco.mjtFontScale.mjFONTSCALE_100)
        self._meshes_of = self.scene.shape.version  # the GL context holds the meshes as they are now
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._ctx)
        self._scn = mujoco.MjvScene(m, maxgeom=max(100, 2 * m.ngeom))
        for flag in (mujoco.mjtRndFlag.mjRND_SEGMENT, mujoco.mjtRndFlag.mjRND_IDCOLOR):
            self._scn.flags[flag] = 1
        for flag in (mujoco.mjtRndFlag.mjRND_SHADOW, mujoco.mjtRndFlag.mjRND_REFLECTION,
                     mujoco.mjtRndFlag.mjRND_SKYBOX, mujoco.mjtRndFlag.mjRND_FOG, mujoco.mjtRndFlag.mjRND_HAZE):
            self._scn.flags[flag] = 0
        self._opt = mujoco.MjvOption()
        self._free_cam = mujoco.MjvCamera()
        self._data = mujoco.MjData(m)
        self._rect = mujoco.MjrRect(0, 0, self.width, self.height)
        self._rgb = np.empty((self.height, self.width, 3), dtype=np.uint8)

    def _set_camera(self, cam: Camera) -> None:
        n = self._near
        top = n * (cam.cy + 0.5) / cam.fy
        bottom = -n * (cam.height - 0.5 - cam.cy) / cam.fy
        center = n * ((cam.width - 1) / 2 - cam.cx) / cam.fx
        for gl_cam in (self._scn.camera[0], self._scn.camera[1]):
            gl_cam.pos[:] = cam.center
            gl_cam.forward[:] = cam.R[2]
            gl_cam.up[:] = -cam.R[1]
            gl_cam.frustum_near = n
            gl_cam.frustum_far = self._far
            gl_cam.frustum_top = top
            gl_cam.frustum_bottom = bottom
            gl_cam.frustum_center = center
            gl_cam.frustum_width = 0.5 * n * cam.width / cam.fx
            gl_cam.orthographic = 0

    def _render_parts(self, frames: GeomFrames, out: np.ndarray) -> None:
        if self._ctx is None or self._pid != os.getpid():  # first use, or a forked child
            self._setup()
        self._gl.make_current()
        m, d, scn, rgb = self.scene.model, self._data, self._scn, self._rgb
        if self._meshes_of != self.scene.shape.version:  # shape parameters rescaled mesh vertices
            for mesh in range(m.nmesh):
                mujoco.mjr_uploadMesh(m, self._ctx, mesh)
            self._meshes_of = self.scene.shape.version
        for b in range(len(frames)):
            d.qpos[:] = frames.qpos[b]
            mujoco.mj_kinematics(m, d)
            mujoco.mjv_updateScene(m, d, self._opt, None, self._free_cam, mujoco.mjtCatBit.mjCAT_DYNAMIC, scn)
            # scene geom segid + 1 -> part id (0 is the background colour)
            lut = np.full(scn.ngeom + 1, -1, dtype=np.int16)
            for g in scn.geoms[: scn.ngeom]:
                if g.objtype == mujoco.mjtObj.mjOBJ_GEOM and g.segid >= 0:
                    lut[g.segid + 1] = self.scene.geom_part[g.objid]
            for c, cam in enumerate(self.rig):
                self._set_camera(cam)
                mujoco.mjr_render(self._rect, scn, self._ctx)
                mujoco.mjr_readPixels(rgb, None, self._rect, self._ctx)
                seg = rgb[::-1, :, 0].astype(np.int32)
                seg |= rgb[::-1, :, 1].astype(np.int32) << 8
                seg |= rgb[::-1, :, 2].astype(np.int32) << 16
                out[b, c] = lut[seg]

    def close(self) -> None:
        if self._ctx is not None and self._pid == os.getpid():
            self._ctx.free()
            self._gl.free()
        self._ctx = None
        for attr in ("_gl", "_scn", "_opt", "_free_cam", "_data", "_rect", "_rgb"):
            self.__dict__.pop(attr, None)
