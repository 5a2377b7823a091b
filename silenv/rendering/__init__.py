"""Silhouette renderers behind one interface; see :class:`~silenv.rendering.base.Renderer`."""

from silenv.rendering import fast, mujoco_gl, raycast  # noqa: F401  (register the backends)
from silenv.rendering.base import Renderer, available_backends, parse_resolution, register_backend
from silenv.rendering.factory import BackendFallbackWarning, backend_takes, make_renderer, resolve_backend

__all__ = ["BackendFallbackWarning", "Renderer", "available_backends", "backend_takes", "make_renderer",
           "parse_resolution", "register_backend", "resolve_backend"]
