"""Make optimisers by name: ``optimizers.make("cma-es", popsize=12)``, ``optimizers.available()``."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from optimizers.base import Optimizer, OptionError

__all__ = ["register", "make", "available", "describe"]

_REGISTRY: dict[str, type[Optimizer]] = {}


def register(name: str) -> Callable[[type[Optimizer]], type[Optimizer]]:
    """Class decorator: make the optimiser available under ``name``."""

    def deco(cls: type[Optimizer]) -> type[Optimizer]:
        if name in _REGISTRY:
            raise OptionError(f"an optimiser is already registered as {name!r}")
        cls.name = name
        _REGISTRY[name] = cls
        return cls

    return deco


def available() -> list[str]:
    """Registered optimiser names."""
    return sorted(_REGISTRY)


def make(name: str | Optimizer, preset: str | None = None, **options: Any) -> Optimizer:
    """A new optimiser by name, with an optional preset and options (unknown ones raise OptionError)."""
    if isinstance(name, Optimizer):
        if preset or options:
            raise OptionError("options go with an optimiser name, not with an optimiser instance")
        return name
    try:
        cls = _REGISTRY[name]
    except KeyError:
        raise OptionError(f"unknown optimiser {name!r}; available: {', '.join(available())}") from None
    return cls(preset=preset, **options)


def describe(name: str) -> dict[str, Any]:
    """Options (with defaults) and presets of a registered optimiser."""
    if name not in _REGISTRY:
        raise OptionError(f"unknown optimiser {name!r}; available: {', '.join(available())}")
    cls = _REGISTRY[name]
    return {"name": name, "doc": (cls.__doc__ or "").strip(), "options": dict(cls.defaults),
            "presets": dict(cls.presets)}
