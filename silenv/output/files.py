"""Writing results safely: output paths checked before any work, files that appear whole or not at all.

- :func:`check_output_file` and :func:`prepare_run_folder` refuse, before anything is computed, an output
  that cannot be written: a folder given for a file, a path under a file, a folder without write
  permission, or a run folder that already holds a run (unless ``overwrite``; then the previous run's
  files are removed first, so two runs never mix).
- :func:`atomic_path` hands out a temporary name next to the target and renames it into place when the
  writing succeeded, so a reader never sees a half-written file. A run's ``summary.json`` is written
  last: a run folder without one is incomplete.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from silenv.core.exceptions import OutputError

__all__ = ["check_output_file", "prepare_run_folder", "atomic_path", "write_text_atomic", "RUN_FILES", "to_json"]

# what silenv writes into a run folder (--overwrite removes exactly these before a new run)
RUN_FILES = ("metrics.csv", "summary.json", "angles.png", "error.png", "video.mp4", "report.html")
_TEMP_MARK = ".tmp-"


def _writable_ancestor(path: Path, flag: str, start: Path | None = None) -> Path:
    """The nearest existing folder at or above ``start`` (default: ``path``'s folder), checked to be writable."""
    probe = path.parent if start is None else start
    while not probe.exists():
        probe = probe.parent
    if not probe.is_dir():
        raise OutputError(f"{flag} {path} is under {probe}, which is a file, not a folder; give another path")
    if not os.access(probe, os.W_OK | os.X_OK):
        raise OutputError(f"{flag} {path}: cannot write in {probe} (no permission); give a folder you can write to")
    return probe


def check_output_file(path: str | Path, flag: str) -> Path:
    """``path`` as a file that can be written (its folders may not exist yet); raises OutputError otherwise."""
    path = Path(path)
    if str(path).strip() == "":
        raise OutputError(f"{flag} is empty; give a file name")
    if path.is_dir():
        raise OutputError(f"{flag} {path} is a folder; give a file name inside it, e.g. {path / path.name}")
    _writable_ancestor(path, flag)
    if path.exists() and not os.access(path, os.W_OK):
        raise OutputError(f"{flag} {path} exists and cannot be overwritten (no permission)")
    return path


def prepare_run_folder(path: str | Path, overwrite: bool = False, flag: str = "--out") -> Path:
    """Create (or, with ``overwrite``, empty of a previous run's files) the folder a run will be written to."""
    if not str(path).strip():  # before Path(), which makes "" the current folder
        raise OutputError(f"{flag} is empty; give a folder")
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise OutputError(f"{flag} {path} is a file, not a folder; give a folder for the run's files")
    _writable_ancestor(path, flag, start=path)
    if path.is_dir():
        if not os.access(path, os.W_OK | os.X_OK):
            raise OutputError(f"{flag} {path}: cannot write in this folder (no permission)")
        present = sorted(p.name for p in path.iterdir() if p.name in RUN_FILES or _TEMP_MARK in p.name)
        if present and not overwrite:
            raise OutputError(f"{flag} {path} already holds a run ({', '.join(present)}); give another folder, or "
                              "--overwrite to replace that run")
        for name in present:
            (path / name).unlink()
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"{flag} {path}: cannot create this folder ({exc.strerror or exc})") from None
    return path


def remove_if_made_empty(folder: Path, existed: bool) -> None:
    """Remove ``folder`` where it did not exist before (``existed``) and is empty: what a stopped or failed
    training made and left nothing in."""
    if not existed and folder.is_dir() and not any(folder.iterdir()):
        folder.rmdir()


@contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """A temporary path to write ``path``'s content to; renamed over ``path`` once the block succeeds.

    The temporary name keeps the extension, so writers that pick a format from it (matplotlib, OpenCV)
    still do. If the block fails, or writes nothing, ``path`` is left as it was.
    """
    path = Path(path)
    temp = path.with_name(f".{path.stem}{_TEMP_MARK}{os.getpid()}{path.suffix}")
    try:
        yield temp
        if temp.exists():  # a block that wrote nothing leaves ``path`` as it was
            os.replace(temp, path)
    finally:
        if temp.exists():
            temp.unlink()


def write_text_atomic(path: str | Path, text: str) -> Path:
    """Write ``text`` to ``path`` whole or not at all."""
    path = Path(path)
    try:
        with atomic_path(path) as temp:
            temp.write_text(text)
    except OSError as exc:
        if isinstance(exc, OutputError):
            raise
        raise OutputError(f"cannot write {path}: {exc.strerror or exc}") from None
    return path


def _plain(value: Any) -> Any:
    """``value`` with numpy scalars and arrays as Python numbers and lists, NaN and infinity as None, classes
    by their import name, and anything else JSON cannot hold by its repr."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, np.generic | np.ndarray):
        return _plain(value.tolist())
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    if value is None or isinstance(value, bool | int | str):
        return value
    if isinstance(value, type):
        return f"{value.__module__}.{value.__qualname__}"
    return repr(value)


def to_json(value: Any, indent: int | None = 2) -> str:
    """Strict JSON (RFC 8259, which has no NaN) of ``value``, as :func:`_plain` makes it: a missing figure
    (NaN: nothing to average) is ``null``, which every JSON parser reads."""
    return json.dumps(_plain(value), indent=indent, allow_nan=False)
