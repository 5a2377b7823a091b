"""The ``fast`` backend: compiled analytic silhouettes, batched over poses and cameras, counts fused in.

Pixels are decided exactly as the ``raycast`` backend decides them (the ray through each pixel centre,
lens distortion inverted by OpenCV), but by numba-compiled analytic tests against the model's
primitives (spheres, capsules, ellipsoids, cylinders, boxes) and by triangle rasterisation of its
meshes, with image-space culling; see :mod:`silenv.rendering._raster`. :meth:`count` returns the pixel
counts every error measure needs without writing an image.

Batches of at least ``parallel_units`` (pose, camera) images are shared out between ``threads``
threads (default :func:`silenv.core.threads.default_threads`: the cores this process may use); smaller ones
run in the calling thread, which is cheaper for the one- and two-pose calls of a greedy search (a
helper thread takes tens of microseconds to wake, the time of a few images). The threads are silenv's
own (:class:`silenv.core.threads.ThreadPool`, around a kernel that releases the GIL), not numba's OpenMP
layer: they sleep while idle instead of spinning, draw chunks of a batch as they come free, and work
the same in forked processes and from several Python threads at once.

Compiled code is cached on disk by numba (next to the package, or in ``NUMBA_CACHE_DIR``); the first
use in a fresh environment compiles for a few tens of seconds, later processes load it in well under
one (``silenv bench`` reports both).

Not supported (:func:`unsupported_reason` says which): planes, height fields, signed-distance and flex
geoms in the silhouette, and camera-relative details the other backends do not have either.
"""

from __future__ import annotations

import mujoco
import numpy as np

from silenv.core.checks import is_whole
from silenv.core.exceptions import OptionError, SceneError, UsageError
from silenv.core.threads import ThreadPool, check_threads, default_threads
from silenv.model.kinematics import GeomFrames
from silenv.model.scene import Scene
from silenv.rendering import _raster
from silenv.rendering.base import Renderer, register_backend
from silenv.rendering.counts import PixelCounts, Target

__all__ = ["FastRenderer", "unsupported_reason", "needs_compilation", "kernel_compilations", "PARALLEL_UNITS"]

_TYPES = {
    int(mujoco.mjtGeom.mjGEOM_SPHERE): _raster.SPHERE,
    int(mujoco.mjtGeom.mjGEOM_CAPSULE): _raster.CAPSULE,
    int(mujoco.mjtGeom.mjGEOM_ELLIPSOID): _raster.ELLIPSOID,
    int(mujoco.mjtGeom.mjGEOM_CYLINDER): _raster.CYLINDER,
    int(mujoco.mjtGeom.mjGEOM_BOX): _raster.BOX,
    int(mujoco.mjtGeom.mjGEOM_MESH): _raster.MESH,
}
# (pose, camera) units from which a batch is shared out between threads: measured with `silenv bench`
# (hand and body, 1-3 cameras, 80x60): below it a helper thread's wake-up costs more than it saves
PARALLEL_UNITS = 16
_MIN_CHUNK = 8
_POOL = ThreadPool()  # one per process, shared by every fast renderer


def needs_compilation() -> bool:
    """Whether the first ``fast`` render of this process will compile (numba has no usable disk cache).

    Only for telling people about the wait: it reads numba's cache index through private attributes and
    answers False when it cannot tell.
    """
    try:
        return not _raster.render_units._cache._cache_file._load_index()  # type: ignore[attr-defined]
    except Exception:  # numba's internals moved: say nothing rather than fail
        return False


