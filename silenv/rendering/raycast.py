"""Silhouettes by casting one ray per pixel with ``mujoco.mj_multiRay``: no OpenGL needed.

Rays go through pixel centres, with lens distortion inverted by OpenCV, so this backend honours the full
OpenCV camera model (``fx != fy``, any principal point, distortion). Static geoms (floors, scenery) and
geom groups 3-5 are excluded from the rays, matching :attr:`Scene.silhouette_geoms`.

MuJoCo releases the GIL while casting, so the (pose, camera) images of a call are shared out between
``threads`` threads (default :func:`silenv.core.threads.default_threads`, at most 4) of silenv's render pool
(:class:`silenv.core.threads.ThreadPool`), each thread with its own ``MjData``.
"""

from __future__ import annotations

import threading

import mujoco
import numpy as np

from silenv.core.threads import ThreadPool, check_threads, default_threads
from silenv.model.kinematics import GeomFrames
from silenv.model.scene import Scene
from silenv.rendering.base import Renderer, register_backend

__all__ = ["RaycastRenderer"]

_POOL = ThreadPool()

_GEOMGROUP = np.array([1, 1, 1, 0, 0, 0], dtype=np.uint8)
_CUTOFF = 1e6


@register_backend("raycast")
class RaycastRenderer(Renderer):
    """Ray casting through every pixel; cost grows with pixels x cameras, not with scene complexity."""

    def __init__(self, scene: Scene, resolution: tuple[int, int] | str = (80, 60), threads: int | None = None):
        super().__init__(scene, resolution)
        given = check_threads(threads, "backend option 'threads'")
        self.threads = min(4, default_threads()) if given is None else given
        self._origins = [np.ascontiguousarray(c.center, dtype=np.float64) for c in self.rig]
        self._rays = [np.ascontiguousarray(c.pixel_rays().ravel()) for c in self.rig]
        self._n_rays = self.width * self.height
        # geom id -> part id, shifted by one so that "no hit" (-1) maps to background (-1)
        self._part_of_geom = np.concatenate([[-1], scene.geom_part]).astype(np.int16)
        self._local = threading.local()

    def _render_parts(self, frames: GeomFrames, out: np.ndarray) -> None:
        units = [(b, c) for b in range(len(frames)) for c in range(self.n_cameras)]
        _POOL.run(lambda first, last: self._cast(frames, out, units[first:last]), len(units), self.threads,
                  -(-len(units) // self.threads))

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
        self._local = threading.local()

    def __getstate__(self) -> dict:
        state = super().__getstate__()
        state.pop("_local", None)  # thread-local data does not pickle; made again on arrival
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._local = threading.local()
