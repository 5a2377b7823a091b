"""Compiled, batched kinematics: DOF vectors -> ``qpos`` -> world frames of the geoms, for any MJCF.

One stage shared by every renderer backend: poses are mapped to ``qpos`` and posed once per batch by
numba-compiled code that follows ``mj_kinematics`` (free, ball, hinge and slide joints, any tree), so the
``fast`` backend receives geom positions and orientations without a per-pose Python loop. The results
equal MuJoCo's to rounding (tested against ``mujoco.mj_kinematics``).

The model's geometry (body and geom offsets) is packed into arrays when a :class:`Kinematics` is made
and packed again whenever the scene's geometry version changes (``ShapeParameters.version``, bumped
by ``Scene.set_shape``). Code that edits ``model.body_pos`` and friends directly must call
``Scene.geometry_changed()``, which every cache derived from the geometry (this one, the ``fast``
backend's, cached targets) checks.

The ``raycast`` and ``mujoco`` backends use the batched ``qpos`` from here but pose their own ``MjData``
with ``mj_kinematics``: MuJoCo's ray casting and scene update read body frames too.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import mujoco
import numpy as np
from numba import njit

if TYPE_CHECKING:
    from silenv.model.shape import ShapeParameters

__all__ = ["Kinematics", "GeomFrames", "poses_to_qpos", "first_invalid"]

_FREE, _BALL, _SLIDE, _HINGE = (int(j) for j in (mujoco.mjtJoint.mjJNT_FREE, mujoco.mjtJoint.mjJNT_BALL,
                                                 mujoco.mjtJoint.mjJNT_SLIDE, mujoco.mjtJoint.mjJNT_HINGE))


# --- pose validation and pose -> qpos --------------------------------------------------------------------
@njit(cache=True)
def first_invalid(poses: np.ndarray, lower: np.ndarray, upper: np.ndarray, tol: float,
                  check_bounds: bool) -> tuple[int, int, int]:
    """``(row, col, code)`` of the first non-finite entry (code 1), else of the first out of bounds (code 2).

    ``(-1, -1, 0)`` when every entry is fine.
    """
    for i in range(poses.shape[0]):
        for j in range(poses.shape[1]):
            if not np.isfinite(poses[i, j]):
                return i, j, 1
    if check_bounds:
        for i in range(poses.shape[0]):
            for j in range(poses.shape[1]):
                if poses[i, j] < lower[j] - tol or poses[i, j] > upper[j] + tol:
                    return i, j, 2
    return -1, -1, 0


@njit(cache=True, inline="always")
def _euler_xyz_to_quat(a: float, b: float, c: float) -> tuple[float, float, float, float]:
    """Extrinsic x-y-z Euler angles to a scalar-first quaternion ``qz(c) * qy(b) * qx(a)``."""
    ca, sa = np.cos(0.5 * a), np.sin(0.5 * a)
    cb, sb = np.cos(0.5 * b), np.sin(0.5 * b)
    cc, sc = np.cos(0.5 * c), np.sin(0.5 * c)
    # qy * qx
    w1, x1, y1, z1 = cb * ca, cb * sa, sb * ca, -sb * sa
    # qz * (qy * qx)
    return (cc * w1 - sc * z1, cc * x1 - sc * y1, cc * y1 + sc * x1, cc * z1 + sc * w1)


@njit(cache=True)
def poses_to_qpos(poses: np.ndarray, qpos0: np.ndarray, simple: np.ndarray, free: np.ndarray, ball: np.ndarray,
                  coupling_idx: np.ndarray, coupling_f: np.ndarray) -> np.ndarray:
    """``qpos (B, nq)`` of validated poses ``(B, n_dof)``; see :meth:`silenv.model.pose_space.PoseSpace.to_qpos`.

    ``simple`` ``(k, 2)``: DOF index, qpos address of hinge/slide DOFs. ``free``/``ball`` ``(k, 2)``: first
    DOF index, qpos address. ``coupling_idx`` ``(k, 2)``: dependent and source qpos addresses, in an order
    where sources are set first; ``coupling_f`` ``(k, 7)``: their references and polynomial c0..c4.
    """
    n = poses.shape[0]
    out = np.empty((n, qpos0.shape[0]))
    for b in range(n):
        p = poses[b]
        q = out[b]
        q[:] = qpos0
        for k in range(simple.shape[0]):
            q[simple[k, 1]] = p[simple[k, 0]]
        for k in range(free.shape[0]):
            d, a = free[k, 0], free[k, 1]
            q[a], q[a + 1], q[a + 2] = p[d], p[d + 1], p[d + 2]
            q[a + 3], q[a + 4], q[a + 5], q[a + 6] = _euler_xyz_to_quat(p[d + 3], p[d + 4], p[d + 5])
        for k in range(ball.shape[0]):
            d, a = ball[k, 0], ball[k, 1]
            q[a], q[a + 1], q[a + 2], q[a + 3] = _euler_xyz_to_quat(p[d], p[d + 1], p[d + 2])
        for k in range(coupling_idx.shape[0]):
            x = q[coupling_idx[k, 1]] - coupling_f[k, 1]
            c = coupling_f[k]
            q[coupling_idx[k, 0]] = c[0] + (c[2] + x * (c[3] + x * (c[4] + x * (c[5] + x * c[6]))))
    return out


# --- quaternion helpers (MuJoCo's conventions: scalar first, Hamilton product) ---------------------------
@njit(cache=True, inline="always")
def _mul_quat(a0, a1, a2, a3, b0, b1, b2, b3):
    return (a0 * b0 - a1 * b1 - a2 * b2 - a3 * b3,
            a0 * b1 + a1 * b0 + a2 * b3 - a3 * b2,
            a0 * b2 - a1 * b3 + a2 * b0 + a3 * b1,
            a0 * b3 + a1 * b2 - a2 * b1 + a3 * b0)


@njit(cache=True, inline="always")
def _normalize_quat(q0, q1, q2, q3):
    n = np.sqrt(q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3)
    if n < 1e-15:
        return 1.0, 0.0, 0.0, 0.0
    return q0 / n, q1 / n, q2 / n, q3 / n


@njit(cache=True, inline="always")
def _rot_vec(q0, q1, q2, q3, v0, v1, v2):
    t0 = q0 * v0 + q2 * v2 - q3 * v1
    t1 = q0 * v1 + q3 * v0 - q1 * v2
    t2 = q0 * v2 + q1 * v1 - q2 * v0
    return (v0 + 2.0 * (q2 * t2 - q3 * t1), v1 + 2.0 * (q3 * t0 - q1 * t2), v2 + 2.0 * (q1 * t1 - q2 * t0))


@njit(cache=True, inline="always")
def _quat_to_mat(q0, q1, q2, q3, out):
    q00, q11, q22, q33 = q0 * q0, q1 * q1, q2 * q2, q3 * q3
    q01, q02, q03 = q0 * q1, q0 * q2, q0 * q3
    q12, q13, q23 = q1 * q2, q1 * q3, q2 * q3
    out[0, 0] = q00 + q11 - q22 - q33
    out[1, 1] = q00 - q11 + q22 - q33
    out[2, 2] = q00 - q11 - q22 + q33
    out[0, 1] = 2.0 * (q12 - q03)
    out[0, 2] = 2.0 * (q13 + q02)
    out[1, 0] = 2.0 * (q12 + q03)
    out[1, 2] = 2.0 * (q23 - q01)
    out[2, 0] = 2.0 * (q13 - q02)
    out[2, 1] = 2.0 * (q23 + q01)


@njit(cache=True, nogil=True)
def geom_frames(qpos: np.ndarray, body_i: np.ndarray, body_f: np.ndarray, jnt_i: np.ndarray, jnt_f: np.ndarray,
                qpos0: np.ndarray, geom_body: np.ndarray, geom_f: np.ndarray, geoms: np.ndarray,
                out_pos: np.ndarray, out_mat: np.ndarray) -> None:
    """World positions ``(B, G, 3)`` and rotation matrices ``(B, G, 3, 3)`` of ``geoms`` for each ``qpos``.

    ``body_i`` ``(nbody, 3)``: parent, first joint, joint count; ``body_f`` ``(nbody, 7)``: offset and
    quaternion in the parent; ``jnt_i`` ``(njnt, 2)``: type, qpos address; ``jnt_f`` ``(njnt, 6)``:
    anchor and axis in the body; ``geom_f`` ``(ngeom, 7)``: offset and quaternion in the body.
    """
    nbody = body_i.shape[0]
    xpos = np.zeros((nbody, 3))
    xquat = np.zeros((nbody, 4))
    xmat = np.zeros((nbody, 3, 3))
    xquat[0, 0] = 1.0
    for k in range(3):
        xmat[0, k, k] = 1.0
    for b in range(qpos.shape[0]):
        q = qpos[b]
        for i in range(1, nbody):
            parent, jadr, jnum = body_i[i, 0], body_i[i, 1], body_i[i, 2]
            if jnum == 1 and jnt_i[jadr, 0] == _FREE:
                a = jnt_i[jadr, 1]
                p0, p1, p2 = q[a], q[a + 1], q[a + 2]
                w0, w1, w2, w3 = _normalize_quat(q[a + 3], q[a + 4], q[a + 5], q[a + 6])
            else:
                bp = body_f[i]
                if parent > 0:
                    m = xmat[parent]
                    p0 = xpos[parent, 0] + m[0, 0] * bp[0] + m[0, 1] * bp[1] + m[0, 2] * bp[2]
                    p1 = xpos[parent, 1] + m[1, 0] * bp[0] + m[1, 1] * bp[1] + m[1, 2] * bp[2]
                    p2 = xpos[parent, 2] + m[2, 0] * bp[0] + m[2, 1] * bp[1] + m[2, 2] * bp[2]
                    pq = xquat[parent]
                    w0, w1, w2, w3 = _mul_quat(pq[0], pq[1], pq[2], pq[3], bp[3], bp[4], bp[5], bp[6])
                else:
                    p0, p1, p2 = bp[0], bp[1], bp[2]
                    w0, w1, w2, w3 = bp[3], bp[4], bp[5], bp[6]
                for j in range(jadr, jadr + jnum):
                    jtype, a = jnt_i[j, 0], jnt_i[j, 1]
                    jf = jnt_f[j]
                    ax0, ax1, ax2 = _rot_vec(w0, w1, w2, w3, jf[3], jf[4], jf[5])
                    an0, an1, an2 = _rot_vec(w0, w1, w2, w3, jf[0], jf[1], jf[2])
                    an0, an1, an2 = an0 + p0, an1 + p1, an2 + p2
                    if jtype == _SLIDE:
                        s = q[a] - qpos0[a]
                        p0, p1, p2 = p0 + ax0 * s, p1 + ax1 * s, p2 + ax2 * s
                    else:
                        if jtype == _BALL:
                            l0, l1, l2, l3 = _normalize_quat(q[a], q[a + 1], q[a + 2], q[a + 3])
                        else:
                            half = 0.5 * (q[a] - qpos0[a])
                            s = np.sin(half)
                            l0, l1, l2, l3 = np.cos(half), jf[3] * s, jf[4] * s, jf[5] * s
                        w0, w1, w2, w3 = _mul_quat(w0, w1, w2, w3, l0, l1, l2, l3)
                        v0, v1, v2 = _rot_vec(w0, w1, w2, w3, jf[0], jf[1], jf[2])
                        p0, p1, p2 = an0 - v0, an1 - v1, an2 - v2
            w0, w1, w2, w3 = _normalize_quat(w0, w1, w2, w3)
            xquat[i, 0], xquat[i, 1], xquat[i, 2], xquat[i, 3] = w0, w1, w2, w3
            xpos[i, 0], xpos[i, 1], xpos[i, 2] = p0, p1, p2
            _quat_to_mat(w0, w1, w2, w3, xmat[i])
        for k in range(geoms.shape[0]):
            g = geoms[k]
            body = geom_body[g]
            m = xmat[body]
            gp = geom_f[g]
            for r in range(3):
                out_pos[b, k, r] = xpos[body, r] + m[r, 0] * gp[0] + m[r, 1] * gp[1] + m[r, 2] * gp[2]
            bq = xquat[body]
            g0, g1, g2, g3 = _mul_quat(bq[0], bq[1], bq[2], bq[3], gp[3], gp[4], gp[5], gp[6])
            g0, g1, g2, g3 = _normalize_quat(g0, g1, g2, g3)
            _quat_to_mat(g0, g1, g2, g3, out_mat[b, k])


# --- the stage ------------------------------------------------------------------------------------------
class GeomFrames:
    """A posed batch: ``qpos (B, nq)`` and, computed on first use, the world frames of ``geoms (G,)``:
    ``pos (B, G, 3)`` and ``mat (B, G, 3, 3)``."""

    def __init__(self, qpos: np.ndarray, kinematics: Kinematics):
        self.qpos = qpos
        self.geoms = kinematics.geoms
        self._kinematics = kinematics
        self._pos: np.ndarray | None = None
        self._mat: np.ndarray | None = None

    def _compute(self) -> None:
        self._pos, self._mat = self._kinematics.compute(self.qpos)

    @property
    def computed(self) -> bool:
        """Whether the world frames have been computed (or :meth:`assign` ed)."""
        return self._pos is not None

    def assign(self, pos: np.ndarray, mat: np.ndarray) -> None:
        """Take frames computed elsewhere (a renderer that poses chunks of the batch on several threads, with
        :meth:`Kinematics.compute_into`)."""
        self._pos, self._mat = pos, mat

    @property
    def pos(self) -> np.ndarray:
        if self._pos is None:
            self._compute()
        assert self._pos is not None
        return self._pos

    @property
    def mat(self) -> np.ndarray:
        if self._mat is None:
            self._compute()
        assert self._mat is not None
        return self._mat

    def __len__(self) -> int:
        return self.qpos.shape[0]


class Kinematics:
    """Poses -> geom frames of one model, batched and compiled; ``geoms`` defaults to all of them."""

    def __init__(self, model: mujoco.MjModel, geoms: np.ndarray | None = None, shape: ShapeParameters | None = None):
        self.model = model
        self.geoms = np.arange(model.ngeom, dtype=np.int64) if geoms is None else np.asarray(geoms, dtype=np.int64)
        self._shape = shape
        self._version: int | None = None
        self.refresh()

    def refresh(self) -> None:
        """Re-read the model's offsets (done automatically when the geometry version changes)."""
        m = self.model
        self._body_i = np.stack([m.body_parentid, m.body_jntadr, m.body_jntnum], axis=1).astype(np.int64)
        self._body_f = np.concatenate([m.body_pos, m.body_quat], axis=1).astype(np.float64)
        self._jnt_i = np.stack([m.jnt_type, m.jnt_qposadr], axis=1).astype(np.int64).reshape(m.njnt, 2)
        self._jnt_f = np.concatenate([m.jnt_pos, m.jnt_axis], axis=1).astype(np.float64).reshape(m.njnt, 6)
        self._qpos0 = m.qpos0.astype(np.float64).copy()
        self._geom_body = m.geom_bodyid.astype(np.int64)
        self._geom_f = np.concatenate([m.geom_pos, m.geom_quat], axis=1).astype(np.float64)
        self._version = None if self._shape is None else self._shape.version

    def sync(self) -> None:
        """Re-read the model's offsets if the scene's geometry version changed since they were read."""
        if self._shape is not None and self._shape.version != self._version:
            self.refresh()

    def frames(self, qpos: np.ndarray) -> GeomFrames:
        """The batch ``qpos`` ``(B, nq)`` posed: its geom frames are computed when first read."""
        return GeomFrames(np.ascontiguousarray(qpos, dtype=np.float64), self)

    def compute(self, qpos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World positions ``(B, G, 3)`` and rotations ``(B, G, 3, 3)`` of :attr:`geoms` for ``qpos``."""
        self.sync()
        qpos = np.ascontiguousarray(qpos, dtype=np.float64)
        n, g = qpos.shape[0], self.geoms.shape[0]
        pos = np.empty((n, g, 3))
        mat = np.empty((n, g, 3, 3))
        self.compute_into(qpos, pos, mat)
        return pos, mat

    def compute_into(self, qpos: np.ndarray, pos: np.ndarray, mat: np.ndarray) -> None:
        """:meth:`compute` into given C-contiguous arrays (rows of larger ones may be passed, so threads can
        each pose a part of a batch: the compiled code runs without the GIL). Call :meth:`sync` first, once,
        in the calling thread."""
        geom_frames(qpos, self._body_i, self._body_f, self._jnt_i, self._jnt_f, self._qpos0, self._geom_body,
                    self._geom_f, self.geoms, pos, mat)
