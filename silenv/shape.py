"""Shape parameters: a global scale and per-segment length scales, applied to a loaded model in place.

A *segment* is a list of bodies (the palm, the three phalanges of a finger, an arm). Scaling a segment by
``s`` moves the child bodies of its bodies ``s`` times further along their offsets, moves its geoms and
sites likewise, and lengthens its geoms: capsules and cylinders along their axis (radius kept), boxes,
ellipsoids and spheres in every dimension. The global ``scale`` multiplies every offset and size.

Only primitive geoms can be rescaled at run time: a mesh geom in a scaled segment raises ``ValueError``.
The model's bounding data (``geom_rbound``, ``geom_aabb`` and the bodies' bounding-volume hierarchies
``bvh_aabb``), which ray casting culls with, is kept in step, and so are the bodies' inertial frames
(``body_ipos``). MuJoCo's compiler marks geoms and sites that sit
on their body's frame or inertial frame (``geom_sameframe``, ``site_sameframe``) and then ignores their
offsets; those marks are cleared when the parameters are made, so scaled offsets always count.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import mujoco
import numpy as np

from silenv.exceptions import SceneError

__all__ = ["ShapeParameters"]

_SPHERE, _CAPSULE, _ELLIPSOID, _CYLINDER, _BOX, _MESH = (
    int(g) for g in (mujoco.mjtGeom.mjGEOM_SPHERE, mujoco.mjtGeom.mjGEOM_CAPSULE, mujoco.mjtGeom.mjGEOM_ELLIPSOID,
                     mujoco.mjtGeom.mjGEOM_CYLINDER, mujoco.mjtGeom.mjGEOM_BOX, mujoco.mjtGeom.mjGEOM_MESH)
)
_AXIAL = (_CAPSULE, _CYLINDER)
_UNIFORM = (_BOX, _ELLIPSOID, _SPHERE)


class ShapeParameters:
    """Names and current values of a model's shape parameters; ``apply`` rewrites the model geometry."""

    def __init__(self, model: mujoco.MjModel, segments: Mapping[str, Sequence[str]]):
        self._model = model
        self._base = {
            key: getattr(model, key).copy()
            for key in ("body_pos", "body_ipos", "geom_pos", "geom_size", "site_pos", "geom_rbound", "geom_aabb")
        }
        model.geom_sameframe[:] = 0  # the same frames, computed from the offsets (see the module docstring)
        model.site_sameframe[:] = 0
        self.segments: dict[str, np.ndarray] = {}
        for seg, bodies in segments.items():
            if seg == "scale":
                raise SceneError("'scale' is the global shape parameter; a segment cannot be called so")
            ids = []
            for b in bodies:
                bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, b)
                if bid < 0:
                    raise SceneError(f"shape segment {seg!r} names body {b!r}, which the model does not have")
                ids.append(bid)
            self.segments[seg] = np.asarray(ids, dtype=np.int64)
        self._values = {name: 1.0 for name in self.names}
        self.version = 0  # bumped by every apply(): anything derived from the geometry compares it

    @property
    def names(self) -> list[str]:
        return ["scale", *self.segments]

    def adopt(self, other: ShapeParameters) -> None:
        """Take ``other``'s unscaled geometry and values (this model being a copy of ``other``'s, as it is now)."""
        if other.names != self.names:
            raise SceneError(f"shape parameters {other.names} do not fit this model's {self.names}")
        self._base = {key: value.copy() for key, value in other._base.items()}
        self._values = other.values
        self.version += 1

    def touch(self) -> None:
        """Record that the model's geometry was edited outside :meth:`apply` (bumps :attr:`version`)."""
        update_bvh(self._model)
        self.version += 1

    @property
    def values(self) -> dict[str, float]:
        return dict(self._values)

    def apply(self, values: Mapping[str, float]) -> None:
        """Set some parameters (others keep their value) and rewrite the model's geometry from its base."""
        unknown = sorted(set(values) - set(self.names))
        if unknown:
            raise SceneError(f"unknown shape parameter(s) {unknown}; this scene has {self.names}")
        for name, v in values.items():
            if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, float, np.integer, np.floating)) \
                    or not np.isfinite(v) or v <= 0:
                raise SceneError(f"shape parameter {name!r} must be a positive finite scale, got {v}")
        new = {**self._values, **{k: float(v) for k, v in values.items()}}
        m, base = self._model, self._base
        body_pos = base["body_pos"] * new["scale"]
        body_ipos = base["body_ipos"] * new["scale"]
        geom_pos = base["geom_pos"] * new["scale"]
        geom_size = base["geom_size"] * new["scale"]
        site_pos = base["site_pos"] * new["scale"]
        for seg, bodies in self.segments.items():
            s = new[seg]
            if s == 1.0:
                continue
            children = np.isin(m.body_parentid, bodies)
            children[0] = False
            body_pos[children] *= s
            body_ipos[bodies] *= s
            geoms = np.isin(m.geom_bodyid, bodies)
            if np.any(m.geom_type[geoms] == _MESH):
                raise SceneError(f"segment {seg!r} has mesh geoms, which cannot be rescaled at run time")
            geom_pos[geoms] *= s
            axial = geoms & np.isin(m.geom_type, _AXIAL)
            uniform = geoms & np.isin(m.geom_type, _UNIFORM)
            geom_size[axial, 1] *= s
            geom_size[uniform] *= s
            site_pos[np.isin(m.site_bodyid, bodies)] *= s
        if new["scale"] != 1.0 and np.any(m.geom_type == _MESH):
            raise SceneError("this model has mesh geoms, which cannot be rescaled at run time")
        m.body_pos[:] = body_pos
        m.body_ipos[:] = body_ipos
        m.geom_pos[:] = geom_pos
        m.geom_size[:] = geom_size
        m.site_pos[:] = site_pos
        self._update_bounds(geom_size)
        update_bvh(m)
        self._values = new
        self.version += 1

    def _update_bounds(self, size: np.ndarray) -> None:
        m = self._model
        rbound = self._base["geom_rbound"].copy()
        aabb = self._base["geom_aabb"].copy()
        t = m.geom_type
        r, h = size[:, 0], size[:, 1]
        sel = t == _SPHERE
        rbound[sel] = r[sel]
        aabb[sel, 3:] = r[sel, None]
        sel = t == _CAPSULE
        rbound[sel] = r[sel] + h[sel]
        aabb[sel, 3:] = np.stack([r[sel], r[sel], r[sel] + h[sel]], axis=1)
        sel = t == _CYLINDER
        rbound[sel] = np.hypot(r[sel], h[sel])
        aabb[sel, 3:] = np.stack([r[sel], r[sel], h[sel]], axis=1)
        sel = (t == _BOX) | (t == _ELLIPSOID)
        rbound[sel] = np.linalg.norm(size[sel], axis=1) if np.any(sel) else rbound[sel]
        aabb[sel, 3:] = size[sel]
        sel = t == _ELLIPSOID
        rbound[sel] = size[sel].max(axis=1) if np.any(sel) else rbound[sel]
        m.geom_rbound[:] = rbound
        m.geom_aabb[:] = aabb


