"""The renderer interface every silhouette backend implements, and the backend registry."""

from __future__ import annotations

import time
from abc import ABC, abstractmethod
from collections.abc import Callable
from typing import Any, ClassVar

import numpy as np

from silenv.core.checks import is_whole
from silenv.core.exceptions import InputError, OptionError, UsageError
from silenv.core.limits import check_resolution
from silenv.model.cameras import CameraRig
from silenv.model.kinematics import GeomFrames
from silenv.model.scene import Scene
from silenv.rendering.counts import PixelCounts, Target, count_pixels

__all__ = ["Renderer", "register_backend", "available_backends", "backend_class", "parse_resolution"]

_BACKENDS: dict[str, type[Renderer]] = {}


def parse_resolution(resolution: tuple[int, int] | str) -> tuple[int, int]:
    """``(W, H)`` from a tuple or a ``"WxH"`` string; raises OptionError naming the bad value."""
    if isinstance(resolution, str):
        try:
            w, h = (int(v) for v in resolution.lower().split("x"))
        except ValueError:
            raise OptionError(f"resolution {resolution!r} is not of the form WIDTHxHEIGHT, e.g. 80x60") from None
    else:
        try:
            values = tuple(resolution)
        except TypeError:
            values = ()
        if len(values) != 2 or not all(is_whole(v) for v in values):
            raise OptionError(f"resolution must be (width, height) in whole pixels, got {resolution!r}")
        w, h = (int(v) for v in values)
    if w <= 0 or h <= 0:
        raise OptionError(f"resolution must be positive, got {w}x{h}")
    return w, h


