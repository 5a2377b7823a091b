"""Making renderers by backend name: ``auto`` resolved to ``fast`` where it draws the scene, else ``raycast``.

The backends register themselves (:func:`silenv.rendering.base.register_backend`); this module knows which
backend draws which scene and checks a backend's options before it is made.
"""

from __future__ import annotations

import inspect
import warnings
from typing import Any

from silenv.core.exceptions import OptionError
from silenv.model.scene import Scene
from silenv.rendering.base import Renderer, available_backends, backend_class
from silenv.rendering.fast import unsupported_reason

__all__ = ["make_renderer", "resolve_backend", "backend_takes", "BackendFallbackWarning"]


class BackendFallbackWarning(UserWarning):
    """``backend="auto"`` could not use the ``fast`` backend for a scene and used ``raycast`` instead."""


_fallbacks_reported: set[str] = set()


def resolve_backend(scene: Scene, backend: str = "auto") -> str:
    """The backend ``make_renderer`` uses: ``auto`` is ``fast`` where it draws the scene, else ``raycast``.

    A fallback is reported once per reason with a :class:`BackendFallbackWarning`.
    """
    if backend != "auto":
        if backend not in available_backends():
            raise OptionError(f"unknown renderer backend {backend!r}; available: {['auto', *available_backends()]}")
        return backend
    reason = unsupported_reason(scene)
    if reason is None:
        return "fast"
    if reason not in _fallbacks_reported:
        _fallbacks_reported.add(reason)
        warnings.warn(f"scene {scene.name!r}: {reason}; rendering with the slower 'raycast' backend instead",
                      BackendFallbackWarning, stacklevel=3)
    return "raycast"


def backend_takes(backend: str, option: str) -> bool:
    """Whether the named backend (not ``auto``) has the constructor option ``option``."""
    return option in inspect.signature(backend_class(backend).__init__).parameters


def make_renderer(scene: Scene, backend: str = "auto", resolution: tuple[int, int] | str = (80, 60),
                  **options: Any) -> Renderer:
    """A renderer of ``scene``'s cameras at ``resolution`` (W, H) with the named backend.

    ``backend="auto"`` (the default) picks ``fast`` wherever it supports the scene, otherwise ``raycast``
    with a warning that says why; see :func:`resolve_backend`.
    """
    chosen = resolve_backend(scene, backend)
    cls = backend_class(chosen)
    accepted = set(inspect.signature(cls.__init__).parameters) - {"self", "scene", "resolution"}
    unknown = sorted(set(options) - accepted)
    if unknown:
        why = f" (backend 'auto' fell back to {chosen!r} for this scene)" if backend != chosen else ""
        raise OptionError(f"backend {chosen!r} has no option(s) {unknown}{why}; its options: "
                         f"{sorted(accepted) or 'none'}")
    return cls(scene, resolution, **options)