def update_bvh(model: mujoco.MjModel) -> None:
    """Recompute ``model.bvh_aabb`` from the current geom offsets and boxes, as MuJoCo's compiler does.

    A body's hierarchy lives in its inertial frame; a leaf bounds one geom's box (``geom_aabb``), an inner
    node the union of its two children (``bvh_child``, indices relative to the body's first node).
    """
    m = model
    for body in np.flatnonzero(m.body_bvhnum > 0):
        first = int(m.body_bvhadr[body])
        flat = np.empty(9)
        mujoco.mju_quat2Mat(flat, m.body_iquat[body])
        r_inertial = flat.reshape(3, 3)

        def node_box(node: int, body=body, first=first, r_inertial=r_inertial) -> tuple[np.ndarray, np.ndarray]:
            geom = int(m.bvh_nodeid[node])
            if geom >= 0:
                r_geom = np.empty(9)
                mujoco.mju_quat2Mat(r_geom, m.geom_quat[geom])
                rot = r_inertial.T @ r_geom.reshape(3, 3)
                centre = rot @ m.geom_aabb[geom, :3] + r_inertial.T @ (m.geom_pos[geom] - m.body_ipos[body])
                half = np.abs(rot) @ m.geom_aabb[geom, 3:]
                lo, hi = centre - half, centre + half
            else:
                boxes = [node_box(first + int(child)) for child in m.bvh_child[node] if child >= 0]
                lo = np.min([b[0] for b in boxes], axis=0)
                hi = np.max([b[1] for b in boxes], axis=0)
            m.bvh_aabb[node, :3] = (lo + hi) / 2
            m.bvh_aabb[node, 3:] = (hi - lo) / 2
            return lo, hi

        node_box(first)
