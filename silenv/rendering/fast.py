"""The ``fast`` backend: compiled analytic silhouettes, batched over poses and cameras, counts fused in.

Pixels are decided exactly as the ``raycast`` backend decides them (the ray through each pixel centre,
lens distortion inverted by OpenCV), but by numba-compiled analytic tests against the model's
primitives (spheres, capsules, ellipsoids, cylinders, boxes) and by triangle rasterisation of its
meshes, with image-space culling; see :mod:`silenv.rendering._raster`. :meth:`count` returns the pixel
counts every error measure needs without writing an image.

Batches of at least ``parallel_units`` (pose, camera) images are spread over numba's threads
(``threads``, default all cores); smaller ones run in the calling thread, which is cheaper for the
one- and two-pose calls of a greedy search. Calls from several Python threads at once are serialised.
A process forked after its parent ran numba's GNU OpenMP threads (vector-env workers started with
``fork``) renders in its own thread only, since OpenMP cannot start threads there; its parallelism is
the other worker processes.

Compiled code is cached on disk by numba (next to the package, or in ``NUMBA_CACHE_DIR``); the first
use in a fresh environment compiles for a few tens of seconds, later processes load it in well under
one (``silenv bench`` reports both).

Not supported (:func:`unsupported_reason` says which): planes, height fields, signed-distance and flex
geoms in the silhouette, and camera-relative details the other backends do not have either.
"""

from __future__ import annotations

import os
import threading

import mujoco
import numba
import numpy as np

from silenv.exceptions import OptionError, SceneError, UsageError
from silenv.kinematics import GeomFrames
from silenv.measures import PixelCounts, Target
from silenv.rendering import _raster
from silenv.rendering.base import Renderer, register_backend
from silenv.scene import Scene

__all__ = ["FastRenderer", "unsupported_reason", "needs_compilation"]

_TYPES = {
    int(mujoco.mjtGeom.mjGEOM_SPHERE): _raster.SPHERE,
    int(mujoco.mjtGeom.mjGEOM_CAPSULE): _raster.CAPSULE,
    int(mujoco.mjtGeom.mjGEOM_ELLIPSOID): _raster.ELLIPSOID,
    int(mujoco.mjtGeom.mjGEOM_CYLINDER): _raster.CYLINDER,
    int(mujoco.mjtGeom.mjGEOM_BOX): _raster.BOX,
    int(mujoco.mjtGeom.mjGEOM_MESH): _raster.MESH,
}
_LOCK = threading.Lock()  # numba's workqueue thread pool must not be entered from two threads at once
_threads_started = False  # this process has launched numba's threads
_serial_only = False  # this process was forked after its parent launched GNU OpenMP threads


def _after_fork_in_child() -> None:
    """GNU OpenMP (numba's usual layer on Linux) cannot start threads in a process forked after it ran."""
    global _serial_only, _threads_started
    if _threads_started and numba.threading_layer() == "omp":
        _serial_only = True
    _threads_started = False


os.register_at_fork(after_in_child=_after_fork_in_child)


def needs_compilation() -> bool:
    """Whether the first ``fast`` render of this process will compile (numba has no usable disk cache).

    Only for telling people about the wait: it reads numba's cache index through private attributes and
    answers False when it cannot tell.
    """
    try:
        return all(not kernel._cache._cache_file._load_index()  # type: ignore[attr-defined]
                   for kernel in (_raster.render_serial, _raster.render_parallel))
    except Exception:  # numba's internals moved: say nothing rather than fail
        return False


def unsupported_reason(scene: Scene) -> str | None:
    """Why the ``fast`` backend cannot draw this scene's silhouette, or None when it can."""
    m = scene.model
    for g in np.flatnonzero(scene.silhouette_geoms):
        t = int(m.geom_type[g])
        if t not in _TYPES:
            kind = mujoco.mjtGeom(t).name.removeprefix("mjGEOM_").lower()
            return (f"geom {m.geom(int(g)).name or int(g)!r} is a {kind}, which the 'fast' backend does not draw "
                    "(it draws spheres, capsules, ellipsoids, cylinders, boxes and meshes)")
    if m.nflex:
        return "the model has flex objects, which the 'fast' backend does not draw"
    return None


