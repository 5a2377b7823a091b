"""Plug-ins by entry point: ``KIND:ARGUMENT`` settings whose ``KIND`` names an entry point of a group, so
that a lower layer (tracking) can use what a higher one (learning) provides without importing it."""

from __future__ import annotations

import functools
from importlib.metadata import entry_points
from typing import Any

__all__ = ["plugin_kinds", "load_plugin"]


def plugin_kinds(group: str) -> list[str]:
    """The ``KIND`` of every plug-in of entry point ``group`` installed, without loading any."""
    return sorted(ep.name for ep in entry_points(group=group))


@functools.cache
def load_plugin(group: str, kind: str) -> Any | None:
    """What entry point ``kind`` of ``group`` names, loaded once; None where none is installed."""
    found = [ep for ep in entry_points(group=group) if ep.name == kind]
    return found[0].load() if found else None
