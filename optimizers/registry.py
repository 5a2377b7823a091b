"""Make optimisers by name: ``optimizers.make("cma-es", popsize=12)``, ``optimizers.available()``.

Besides silenv's own optimisers, ``"nevergrad:<Name>"`` makes any optimiser of nevergrad's registry
(:mod:`optimizers.nevergrad_adapter`, needing ``pip install 'silenv[nevergrad]'``); nevergrad is imported
only when such a name is used, and ``available(include_nevergrad=True)`` lists those names too.
"""

from __future__ import annotations

from collections.abc import Callable
from types import ModuleType
from typing import Any

from silenv.optimizers.base import Optimizer, OptionError

__all__ = ["register", "make", "available", "describe", "NEVERGRAD_PREFIX"]

NEVERGRAD_PREFIX = "nevergrad:"

_REGISTRY: dict[str, type[Optimizer]] = {}


def register(name: str) -> Callable[[type[Optimizer]], type[Optimizer]]:
    """Class decorator: make the optimiser available under ``name``."""

    def deco(cls: type[Optimizer]) -> type[Optimizer]:
        if name.startswith(NEVERGRAD_PREFIX):
            raise OptionError(f"{name!r}: names starting with {NEVERGRAD_PREFIX!r} are nevergrad's")
        if name in _REGISTRY:
            raise OptionError(f"an optimiser is already registered as {name!r}")
        cls.name = name
        _REGISTRY[name] = cls
        return cls

    return deco


def _nevergrad_adapter(wanted: str) -> ModuleType:
    """The nevergrad adapter module, imported now; OptionError saying how to install nevergrad if it is absent."""
    try:
        import silenv.optimizers.nevergrad_adapter as adapter
    except ModuleNotFoundError as exc:
        if (exc.name or "").split(".")[0] != "nevergrad":
            raise
        raise OptionError(f"{wanted} needs nevergrad: pip install 'silenv[nevergrad]'") from None
    return adapter


def available(include_nevergrad: bool = False) -> list[str]:
    """Registered optimiser names; with ``include_nevergrad``, then every ``nevergrad:<Name>`` (imports nevergrad)."""
    own = sorted(_REGISTRY)
    if not include_nevergrad:
        return own
    return own + [NEVERGRAD_PREFIX + n for n in _nevergrad_adapter("listing nevergrad's optimisers").names()]


def _lookup(name: str) -> type[Optimizer]:
    if name.startswith(NEVERGRAD_PREFIX):
        return _nevergrad_adapter(f"optimiser {name!r}").optimizer_class(name.removeprefix(NEVERGRAD_PREFIX))
    try:
        return _REGISTRY[name]
    except KeyError:
        raise OptionError(f"unknown optimiser {name!r}; available: {', '.join(available())}, or any nevergrad "
                          f"optimiser as '{NEVERGRAD_PREFIX}<Name>'") from None


def make(name: str | Optimizer, preset: str | None = None, **options: Any) -> Optimizer:
    """A new optimiser by name, with an optional preset and options (unknown ones raise OptionError)."""
    if isinstance(name, Optimizer):
        if preset or options:
            raise OptionError("options go with an optimiser name, not with an optimiser instance")
        return name
    if not isinstance(name, str):
        raise OptionError(f"an optimiser is a name ({', '.join(available())}, or nevergrad:<Name>) or an Optimizer, "
                          f"got {name!r}")
    return _lookup(name)(preset=preset, **options)


def describe(name: str) -> dict[str, Any]:
    """Options (with defaults) and presets of a registered optimiser (or a ``nevergrad:<Name>`` one)."""
    cls = _lookup(name)
    return {"name": name, "doc": (cls.__doc__ or "").strip(), "options": dict(cls.defaults),
            "presets": dict(cls.presets)}
