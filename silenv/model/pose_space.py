"""The DOF vector an optimiser moves, and its mapping to and from MuJoCo's ``qpos``.

Built from any MuJoCo model. Every joint contributes DOFs: a free joint 6 (``<name>_tx, _ty, _tz`` in
metres, then ``_rx, _ry, _rz`` in radians), a ball joint 3 (``_rx, _ry, _rz``), a hinge or slide joint 1
(its own name). Rotations of free and ball joints are extrinsic x-y-z Euler angles (roll, pitch, yaw
about the parent's axes), so the round trip pose -> qpos -> pose is exact while the middle angle stays
inside +-90 degrees, which the default bounds ensure.

A hinge or slide joint that an active MJCF joint equality ``<joint joint1="a" joint2="b" polycoef=...>``
ties to another joint is *coupled*: it is not a DOF, and :meth:`PoseSpace.to_qpos` sets it with
MuJoCo's own rule ``q_a - q_a0 = c0 + c1 (q_b - q_b0) + ... + c4 (q_b - q_b0)^4``. This is the one place
where couplings such as the hand's "third phalanx = 2/3 of the second" are applied.

Hierarchy levels come from the kinematic tree: a DOF's level is the number of DOF-carrying bodies above
its own body. So do the chains: the tree's maximal unbranched runs of DOF-carrying bodies (the hand's
root and each finger; the body's root, trunk, head, each arm and each leg), which partitioned searches
take as groups. Bounds and steps are derived from the joints and from the object's own extent ``E``: the
diagonal of the box around the bounding spheres of the geoms on moving bodies at ``qpos0``, so that
floors, walls and tables (geoms on the world or welded to it) do not count, as they do in MuJoCo's
``stat.extent``. Translations of free joints and unlimited slides get ``qpos0 +- E`` and steps of
``0.01 E``; limited joints keep their ranges, unlimited hinges get +-180 degrees; rotation steps are 3
degrees, except a free joint's: 0.02 rad (about 1.15 degrees), the turn that moves the object's far end
(``E / 2`` from its centre) by one translation step. A scene description may override bounds, steps,
defaults and levels, and which free-joint translations follow the cameras' view on real input
(``view_bounds``, default all of them; see :mod:`silenv.model.view_bounds`).
"""

from __future__ import annotations

import fnmatch
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np
from scipy.spatial.transform import Rotation

from silenv.core.checks import is_finite_number, number, whole
from silenv.core.exceptions import PoseError, SceneError
from silenv.model.kinematics import first_invalid, poses_to_qpos

__all__ = ["PoseSpace", "PoseError", "TRANSLATION", "ROTATION"]

TRANSLATION = "translation"
ROTATION = "rotation"
_EULER = "xyz"  # scipy's lower-case sequence: extrinsic rotations about x, then y, then z
_BOUND_TOL = 1e-9
_TRANSLATION_STEP = 0.01  # derived translation steps, as a share of the object's extent


@dataclass(frozen=True)
class _Coupling:
    dependent: int  # qpos address of the coupled joint
    source: int  # qpos address of the joint it follows
    dependent_ref: float
    source_ref: float
    coefficients: np.ndarray  # polycoef c0..c4


