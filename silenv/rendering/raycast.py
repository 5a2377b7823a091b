"""Silhouettes by casting one ray per pixel with ``mujoco.mj_multiRay``: no OpenGL needed.

Rays go through pixel centres, with lens distortion inverted by OpenCV, so this backend honours the full
OpenCV camera model (``fx != fy``, any principal point, distortion). Static geoms (floors, scenery) and
geom groups 3-5 are excluded from the rays, matching :attr:`Scene.silhouette_geoms`.

MuJoCo releases the GIL while casting, so the (pose, camera) images of a call are spread over a small
thread pool (``threads``, default: the CPU count, at most 4), each thread with its own ``MjData``.
"""

from __future__ import annotations

import os
import threading
from concurrent.futures import ThreadPoolExecutor

import mujoco
import numpy as np

from silenv.kinematics import GeomFrames
from silenv.rendering.base import Renderer, register_backend
from silenv.scene import Scene

__all__ = ["RaycastRenderer"]

_GEOMGROUP = np.array([1, 1, 1, 0, 0, 0], dtype=np.uint8)
_CUTOFF = 1e6


@register_backend("raycast")
class RaycastRenderer(Renderer):
    """Ray casting through every pixel; cost grows with pixels x cameras, not with scene complexity."""

    def __init__(self, scene: Scene, resolution: tuple[int, int] | str = (80, 60), threads: int | None = None):
        super().__init__(scene, resolution)
        self.threads = max(1, min(4, os.cpu_count() or 1) if threads is None else int(threads))
        self._origins = [np.ascontiguousarray(c.center, dtype=np.float64) for c in self.rig]
        self._rays = [np.ascontiguousarray(c.pixel_rays().ravel()) for c in self.rig]
        self._n_rays = self.width * self.height
        # geom id -> part id, shifted by one so that "no hit" (-1) maps to background (-1)
        self._part_of_geom = np.concatenate([[-1], scene.geom_part]).astype(np.int16)
        self._local = threading.local()
        self._pool: ThreadPoolExecutor | None = None
        self._pid = os.getpid()

    def _render_parts(self, frames: GeomFrames, out: np.ndarray) -> None:
        if self._pid != os.getpid():  # a forked child: threads and their data are not inherited
            self._local, self._pool, self._pid = threading.local(), None, os.getpid()
        units = [(b, c) for b in range(len(frames)) for c in range(self.n_cameras)]
        workers = min(self.threads, len(units))
        if workers == 1:
            self._cast(frames, out, units)
            return
        if self._pool is None:
            self._pool = ThreadPoolExecutor(self.threads, thread_name_prefix="silenv-raycast")
        chunks = np.array_split(np.arange(len(units)), workers)
        jobs = [self._pool.submit(self._cast, frames, out, [units[i] for i in chunk]) for chunk in chunks]
        for job in jobs:
            job.result()

    def _cast(self, frames: GeomFrames, out: np.ndarray, units: list[tuple[int, int]]) -> None:
        m, local = self.scene.model, self._local
        if not hasattr(local, "data"):
            local.data = mujoco.MjData(m)
            local.geomid = np.empty(self._n_rays, dtype=np.int32)
            local.dist = np.empty(self._n_rays, dtype=np.float64)
        d, geomid, dist = local.data, local.geomid, local.dist
        posed = -1
        for b, c in units:
            if b != posed:  # mj_multiRay culls with body frames too: let MuJoCo pose all of its data
                d.qpos[:] = frames.qpos[b]
                mujoco.mj_kinematics(m, d)
                posed = b
            mujoco.mj_multiRay(m, d, self._origins[c], self._rays[c], _GEOMGROUP, 0, -1, geomid, dist, None,
                               self._n_rays, _CUTOFF)
            out[b, c] = self._part_of_geom[geomid + 1].reshape(self.height, self.width)

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True)
        self._pool = None
        self._local = threading.local()

    def __getstate__(self) -> dict:
        state = super().__getstate__()
        state.pop("_local", None)  # thread-local data does not pickle; made again on arrival
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._local = threading.local()
