"""Shape parameters: a global scale and per-segment length scales, applied to a loaded model in place.

A *segment* is a list of bodies (the palm, the three phalanges of a finger, an arm). Scaling a segment by
``s`` moves the child bodies of its bodies ``s`` times further along their offsets, moves its geoms and
sites likewise, and lengthens its geoms: capsules and cylinders along their axis (radius kept), boxes,
ellipsoids, spheres and meshes in every dimension. The global ``scale`` multiplies every offset and size
of the moving object (bodies not welded to the world): it grows about the object's root, so scenery and a
fixed base (and where the object hangs from it) stay where they are. A geom's factor is the product of
the global scale and those of the segments its body is in.

A mesh geom is scaled about its own frame (whose offset scales like any geom's), uniformly (an axis of
its own would need the segment's direction, which a body list does not give), by rewriting its mesh's
vertices (``mesh_vert``) and the mesh's bounding-volume hierarchy from copies kept at construction. Its
normals, extremal vertices and convex hull are invariant under a uniform scale and stay as they are;
so does the octree MuJoCo builds for signed-distance collisions only (``oct_*``), which no silhouette
uses. Vertices belong to the mesh asset, not the geom, so an asset shared by geoms with different
factors is refused, naming them all.

Height fields and signed-distance (plugin) geoms cannot be scaled: on a moving body, one that the new
values would scale is refused with the reason. On static scenery (bodies welded to the world, never in
a silhouette; MuJoCo allows planes there only) such geoms, and planes, change their offsets and
``geom_size`` only.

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

from silenv.core.checks import is_finite_number
from silenv.core.exceptions import SceneError
from silenv.core.limits import SHAPE_RANGE

__all__ = ["ShapeParameters"]

_SPHERE, _CAPSULE, _ELLIPSOID, _CYLINDER, _BOX, _MESH = (
    int(g) for g in (mujoco.mjtGeom.mjGEOM_SPHERE, mujoco.mjtGeom.mjGEOM_CAPSULE, mujoco.mjtGeom.mjGEOM_ELLIPSOID,
                     mujoco.mjtGeom.mjGEOM_CYLINDER, mujoco.mjtGeom.mjGEOM_BOX, mujoco.mjtGeom.mjGEOM_MESH)
)
_AXIAL = (_CAPSULE, _CYLINDER)
_UNIFORM = (_BOX, _ELLIPSOID, _SPHERE, _MESH)
_SCALABLE = (*_AXIAL, *_UNIFORM)
_WHY_NOT = {  # why a geom type that a moving body can carry is not scaled
    int(mujoco.mjtGeom.mjGEOM_HFIELD): "a height field is sized by its asset (hfield_size), which silenv does not "
                                       "rescale",
    int(mujoco.mjtGeom.mjGEOM_SDF): "a signed-distance geom's shape is computed by its plugin, which silenv cannot "
                                    "rescale",
}


class ShapeParameters:
    """Names and current values of a model's shape parameters; ``apply`` rewrites the model geometry."""

    def __init__(self, model: mujoco.MjModel, segments: Mapping[str, Sequence[str]]):
        self._model = model
        self._base = {
            key: getattr(model, key).copy()
            for key in ("body_pos", "body_ipos", "geom_pos", "geom_size", "site_pos", "geom_rbound", "geom_aabb",
                        "mesh_vert", "bvh_aabb")
        }
        model.geom_sameframe[:] = 0  # the same frames, computed from the offsets (see the module docstring)
        model.site_sameframe[:] = 0
        # geoms that refuse a factor other than 1: sizes silenv cannot rewrite, on bodies that move
        self._fixed = (model.body_weldid[model.geom_bodyid] != 0) & ~np.isin(model.geom_type, _SCALABLE)
        self._mesh_geoms = np.flatnonzero(model.geom_type == _MESH)
        # the mesh of each vertex, and the mesh bounding-volume nodes with the mesh of each
        self._vert_mesh = np.repeat(np.arange(model.nmesh), model.mesh_vertnum)
        self._mesh_nodes = np.concatenate([np.arange(a, a + n, dtype=np.int64)
                                           for a, n in zip(model.mesh_bvhadr, model.mesh_bvhnum, strict=True)]
                                          + [np.empty(0, dtype=np.int64)])
        self._node_mesh = np.repeat(np.arange(model.nmesh), model.mesh_bvhnum)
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
        self._masks = {seg: self._segment_masks(model, bodies) for seg, bodies in self.segments.items()}
        self._values = {name: 1.0 for name in self.names}
        self.version = 0  # bumped by every apply(): anything derived from the geometry compares it

    @staticmethod
    def _segment_masks(model: mujoco.MjModel, bodies: np.ndarray) -> dict[str, np.ndarray]:
        """What a segment's scale moves, fixed by the model's tree: its bodies' children, its geoms (and of
        those the axial and the uniformly scaled ones), its sites; computed once, as apply() runs in searches."""
        children = np.isin(model.body_parentid, bodies)
        children[0] = False
        geoms = np.isin(model.geom_bodyid, bodies)
        return {"children": children, "geoms": geoms, "axial": geoms & np.isin(model.geom_type, _AXIAL),
                "uniform": geoms & np.isin(model.geom_type, _UNIFORM), "sites": np.isin(model.site_bodyid, bodies)}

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
        """Set some parameters (others keep their value) and rewrite the model's geometry from its base.

        Values equal to the current ones change nothing (not even geometry edited by hand since).

        Raises SceneError, leaving the model and the values as they were, where the new values would scale
        a geom that cannot be scaled or a mesh shared by geoms with different factors.
        """
        unknown = sorted(set(values) - set(self.names))
        if unknown:
            raise SceneError(f"unknown shape parameter(s) {unknown}; this scene has {self.names}")
        low, high = SHAPE_RANGE
        for name, v in values.items():
            if not is_finite_number(v) or not low <= v <= high:
                raise SceneError(f"shape parameter {name!r} must be a scale from {low:g} to {high:g} (1 is the "
                                 f"model as it is), got {v!r}")
        new = {**self._values, **{k: float(v) for k, v in values.items()}}
        if new == self._values:  # nothing changes: the geometry (and what is derived from it) stays valid
            return
        m, base = self._model, self._base
        # the global scale grows the moving object about its root: scenery and a fixed base stay as they are
        moving = m.body_weldid != 0
        k = new["scale"]
        body_pos = base["body_pos"] * np.where(moving[m.body_parentid] & moving, k, 1.0)[:, None]
        body_ipos = base["body_ipos"] * np.where(moving, k, 1.0)[:, None]
        factor = np.where(moving[m.geom_bodyid], k, 1.0)
        geom_pos = base["geom_pos"] * factor[:, None]
        geom_size = base["geom_size"] * factor[:, None]
        site_pos = base["site_pos"] * np.where(moving[m.site_bodyid], k, 1.0)[:, None]
        for seg, bodies in self.segments.items():
            s = new[seg]
            if s == 1.0:
                continue
            masks = self._masks[seg]
            body_pos[masks["children"]] *= s
            body_ipos[bodies] *= s
            factor[masks["geoms"]] *= s
            geom_pos[masks["geoms"]] *= s
            geom_size[masks["axial"], 1] *= s
            geom_size[masks["uniform"]] *= s
            site_pos[masks["sites"]] *= s
        self._refuse_unscalable(factor, new)
        mesh_factor = self._mesh_factors(factor)
        m.body_pos[:] = body_pos
        m.body_ipos[:] = body_ipos
        m.geom_pos[:] = geom_pos
        m.geom_size[:] = geom_size
        m.site_pos[:] = site_pos
        m.mesh_vert[:] = base["mesh_vert"] * mesh_factor[self._vert_mesh, None]
        m.bvh_aabb[self._mesh_nodes] = base["bvh_aabb"][self._mesh_nodes] * mesh_factor[self._node_mesh, None]
        self._update_bounds(geom_size, factor)
        update_bvh(m)
        self._values = new
        self.version += 1

    def _scaled_by(self, geom: int, values: Mapping[str, float]) -> list[str]:
        """The parameters other than 1 in ``values`` that scale ``geom``."""
        body = int(self._model.geom_bodyid[geom])
        return [name for name in self.names if values[name] != 1.0
                and (name == "scale" or body in self.segments[name])]

    def _geom_label(self, geom: int) -> str:
        m = self._model
        body = int(m.geom_bodyid[geom])
        return f"geom {m.geom(geom).name or geom!r} on body {m.body(body).name or body!r}"

    def _refuse_unscalable(self, factor: np.ndarray, values: Mapping[str, float]) -> None:
        bad = np.flatnonzero(self._fixed & (factor != 1.0))
        if bad.size:
            reasons = "; ".join(
                f"{self._geom_label(int(g))}, scaled by {self._scaled_by(int(g), values)}: "
                f"{_WHY_NOT.get(int(self._model.geom_type[g]), 'silenv does not scale its geom type')}"
                for g in bad)
            raise SceneError(f"these shape parameters would scale geoms that cannot be scaled ({reasons}); leave "
                             "the parameters named at 1.0, or make those geoms primitives or meshes")

    def _mesh_factors(self, factor: np.ndarray) -> np.ndarray:
        """The scale of each mesh asset: that of the geoms using it (1 for an unused mesh), which must agree."""
        m, geoms = self._model, self._mesh_geoms
        ids = m.geom_dataid[geoms]
        lo, hi = np.full(m.nmesh, np.inf), np.full(m.nmesh, -np.inf)
        np.minimum.at(lo, ids, factor[geoms])
        np.maximum.at(hi, ids, factor[geoms])
        clash = np.flatnonzero(hi > lo * (1 + 1e-12))
        if clash.size:
            mesh = int(clash[0])
            users = ", ".join(f"{self._geom_label(int(g))} (x{factor[g]:g})" for g in geoms[ids == mesh])
            raise SceneError(f"mesh {m.mesh(mesh).name or mesh!r} is shared by geoms that these shape parameters "
                             f"scale differently ({users}); its vertices can have one scale only. Give each geom "
                             "its own copy of the mesh in the MJCF, or scale them alike")
        return np.where(np.isfinite(lo), lo, 1.0)

    def _update_bounds(self, size: np.ndarray, factor: np.ndarray) -> None:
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
        sel = t == _MESH  # a uniform scale about the geom frame: the box's centre moves with it
        rbound[sel] *= factor[sel]
        aabb[sel] *= factor[sel, None]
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