class Renderer(ABC):
    """Poses in, boolean silhouettes out: ``(n_dof,) -> (n_cameras, H, W)``, ``(B, n_dof) -> (B, n_cameras, H, W)``.

    Poses are validated and posed once per call by the scene's compiled :class:`~silenv.model.kinematics.Kinematics`;
    backends implement :meth:`_render_parts` on the resulting :class:`~silenv.model.kinematics.GeomFrames`, and
    may override :meth:`_render_masks` and :meth:`_count` when they can do those more cheaply than by
    drawing part ids. Heavy resources (GL contexts, per-thread data) are created lazily on first use, in
    the process that renders, and dropped when the renderer is pickled, so a renderer can be built in
    one process and used in another.
    """

    name: ClassVar[str]
    counts_groups: ClassVar[bool] = False  # whether count_groups_valid() works (the backend counts by group)

    def __init__(self, scene: Scene, resolution: tuple[int, int] | str = (80, 60)):
        self.scene = scene
        self.width, self.height = parse_resolution(resolution)
        check_resolution(self.width, self.height)
        self.rig: CameraRig = scene.cameras.at_resolution(self.width, self.height)

    @property
    def n_cameras(self) -> int:
        return len(self.rig)

    @property
    def image_shape(self) -> tuple[int, int, int]:
        """``(n_cameras, H, W)`` of one pose's silhouettes."""
        return (self.n_cameras, self.height, self.width)

    def pose(self, poses: np.ndarray) -> tuple[GeomFrames, bool]:
        """Validated poses posed by the scene's kinematics, and whether a single pose was given."""
        space = self.scene.pose_space
        arr, single = space.validate(poses)
        return self.scene.kinematics.frames(space.qpos_of_valid(arr)), single

    def render(self, poses: np.ndarray) -> np.ndarray:
        """Boolean silhouettes of one pose or a batch of poses (poses outside bounds raise PoseError)."""
        frames, single = self.pose(poses)
        out = np.empty((len(frames), *self.image_shape), dtype=bool)
        if len(frames):
            self._render_masks(frames, out)
        return out[0] if single else out

    def render_parts(self, poses: np.ndarray) -> np.ndarray:
        """Per-pixel part index into ``scene.part_names`` (``-1`` for background), ``int16``, same shapes."""
        frames, single = self.pose(poses)
        out = np.empty((len(frames), *self.image_shape), dtype=np.int16)
        if len(frames):
            self._render_parts(frames, out)
        return out[0] if single else out

    def count(self, poses: np.ndarray, target: Target, images: bool = False) -> tuple[PixelCounts, np.ndarray | None]:
        """Pixel counts of a batch of poses ``(B, n_dof)`` against ``target``, and their silhouettes if asked.

        The counts are what every error measure is computed from (:mod:`silenv.tracking.measures`); with
        ``images=False`` a backend that counts in its kernel writes no image at all.
        """
        arr, _ = self.scene.pose_space.validate(np.atleast_2d(poses))
        return self.count_valid(arr, target, images)

    def count_valid(self, poses: np.ndarray, target: Target,
                    images: bool = False) -> tuple[PixelCounts, np.ndarray | None]:
        """:meth:`count` of poses ``(B, n_dof)`` that :meth:`PoseSpace.validate` has already accepted (the
        objective validates each batch once); poses not so checked may give wrong counts, not errors."""
        if not isinstance(target, Target):
            raise InputError(f"count() needs a prepared Target (Target.of(silhouettes) or ErrorMeasure.prepare), got "
                            f"{type(target).__name__}")
        if target.mask.shape != self.image_shape:
            raise InputError(f"the target has shape {target.mask.shape}; this renderer draws {self.image_shape}")
        if not len(poses):
            empty = np.zeros((0, self.n_cameras), dtype=np.int64)
            return (PixelCounts(empty, empty, target.area, None if target.weights is None else empty.astype(float)),
                    np.zeros((0, *self.image_shape), dtype=bool) if images else None)
        return self._count(self.scene.kinematics.frames(self.scene.pose_space.qpos_of_valid(poses)), target, images)

    def count_groups_valid(self, poses: np.ndarray, target: Target, part_group: np.ndarray,
                           n_groups: int) -> tuple[PixelCounts, np.ndarray]:
        """:meth:`count_valid`, plus each pose's differing pixels by group of parts ``(B, n_groups + 1)``.

        ``part_group`` gives each part of ``scene.part_names`` its group, ``0 .. n_groups - 1``, or -1 for
        none; groups are best numbered root first. A model pixel outside the target counts for the
        lowest-numbered group covering it (so a limb in front of the trunk leaves the trunk's pixels to the
        trunk); a target pixel that no part covers counts for the group of the nearest model pixel (3-4
        chamfer distance); the last column holds what falls to no group, and a camera's target pixels when
        that camera sees no part. The columns sum to the XOR count of each pose. This is how a partitioned search
        scores each limb of a candidate by its own pixels: a limb's entry changes only with that limb's
        pixels and the target pixels nearest to it. Backends with ``counts_groups`` (the fast one) do it;
        others raise UsageError.
        """
        part_group = np.asarray(part_group)
        if part_group.shape != (len(self.scene.part_names),) or not np.issubdtype(part_group.dtype, np.integer):
            raise InputError(f"part_group must hold one whole number per part, shape ({len(self.scene.part_names)},), "
                             f"got {part_group.dtype} {part_group.shape}")
        if not is_whole(n_groups) or n_groups < 1 or part_group.max(initial=-1) >= n_groups or part_group.min() < -1:
            raise InputError(f"part_group's groups run from 0 to n_groups - 1 (or -1 for none); got n_groups "
                             f"{n_groups!r} and groups {sorted(set(part_group.tolist()))}")
        if not isinstance(target, Target) or target.mask.shape != self.image_shape:
            raise InputError(f"count_groups_valid() needs a prepared Target of shape {self.image_shape}")
        if not len(poses):
            empty = np.zeros((0, self.n_cameras), dtype=np.int64)
            return (PixelCounts(empty, empty, target.area, None if target.weights is None else empty.astype(float)),
                    np.zeros((0, int(n_groups) + 1), dtype=np.int64))
        frames = self.scene.kinematics.frames(self.scene.pose_space.qpos_of_valid(poses))
        return self._count_groups(frames, target, part_group.astype(np.int64), int(n_groups))

    def warm_up(self) -> float:
        """Do the one-time work of a first render now (compiling kernels, making contexts): counts against a
        target in one call and in a batch large enough to be shared out, so that no later call pays for it.
        Returns the seconds it took; cheap when already done."""
        start = time.perf_counter()
        space = self.scene.pose_space
        target = Target.of(np.zeros(self.image_shape, dtype=bool))
        self.count(space.default[None], target)  # through validation, as an objective's first call goes
        batch = np.repeat(space.default[None], 16, axis=0)
        batch.flags.writeable = False  # an optimiser's asks are read-only, which compiled code types apart
        self.count(batch, target)
        return time.perf_counter() - start

    @abstractmethod
    def _render_parts(self, frames: GeomFrames, out: np.ndarray) -> None:
        """Fill ``out`` ``(B, n_cameras, H, W)`` with part ids for each pose of ``frames``."""

    def _render_masks(self, frames: GeomFrames, out: np.ndarray) -> None:
        """Fill ``out`` ``(B, n_cameras, H, W)`` with silhouettes; by default from the part ids."""
        parts = np.empty(out.shape, dtype=np.int16)
        self._render_parts(frames, parts)
        np.greater_equal(parts, 0, out=out)

    def _count(self, frames: GeomFrames, target: Target, images: bool) -> tuple[PixelCounts, np.ndarray | None]:
        sils = np.empty((len(frames), *self.image_shape), dtype=bool)
        self._render_masks(frames, sils)
        return count_pixels(sils, target), (sils if images else None)

    def _count_groups(self, frames: GeomFrames, target: Target, part_group: np.ndarray,
                      n_groups: int) -> tuple[PixelCounts, np.ndarray]:
        raise UsageError(f"the {self.name} backend does not count pixels by group of parts; use the fast backend "
                         "(see Renderer.counts_groups)")

    def close(self) -> None:
        """Release heavy resources now (they are recreated if the renderer is used again)."""

    def __getstate__(self) -> dict[str, Any]:
        self.close()
        return dict(self.__dict__)

    def __enter__(self) -> Renderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.scene.name!r}, {self.width}x{self.height}, {self.n_cameras} cameras)"


def register_backend(name: str) -> Callable[[type[Renderer]], type[Renderer]]:
    """Class decorator that makes a renderer available to :func:`make_renderer` under ``name``."""

    def deco(cls: type[Renderer]) -> type[Renderer]:
        cls.name = name
        _BACKENDS[name] = cls
        return cls

    return deco


def available_backends() -> list[str]:
    """Names of the registered renderer backends."""
    return sorted(_BACKENDS)


def backend_class(name: str) -> type[Renderer]:
    """The renderer class registered as ``name`` (OptionError naming the registered ones otherwise)."""
    try:
        return _BACKENDS[name]
    except KeyError:
        raise OptionError(f"unknown renderer backend {name!r}; available: {['auto', *available_backends()]}") from None
