"""Documented limits that keep a run from hanging or exhausting memory, checked before the work starts.

- Memory: what a run would hold (a sequence's trajectory and cached target images, a benchmark's poses
  and images, a training's replay buffer, rollout, cloned pairs, proposal batch and held-out pairs) is
  estimated before it is allocated and refused above :func:`memory_limit`, 8 GiB unless
  the environment variable ``SILENV_MEMORY_LIMIT_GB`` says otherwise.
- Budget: at most :data:`MAX_RENDERS_PER_FRAME` renders per frame (a few seconds of rendering per frame
  on a laptop); more could never be spent in reasonable time.
- Wall clock: ``realtime_hz`` from 0.1 to 1000 frames per second (:data:`REALTIME_HZ_RANGE`).
- Sequences: ``fps`` from 0.01 to 10,000 frames per second (:data:`FPS_RANGE`) and ``speed`` from
  0.001 to 1000 (:data:`SPEED_RANGE`); beyond them a motion's times overflow or stand still.
- Worker processes (sweeps' ``--workers``, training's ``--envs``): at most :data:`MAX_WORKERS`, and no more
  than the memory holds at :data:`WORKER_BYTES` each.
- Shape parameters: each scale within :data:`SHAPE_RANGE` (0.1 to 10).
- Resolution: at least :data:`MIN_SIDE` pixels a side and at most :data:`MAX_PIXELS` pixels per camera
  image; above :data:`LARGE_PIXELS` a
  :class:`CostWarning` says what the resolution costs.
"""

from __future__ import annotations

import os
import warnings

from silenv.core.exceptions import OptionError

__all__ = ["memory_limit", "check_memory", "check_workers", "WORKER_BYTES", "MAX_WORKERS", "MAX_RENDERS_PER_FRAME",
           "REALTIME_HZ_RANGE", "FPS_RANGE", "SPEED_RANGE", "MAX_PIXELS", "MAX_INIT_RENDERS", "LARGE_PIXELS",
           "CostWarning", "check_resolution", "MIN_SIDE", "SHAPE_RANGE"]

MAX_RENDERS_PER_FRAME = 1_000_000
MAX_INIT_RENDERS = 1_000_000  # renders of one automatic initialisation
REALTIME_HZ_RANGE = (0.1, 1000.0)  # frames per second of a wall-clock stream
FPS_RANGE = (0.01, 10_000.0)  # frame rate of a sequence
SPEED_RANGE = (0.001, 1000.0)  # motion speed factor
MAX_PIXELS = 4096 * 4096
MIN_SIDE = 8  # pixels: a smaller image holds too little of the object to track (the features need 8x8)
SHAPE_RANGE = (0.1, 10.0)  # a shape parameter's scale: beyond it the model is no longer the object
LARGE_PIXELS = 640 * 480
_DEFAULT_MEMORY_GB = 8.0


class CostWarning(UserWarning):
    """A setting that will make a run slow or large (but that stays within the limits)."""


def memory_limit() -> int:
    """The most bytes a run may plan to hold: ``SILENV_MEMORY_LIMIT_GB`` GiB, 8 by default."""
    text = os.environ.get("SILENV_MEMORY_LIMIT_GB", "")
    try:
        gib = float(text) if text else _DEFAULT_MEMORY_GB
    except ValueError:
        raise OptionError(f"SILENV_MEMORY_LIMIT_GB must be a number of GiB, got {text!r}") from None
    if not gib > 0:
        raise OptionError(f"SILENV_MEMORY_LIMIT_GB must be positive, got {text!r}")
    return int(gib * 2**30)


def check_memory(what: str, nbytes: float, fix: str) -> None:
    """Refuse to allocate ``nbytes`` for ``what`` above the limit, saying how much and what to change."""
    limit = memory_limit()
    if nbytes > limit:
        raise OptionError(f"{what} would take {nbytes / 2**30:,.1f} GiB, above silenv's limit of "
                          f"{limit / 2**30:,.1f} GiB (SILENV_MEMORY_LIMIT_GB); {fix}")


WORKER_BYTES = 400 * 2**20  # a worker process's memory: Python, numba, silenv, one run (torch adds more)
MAX_WORKERS = 256  # processes side by side: more is a typo, whatever the memory


def check_workers(count: int, what: str, fix: str) -> int:
    """Refuse to start ``count`` worker processes above :data:`MAX_WORKERS` or beyond memory (each
    :data:`WORKER_BYTES`), before any starts; ``what`` names the setting and ``fix`` says what to change."""
    if count > MAX_WORKERS:
        raise OptionError(f"{what} asks for {count:,} worker processes, more than {MAX_WORKERS}; {fix}")
    check_memory(f"{count:,} worker processes ({what})", count * WORKER_BYTES, fix)
    return count


def check_resolution(width: int, height: int) -> None:
    """Refuse images above :data:`MAX_PIXELS` or under :data:`MIN_SIDE` pixels a side; warn above
    :data:`LARGE_PIXELS` with what they cost."""
    if min(width, height) < MIN_SIDE:
        raise OptionError(f"resolution {width}x{height} is too small: at least {MIN_SIDE} pixels a side, and tracking "
                          "needs far more of the object to see (the paper used 80x60)")
    pixels = width * height
    if pixels > MAX_PIXELS:
        raise OptionError(f"resolution {width}x{height} has {pixels:,} pixels per camera image, above silenv's limit "
                          f"of {MAX_PIXELS:,} (4096x4096); silhouette tracking needs far fewer (the paper used 80x60)")
    if pixels > LARGE_PIXELS:
        warnings.warn(f"resolution {width}x{height} has {pixels / (80 * 60):,.0f} times the pixels of 80x60: each "
                      f"render and each cached target image costs that much more ({pixels / 2**20:,.1f} MiB per "
                      "camera image)", CostWarning, stacklevel=3)