def kernel_compilations() -> int:
    """How many times this process compiled the kernel rather than loading it from numba's disk cache."""
    return sum(_raster.render_units.stats.cache_misses.values())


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

    counts_groups = True

    def __init__(self, scene: Scene, resolution: tuple[int, int] | str = (80, 60), threads: int | None = None,
                 parallel_units: int = PARALLEL_UNITS):
        super().__init__(scene, resolution)
        reason = unsupported_reason(scene)
        if reason is not None:
            raise SceneError(f"{reason}; use backend='raycast' or 'mujoco' for this scene")
        given = check_threads(threads, "backend option 'threads'")
        self.threads = default_threads() if given is None else given
        if not is_whole(parallel_units) \
                or parallel_units < 1:
            raise OptionError(f"backend option 'parallel_units' must be a whole number of at least 1, got "
                              f"{parallel_units!r}")
        self.parallel_units = int(parallel_units)
        self._pack_cameras()
        self._geoms = scene.kinematics.geoms
        self._version: int | None = None
        self._no_weights = np.empty((0, 1, 1), dtype=np.float32)
        self._no_target = np.empty((self.n_cameras, 1, 1), dtype=np.uint8)
        self._no_images = np.empty((1, 1, 1, 1), dtype=np.uint8)
        self._image_shape = self.image_shape
        self._no_parts = np.empty((1, 1, 1, 1), dtype=np.int16)
        self._no_part_group = np.empty(0, dtype=np.int64)
        self._no_groups = np.empty((1, 1), dtype=np.int64)
        self._no_box = np.empty((1, 4), dtype=np.int64)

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
        # the kernel's arguments after the geom frames: the geometry, then the cameras
        self._fixed = (self._gtype, self._gpar, self._gpart, self._gmesh, self._mesh_vert, self._mesh_face, self._cam_r,
                       self._cam_t, self._cam_lin, self._xn, self._yn, self._tiles)
        self._version = self.scene.shape.version

    # --- the kernel -----------------------------------------------------------------------------------
    def _run(self, frames: GeomFrames, mode: int, target: Target | None,
             part_group: np.ndarray | None = None, n_groups: int = 0) -> tuple[np.ndarray, ...]:
        if self._version != self.scene.shape.version:
            self._pack_geoms()
        n, (c, h, w) = len(frames), self._image_shape
        if frames.geoms is not self._geoms and not np.array_equal(frames.geoms, self._geoms):
            raise UsageError("frames must hold the scene's silhouette geoms (Scene.kinematics poses them)")
        counts = np.empty((n, c, 2), dtype=np.int64)  # every unit writes its own entries
        weighted = np.empty((n, c))
        images = np.empty((n, c, h, w), dtype=np.uint8) if mode == _raster.MASK else self._no_images
        parts = np.empty((n, c, h, w), dtype=np.int16) if mode == _raster.PARTS else self._no_parts
        if target is None:
            tmask, weights = self._no_target, self._no_weights
        else:
            tmask = target.mask_bytes
            weights = self._no_weights if target.weights is None else target.weights
        if mode == _raster.GROUPS:
            assert target is not None and part_group is not None
            geom_group = np.where(part_group < 0, n_groups, part_group)[self._gpart]
            grouping = (geom_group, target.box, target.area, np.empty((n * c, n_groups + 1), dtype=np.int64))
        else:
            grouping = (self._no_part_group, self._no_box, self._no_part_group, self._no_groups)
        units = n * c
        if self.threads > 1 and units >= self.parallel_units:
            # each thread poses its own chunk of the batch, then draws it; chunks of whole poses, a quarter of a
            # thread's share (a descheduled thread holds little of the batch), of at least _MIN_CHUNK units
            # (drawing them outweighs the cost of handing a chunk out)
            pose_chunk = max(-(-_MIN_CHUNK // c), -(-n // (4 * self.threads)))
            if frames.computed:
                gpos, gmat = frames.pos, frames.mat
            else:
                gpos, gmat = np.empty((n, self._geoms.size, 3)), np.empty((n, self._geoms.size, 3, 3))
            pose = not frames.computed
            kinematics, qpos = self.scene.kinematics, frames.qpos
            kinematics.sync()
            fixed = self._fixed

            def work(first: int, last: int) -> None:
                if pose:
                    kinematics.compute_into(qpos[first:last], gpos[first:last], gmat[first:last])
                _raster.render_units(first * c, last * c, gpos, gmat, *fixed, mode, tmask, weights, counts, weighted,
                                     images, parts, *grouping)

            _POOL.run(work, n, self.threads, pose_chunk)
            if pose:
                frames.assign(gpos, gmat)
        else:
            _raster.render_units(0, units, frames.pos, frames.mat, *self._fixed, mode, tmask, weights, counts, weighted,
                                 images, parts, *grouping)
        return counts, weighted, images, parts, grouping[3]

    def _render_parts(self, frames: GeomFrames, out: np.ndarray) -> None:
        out[:] = self._run(frames, _raster.PARTS, None)[3]

    def _render_masks(self, frames: GeomFrames, out: np.ndarray) -> None:
        out[:] = self._run(frames, _raster.MASK, None)[2].view(bool)

    def _count(self, frames: GeomFrames, target: Target, images: bool) -> tuple[PixelCounts, np.ndarray | None]:
        counts, weighted, imgs, _, _ = self._run(frames, _raster.MASK if images else _raster.COUNT, target)
        result = PixelCounts.of_pairs(counts, target, weighted if target.weights is not None else None)
        return result, (imgs.view(bool) if images else None)

    def _count_groups(self, frames: GeomFrames, target: Target, part_group: np.ndarray,
                      n_groups: int) -> tuple[PixelCounts, np.ndarray]:
        counts, weighted, _, _, groups = self._run(frames, _raster.GROUPS, target, part_group, n_groups)
        result = PixelCounts.of_pairs(counts, target, weighted if target.weights is not None else None)
        return result, groups.reshape(len(frames), self.n_cameras, n_groups + 1).sum(axis=1)

    def __repr__(self) -> str:
        return f"{super().__repr__()[:-1]}, {self.threads} threads)"

