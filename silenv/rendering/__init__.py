"""Silhouette renderers behind one interface; see :class:`~silenv.rendering.base.Renderer`."""

from silenv.rendering import fast, mujoco_gl, raycast  # noqa: F401  (register the backends)
from silenv.rendering.base import Renderer, available_backends, make_renderer, parse_resolution, register_backend

__all__ = ["Renderer", "available_backends", "make_renderer", "parse_resolution", "register_backend"]