@register_backend("fast")
class FastRenderer(Renderer):
    """Compiled analytic rasteriser; see the module docstring."""

    def __init__(self, scene: Scene, resolution: tuple[int, int] | str = (80, 60), threads: int | None = None,
                 parallel_units: int = 4):
        super().__init__(scene, resolution)
        reason = unsupported_reason(scene)
        if reason is not None:
            raise SceneError(f"{reason}; use backend='raycast' or 'mujoco' for this scene")
        cores = int(numba.config.NUMBA_NUM_THREADS)  # type: ignore[attr-defined]
        for name, value in (("threads", threads), ("parallel_units", parallel_units)):
            if value is not None and (isinstance(value, bool) or not isinstance(value, (int, np.integer))):
                raise OptionError(f"{name} must be a whole number, got {value!r}")
        self.threads = cores if threads is None else int(threads)
        if not 1 <= self.threads <= cores:
            raise OptionError(f"threads must be between 1 and {cores} (numba's thread count), got {threads}")
        if int(parallel_units) < 1:
            raise OptionError(f"parallel_units must be at least 1, got {parallel_units}")
        self.parallel_units = int(parallel_units)
        self._pack_cameras()
        self._geoms = scene.kinematics.geoms
        self._version: int | None = None
        self._no_weights = np.empty((0, 1, 1), dtype=np.float32)
        self._no_target = np.empty((self.n_cameras, 1, 1), dtype=np.uint8)

    # --- packing ------------------------------------------------------------------------------------------
    def _pack_cameras(self) -> None:
        h, w = self.height, self.width
        self._cam_r = np.stack([c.R for c in self.rig]).astype(np.float64)
        self._cam_t = np.stack([c.t for c in self.rig]).astype(np.float64)
        self._cam_lin = np.array([[c.fx, c.fy, c.cx, c.cy, 0.0 if c.has_distortion else 1.0] for c in self.rig])
        grids = np.stack([c.normalized_coordinates() for c in self.rig]).astype(np.float32)
        self._xn = np.ascontiguousarray(grids[..., 0])
        self._yn = np.ascontiguousarray(grids[..., 1])
        nty, ntx = -(-h // _raster.TILE), -(-w // _raster.TILE)
        tiles = np.empty((self.n_cameras, nty, ntx, 4), dtype=np.float32)
        for ty in range(nty):
            for tx in range(ntx):
                rows = slice(ty * _raster.TILE, (ty + 1) * _raster.TILE)
                cols = slice(tx * _raster.TILE, (tx + 1) * _raster.TILE)
                x, y = self._xn[:, rows, cols], self._yn[:, rows, cols]
                tiles[:, ty, tx] = np.stack([x.min(axis=(1, 2)), x.max(axis=(1, 2)), y.min(axis=(1, 2)),
                                             y.max(axis=(1, 2))], axis=1)
        self._tiles = tiles

    def _pack_geoms(self) -> None:
        """Geometry of the silhouette geoms; packed again whenever the scene's shape parameters change."""
        m, g = self.scene.model, self._geoms
        self._gtype = np.array([_TYPES[int(t)] for t in m.geom_type[g]], dtype=np.int64)
        self._gpar = np.concatenate([m.geom_size[g], m.geom_aabb[g]], axis=1).astype(np.float64)
        self._gpart = self.scene.geom_part[g].astype(np.int16)
        mesh = np.zeros((g.size, 4), dtype=np.int64)
        for k, geom in enumerate(g):
            if self._gtype[k] == _raster.MESH:
                i = int(m.geom_dataid[geom])
                mesh[k] = (m.mesh_vertadr[i], m.mesh_vertnum[i], m.mesh_faceadr[i], m.mesh_facenum[i])
        self._gmesh = mesh
        self._mesh_vert = np.ascontiguousarray(m.mesh_vert, dtype=np.float64).reshape(-1, 3)
        self._mesh_face = np.ascontiguousarray(m.mesh_face, dtype=np.int64).reshape(-1, 3)
        self._version = self.scene.shape.version

    # --- the kernel -----------------------------------------------------------------------------------
    def _run(self, frames: GeomFrames, mode: int, target: Target | None) -> tuple[np.ndarray, ...]:
        if self._version != self.scene.shape.version:
            self._pack_geoms()
        n, (c, h, w) = len(frames), self.image_shape
        if frames.geoms is not self._geoms and not np.array_equal(frames.geoms, self._geoms):
            raise UsageError("frames must hold the scene's silhouette geoms (Scene.kinematics poses them)")
        gpos, gmat = frames.pos, frames.mat
        counts = np.zeros((n, c, 2), dtype=np.int64)
        weighted = np.zeros((n, c))
        images = np.empty((n, c, h, w) if mode == _raster.MASK else (1, 1, 1, 1), dtype=np.uint8)
        parts = np.empty((n, c, h, w) if mode == _raster.PARTS else (1, 1, 1, 1), dtype=np.int16)
        if target is None:
            tmask, weights = self._no_target, self._no_weights
        else:
            tmask = target.mask.view(np.uint8)
            weights = self._no_weights if target.weights is None else target.weights
        args = (gpos, gmat, self._gtype, self._gpar, self._gpart, self._gmesh, self._mesh_vert, self._mesh_face,
                self._cam_r, self._cam_t, self._cam_lin, self._xn, self._yn, self._tiles, mode, tmask, weights,
                counts, weighted, images, parts)
        if self.threads > 1 and n * c >= self.parallel_units and not _serial_only:
            global _threads_started
            with _LOCK:
                if numba.get_num_threads() != self.threads:
                    numba.set_num_threads(self.threads)
                _threads_started = True
                _raster.render_parallel(*args)
        else:
            _raster.render_serial(*args)
        return counts, weighted, images, parts

    def _render_parts(self, frames: GeomFrames, out: np.ndarray) -> None:
        out[:] = self._run(frames, _raster.PARTS, None)[3]

    def _render_masks(self, frames: GeomFrames, out: np.ndarray) -> None:
        out[:] = self._run(frames, _raster.MASK, None)[2].view(bool)

    def _count(self, frames: GeomFrames, target: Target, images: bool) -> tuple[PixelCounts, np.ndarray | None]:
        counts, weighted, imgs, _ = self._run(frames, _raster.MASK if images else _raster.COUNT, target)
        result = PixelCounts(counts[..., 0], counts[..., 1], target.area, weighted if target.weights is not None
                             else None)
        return result, (imgs.view(bool) if images else None)

    def __repr__(self) -> str:
        return f"{super().__repr__()[:-1]}, {self.threads} threads)"