class PoseSpace:
    """DOF names, kinds, bounds, default pose, step sizes and hierarchy levels of one model."""

    def __init__(self, model: mujoco.MjModel, overrides: Mapping | None = None):
        self._model = model
        self._qpos0 = model.qpos0.copy()
        names: list[str] = []
        kinds: list[str] = []
        joints: list[int] = []
        lower: list[float] = []
        upper: list[float] = []
        self._simple_dof: list[int] = []
        self._simple_adr: list[int] = []
        self._free: list[tuple[int, int]] = []  # (first DOF index, qpos address)
        self._ball: list[tuple[int, int]] = []
        couplings = self._read_couplings(model)
        coupled = {c.dependent for c in couplings}
        extent = _object_extent(model)
        half_pi = np.pi / 2

        for j in range(model.njnt):
            jtype = int(model.jnt_type[j])
            adr = int(model.jnt_qposadr[j])
            jname = model.joint(j).name or f"joint{j}"
            limited = bool(model.jnt_limited[j])
            lo, hi = (float(v) for v in model.jnt_range[j])
            if jtype == mujoco.mjtJoint.mjJNT_FREE:
                self._free.append((len(names), adr))
                pos0 = self._qpos0[adr : adr + 3]
                for axis, p0 in zip("xyz", pos0, strict=True):
                    names.append(f"{jname}_t{axis}")
                    kinds.append(TRANSLATION)
                    lower.append(p0 - extent)
                    upper.append(p0 + extent)
                    joints.append(j)
                rot_bounds = [(-np.pi, np.pi), (-half_pi, half_pi), (-np.pi, np.pi)]
                for axis, (lo_r, hi_r) in zip("xyz", rot_bounds, strict=True):
                    names.append(f"{jname}_r{axis}")
                    kinds.append(ROTATION)
                    lower.append(lo_r)
                    upper.append(hi_r)
                    joints.append(j)
            elif jtype == mujoco.mjtJoint.mjJNT_BALL:
                self._ball.append((len(names), adr))
                cone = hi if limited and hi > 0 else np.pi
                for axis, cap in zip("xyz", [np.pi, half_pi, np.pi], strict=True):
                    names.append(f"{jname}_r{axis}")
                    kinds.append(ROTATION)
                    lower.append(-min(cone, cap))
                    upper.append(min(cone, cap))
                    joints.append(j)
            else:
                if adr in coupled:
                    continue
                is_hinge = jtype == mujoco.mjtJoint.mjJNT_HINGE
                self._simple_dof.append(len(names))
                self._simple_adr.append(adr)
                names.append(jname)
                kinds.append(ROTATION if is_hinge else TRANSLATION)
                if limited:
                    lower.append(lo)
                    upper.append(hi)
                elif is_hinge:
                    lower.append(-np.pi)
                    upper.append(np.pi)
                else:
                    lower.append(self._qpos0[adr] - extent)
                    upper.append(self._qpos0[adr] + extent)
                joints.append(j)

        if not names:
            raise SceneError("this model has no joints, so there is no pose to track; add joints to the MJCF")
        self.names: list[str] = names
        self.kinds: list[str] = kinds
        self.joint_of_dof = np.asarray(joints, dtype=np.int64)
        self.lower = np.asarray(lower, dtype=np.float64)
        self.upper = np.asarray(upper, dtype=np.float64)
        self.is_rotation = np.array([k == ROTATION for k in kinds])
        self._simple_dof_arr = np.asarray(self._simple_dof, dtype=np.int64)
        self._simple_adr_arr = np.asarray(self._simple_adr, dtype=np.int64)
        self._couplings = self._order_couplings(couplings)
        self._pack_mapping()
        self.steps = np.where(self.is_rotation, np.radians(3.0), _TRANSLATION_STEP * extent)
        for first, _ in self._free:  # a turn that moves the far end, E / 2 away, by one translation step
            self.steps[first + 3 : first + 6] = 2 * _TRANSLATION_STEP
        self.default = np.clip(self.from_qpos(self._qpos0), self.lower, self.upper)
        self.level = self._derive_levels(model)
        self.chain, self.body_chain, self.chain_parent = self._derive_chains(model)
        # the translations whose bounds real input widens to the cameras' view (view_bounds)
        self.follows_view = self._all_free_translations()
        if overrides:
            self._apply_overrides(overrides)
        self._check_consistent()
        # the bounds as the scene gives them, which widen() leaves: what learned models normalise poses by
        self.scene_lower, self.scene_upper = self.lower.copy(), self.upper.copy()

    # --- construction helpers -------------------------------------------------------------------------
    @staticmethod
    def _read_couplings(model: mujoco.MjModel) -> list[_Coupling]:
        out = []
        for e in range(model.neq):
            if int(model.eq_type[e]) != int(mujoco.mjtEq.mjEQ_JOINT) or not model.eq_active0[e]:
                continue
            j1, j2 = int(model.eq_obj1id[e]), int(model.eq_obj2id[e])
            if int(model.jnt_type[j1]) not in (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE)):
                continue
            if j2 < 0:
                continue  # a joint fixed to a constant: left to MuJoCo, it stays a DOF
            a1, a2 = int(model.jnt_qposadr[j1]), int(model.jnt_qposadr[j2])
            out.append(_Coupling(a1, a2, float(model.qpos0[a1]), float(model.qpos0[a2]),
                                 np.array(model.eq_data[e, :5], dtype=np.float64)))
        return out

    @staticmethod
    def _order_couplings(couplings: list[_Coupling]) -> list[_Coupling]:
        """Order couplings so a joint that follows a coupled joint is set after it (chains work)."""
        pending, ordered, done = list(couplings), [], set()
        dependents = {c.dependent for c in couplings}
        while pending:
            ready = [c for c in pending if c.source not in dependents or c.source in done]
            if not ready:
                raise SceneError("the MJCF's joint equalities form a cycle; silenv cannot turn them into a pose")
            for c in ready:
                ordered.append(c)
                done.add(c.dependent)
                pending.remove(c)
        return ordered

    def _pack_mapping(self) -> None:
        """The DOF -> qpos mapping as arrays for the compiled :func:`~silenv.model.kinematics.poses_to_qpos`."""
        self._map_simple = np.stack([self._simple_dof_arr, self._simple_adr_arr], axis=1).reshape(-1, 2)
        self._map_free = np.asarray(self._free, dtype=np.int64).reshape(-1, 2)
        self._map_ball = np.asarray(self._ball, dtype=np.int64).reshape(-1, 2)
        self._map_coupling_idx = np.array([[c.dependent, c.source] for c in self._couplings],
                                          dtype=np.int64).reshape(-1, 2)
        self._map_coupling_f = np.array([[c.dependent_ref, c.source_ref, *c.coefficients] for c in self._couplings],
                                        dtype=np.float64).reshape(-1, 7)

    def _derive_levels(self, model: mujoco.MjModel) -> np.ndarray:
        dof_bodies = {int(model.jnt_bodyid[j]) for j in self.joint_of_dof}
        levels = []
        for j in self.joint_of_dof:
            body = int(model.body_parentid[model.jnt_bodyid[j]])
            depth = 0
            while body > 0:
                depth += body in dof_bodies
                body = int(model.body_parentid[body])
            levels.append(depth)
        # renumber 0..L-1 without gaps
        _, dense = np.unique(levels, return_inverse=True)
        return dense.astype(np.int64)

    def _derive_chains(self, model: mujoco.MjModel) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per DOF, the number of its chain: a chain starts at the root or below a DOF-carrying body with more
        than one DOF-carrying child (nearest such descendant on each branch), and follows single children down.
        Numbered in DOF order of each chain's first DOF. Also per body of the model the chain that moves it
        (its nearest DOF-carrying ancestor-or-self's; -1 for none), and per chain its parent chain (-1 for a
        chain with none above it)."""
        body_of_dof = [int(model.jnt_bodyid[j]) for j in self.joint_of_dof]
        carrying = set(body_of_dof)

        def carrying_parent(body: int) -> int:
            parent = int(model.body_parentid[body])
            while parent > 0 and parent not in carrying:
                parent = int(model.body_parentid[parent])
            return parent

        children: dict[int, int] = {}
        for body in carrying:
            parent = carrying_parent(body)
            children[parent] = children.get(parent, 0) + 1
        head: dict[int, int] = {}
        for body in sorted(carrying):  # MuJoCo numbers a parent before its children
            parent = carrying_parent(body)
            head[body] = head[parent] if parent in carrying and children[parent] == 1 else body
        heads, first, dense = np.unique([head[b] for b in body_of_dof], return_index=True, return_inverse=True)
        order = np.argsort(np.argsort(first))  # chain numbers in order of their first DOF
        chain_of_head = {int(h): int(order[i]) for i, h in enumerate(heads)}
        body_chain = np.full(model.nbody, -1, dtype=np.int64)
        for body in range(1, model.nbody):
            mover = body if body in carrying else carrying_parent(body)
            if mover in carrying:
                body_chain[body] = chain_of_head[head[mover]]
        chain_parent = np.full(len(heads), -1, dtype=np.int64)
        for h, c in chain_of_head.items():
            above = carrying_parent(h)
            chain_parent[c] = body_chain[above] if above in carrying else -1
        return order[dense].astype(np.int64), body_chain, chain_parent

    def match(self, pattern: str) -> np.ndarray:
        """Indices of the DOFs whose names match a shell-style pattern (``*``, ``?``, ``[...]``)."""
        hits = [i for i, n in enumerate(self.names) if fnmatch.fnmatchcase(n, pattern)]
        if not hits:
            raise PoseError(f"no DOF matches {pattern!r}; the DOFs are: {', '.join(self.names)}")
        return np.asarray(hits, dtype=np.int64)

    def _to_internal(self, index: np.ndarray, value: float) -> np.ndarray:
        """Scene descriptions give rotations in degrees and translations in metres."""
        return np.where(self.is_rotation[index], np.radians(value), value)

    def _apply_overrides(self, overrides: Mapping) -> None:
        known = {"bounds", "steps", "default", "levels", "view_bounds"}
        unknown = set(overrides) - known
        if unknown:
            raise SceneError(f"unknown pose-space setting(s) {sorted(unknown)}; known: {sorted(known)}")
        def entries(key: str) -> list[tuple[str, Any]]:
            table = overrides.get(key) or {}
            if not isinstance(table, Mapping):
                raise SceneError(f"pose-space setting {key!r} must map DOF name patterns to values, got {table!r}")
            return list(table.items())

        for pattern, pair in entries("bounds"):
            if not (isinstance(pair, Sequence) and len(pair) == 2 and all(is_finite_number(v) for v in pair)):
                raise SceneError(f"bounds of {pattern!r} must be [lower, upper] numbers (degrees or metres), got "
                                 f"{pair!r}")
            idx = self.match(pattern)
            self.lower[idx] = self._to_internal(idx, pair[0])
            self.upper[idx] = self._to_internal(idx, pair[1])
        for key, target in (("steps", self.steps), ("default", self.default)):
            for pattern, value in entries(key):
                if not is_finite_number(value):
                    raise SceneError(f"{key} of {pattern!r} must be a number (degrees or metres), got {value!r}")
                idx = self.match(pattern)
                target[idx] = self._to_internal(idx, value)
        if overrides.get("levels"):
            self.level = self._levels_from_patterns(overrides["levels"])
        if "view_bounds" in overrides:
            self.follows_view = self._view_bounds(overrides["view_bounds"])

    def _view_bounds(self, patterns: Any) -> np.ndarray:
        if not (isinstance(patterns, Sequence) and not isinstance(patterns, str)
                and all(isinstance(p, str) for p in patterns)):
            raise SceneError(f"pose-space setting 'view_bounds' must be a list of DOF name patterns, got {patterns!r}")
        free = set(self._all_free_translations().tolist())
        index = np.unique(np.concatenate([self.match(p) for p in patterns] or [np.zeros(0, np.int64)]))
        others = [self.names[i] for i in index if i not in free]
        if others:
            raise SceneError(f"pose-space setting 'view_bounds' names DOF(s) {others} that are not a free joint's "
                             "translations (_tx, _ty, _tz): only those follow the cameras' view")
        return index.astype(np.int64)

    def _levels_from_patterns(self, groups: Sequence[Sequence[str]]) -> np.ndarray:
        level = np.full(self.n_dof, -1, dtype=np.int64)
        for depth, patterns in enumerate(groups):
            for pattern in patterns:
                idx = self.match(pattern)
                clash = [self.names[i] for i in idx if level[i] not in (-1, depth)]
                if clash:
                    raise SceneError(f"DOF(s) {clash} are assigned to two hierarchy levels")
                level[idx] = depth
        missing = [self.names[i] for i in np.flatnonzero(level < 0)]
        if missing:
            raise SceneError(f"the hierarchy levels leave out DOF(s) {missing}; every DOF needs a level")
        return level

    def _check_consistent(self) -> None:
        bad = np.flatnonzero(~(self.lower < self.upper))
        if bad.size:
            raise SceneError(f"DOF(s) {[self.names[i] for i in bad]} have lower >= upper bounds")
        bad = np.flatnonzero((self.default < self.lower) | (self.default > self.upper))
        if bad.size:
            raise SceneError(f"default pose outside bounds for DOF(s) {[self.names[i] for i in bad]}")
        if np.any(self.steps <= 0):
            raise SceneError("step sizes must be positive")

    # --- properties -------------------------------------------------------------------------------------
    @property
    def n_dof(self) -> int:
        return len(self.names)

    @property
    def nq(self) -> int:
        return int(self._model.nq)

    @property
    def levels(self) -> list[np.ndarray]:
        """DOF indices per hierarchy level, root first."""
        return [np.flatnonzero(self.level == d) for d in range(int(self.level.max()) + 1)]

    @property
    def chains(self) -> list[np.ndarray]:
        """DOF indices per kinematic chain (see the module docstring), in DOF order."""
        return [np.flatnonzero(self.chain == c) for c in range(int(self.chain.max()) + 1)]

    @property
    def leaf_chains(self) -> list[int]:
        """The chains no other chain hangs from (the fingers; the head, arms and legs), in chain order."""
        return [c for c in range(len(self.chain_parent)) if c not in set(self.chain_parent.tolist())]

    @property
    def span(self) -> np.ndarray:
        return self.upper - self.lower

    @property
    def free_translations(self) -> list[np.ndarray]:
        """Per free joint, the indices of its translation DOFs ``_tx, _ty, _tz``: the world position of its
        body, in metres."""
        return [np.arange(first, first + 3) for first, _ in self._free]

    def _all_free_translations(self) -> np.ndarray:
        return np.concatenate([*self.free_translations, np.zeros(0, np.int64)])

    def widen(self, index: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
        """Widen the bounds of the DOFs ``index`` to hold ``[lower, upper]`` (never narrowing them); returns
        the indices whose bounds changed. The default pose is inside the old bounds, so it stays valid;
        ``scene_lower``/``scene_upper`` keep the scene's own bounds."""
        index = np.asarray(index, dtype=np.int64)
        lo, hi = np.minimum(self.lower[index], lower), np.maximum(self.upper[index], upper)
        changed = index[(lo < self.lower[index]) | (hi > self.upper[index])]
        self.lower[index], self.upper[index] = lo, hi
        return changed

    def index(self, name: str) -> int:
        try:
            return self.names.index(name)
        except ValueError:
            raise PoseError(f"unknown DOF {name!r}; the DOFs are: {', '.join(self.names)}") from None

    def level_names(self) -> list[list[str]]:
        return [[self.names[i] for i in idx] for idx in self.levels]

    # --- validation and mapping --------------------------------------------------------------------------
    def validate(self, poses: np.ndarray, check_bounds: bool = True) -> tuple[np.ndarray, bool]:
        """Return ``(poses as (B, n_dof) float64, True if a single pose was given)`` or raise PoseError."""
        if np.iscomplexobj(poses):
            raise PoseError(f"a pose is {self.n_dof} real numbers (DOF values in radians and metres), got complex "
                            "numbers")
        try:
            arr = np.asarray(poses, dtype=np.float64)
        except (TypeError, ValueError):
            raise PoseError(f"a pose is {self.n_dof} numbers (DOF values in radians and metres), got {poses!r:.80}"
                            ) from None
        single = arr.ndim == 1
        if single:
            arr = arr[None]
        if arr.ndim != 2 or arr.shape[1] != self.n_dof:
            raise PoseError(
                f"a pose has {self.n_dof} DOFs ({', '.join(self.names[:4])}, ...): expected shape ({self.n_dof},) "
                f"or (B, {self.n_dof}), got {np.shape(poses)}"
            )
        arr = np.ascontiguousarray(arr)
        row, i, code = first_invalid(arr, self.lower, self.upper, _BOUND_TOL, check_bounds)
        if code == 1:
            raise PoseError(f"pose contains NaN or infinity at DOF {self.names[i]!r} (pose {row})")
        if code == 2:
            raise PoseError(
                f"DOF {self.names[i]!r} = {arr[row, i]:.6g} is outside its bounds "
                f"[{self.lower[i]:.6g}, {self.upper[i]:.6g}]; clip with PoseSpace.clip() first"
            )
        return arr, single

    def offset(self, offsets: Mapping[str, float], base: np.ndarray | None = None) -> np.ndarray:
        """``base`` (default: the default pose) moved by ``{name pattern: offset}`` in degrees or metres."""
        pose = (self.default if base is None else np.asarray(base, dtype=np.float64)).copy()
        if not isinstance(offsets, Mapping):
            raise PoseError(f"offsets must map DOF name patterns to degrees or metres, got {offsets!r}")
        for pattern, value in offsets.items():
            if not is_finite_number(value):
                raise PoseError(f"the offset of {pattern!r} must be a number (degrees or metres), got {value!r}")
            idx = self.match(pattern)
            pose[idx] += self._to_internal(idx, value)
        return pose

    def sample(self, rng: np.random.Generator, n: int | None = None, spread: float = 0.3) -> np.ndarray:
        """Random poses around the default: each DOF uniform within ``+-spread`` of its span, clipped."""
        if n is not None:
            n = whole(n, "n (poses to draw)", 0)
        spread = number(spread, "spread (a share of each DOF's span)", least=0.0, most=1.0)
        shape = (self.n_dof,) if n is None else (n, self.n_dof)
        return self.clip(self.default + rng.uniform(-spread, spread, shape) * self.span)

    def clip(self, poses: np.ndarray) -> np.ndarray:
        """Poses moved inside the bounds, DOF by DOF."""
        return np.clip(np.asarray(poses, dtype=np.float64), self.lower, self.upper)

    def to_qpos(self, poses: np.ndarray) -> np.ndarray:
        """``qpos`` for poses ``(n_dof,)`` or ``(B, n_dof)``; out-of-bounds poses raise PoseError."""
        arr, single = self.validate(poses)
        qpos = self.qpos_of_valid(arr)
        return qpos[0] if single else qpos

    def qpos_of_valid(self, poses: np.ndarray) -> np.ndarray:
        """``qpos (B, nq)`` of poses ``(B, n_dof)`` that :meth:`validate` has already accepted."""
        return poses_to_qpos(poses, self._qpos0, self._map_simple, self._map_free, self._map_ball,
                             self._map_coupling_idx, self._map_coupling_f)

    def from_qpos(self, qpos: np.ndarray) -> np.ndarray:
        """Poses for ``qpos`` ``(nq,)`` or ``(B, nq)``; coupled joints are read from their sources only."""
        arr = np.asarray(qpos, dtype=np.float64)
        single = arr.ndim == 1
        arr = np.atleast_2d(arr)
        if arr.shape[1] != self.nq:
            raise PoseError(f"qpos must have {self.nq} entries, got shape {np.shape(qpos)}")
        poses = np.empty((arr.shape[0], self.n_dof))
        poses[:, self._simple_dof_arr] = arr[:, self._simple_adr_arr]
        for first, adr in self._free:
            poses[:, first : first + 3] = arr[:, adr : adr + 3]
            poses[:, first + 3 : first + 6] = _quat_to_euler(arr[:, adr + 3 : adr + 7])
        for first, adr in self._ball:
            poses[:, first : first + 3] = _quat_to_euler(arr[:, adr : adr + 4])
        return poses[0] if single else poses

    def difference(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """``a - b`` per DOF, with rotation differences wrapped into ``[-pi, pi)``."""
        diff = np.asarray(a, dtype=np.float64) - np.asarray(b, dtype=np.float64)
        wrapped = (diff + np.pi) % (2 * np.pi) - np.pi
        return np.where(self.is_rotation, wrapped, diff)

    def describe(self) -> str:
        """A table of the DOFs, for people."""
        rows = [f"{'#':>3} {'name':<16} {'kind':<11} {'level':>5} {'lower':>9} {'upper':>9} {'default':>9} {'step':>7}"]
        for i, n in enumerate(self.names):
            conv = np.degrees if self.is_rotation[i] else (lambda v: v)
            rows.append(
                f"{i:>3} {n:<16} {self.kinds[i]:<11} {self.level[i]:>5} {conv(self.lower[i]):>9.3f} "
                f"{conv(self.upper[i]):>9.3f} {conv(self.default[i]):>9.3f} {conv(self.steps[i]):>7.3f}"
            )
        rows.append("(rotations in degrees, translations in metres)")
        return "\n".join(rows)


def _object_extent(model: mujoco.MjModel) -> float:
    """The diagonal of the box around the bounding spheres of the geoms on moving bodies, at ``qpos0``.

    MuJoCo's ``stat.extent`` (or 1 m) stands in for a model whose moving bodies have no geoms.
    """
    moving = model.body_weldid[model.geom_bodyid] != 0
    if not np.any(moving):
        return float(model.stat.extent) if model.stat.extent > 0 else 1.0
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    centre, radius = data.geom_xpos[moving], model.geom_rbound[moving, None]
    extent = float(np.linalg.norm((centre + radius).max(axis=0) - (centre - radius).min(axis=0)))
    return extent if extent > 0 else 1.0


def _quat_to_euler(quats: np.ndarray) -> np.ndarray:
    norms = np.linalg.norm(quats, axis=1)
    if np.any(norms < 1e-12):
        raise PoseError("qpos holds a zero quaternion; it is not an orientation")
    return Rotation.from_quat(quats, scalar_first=True).as_euler(_EULER)
