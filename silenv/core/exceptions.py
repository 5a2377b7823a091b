"""The errors a user can cause, all derived from :class:`SilenvError`.

Each names what was wrong and how to put it right. They also derive from the built-in exception a caller
would expect (``ValueError`` for bad values, ``OSError`` for files, ``RuntimeError`` for calls made in the
wrong state), so ``except ValueError`` keeps working. Anything else that escapes silenv is a bug: the
command line prints a ``SilenvError`` as one line and exits with status 2, and lets every other exception
show its traceback.

This module imports nothing of silenv, so any part of the project (the optimisers too) can raise these.
"""

from __future__ import annotations

__all__ = ["SilenvError", "SceneError", "CalibrationError", "PoseError", "OptionError", "InputError",
           "OutputError", "RendererError", "UsageError", "BudgetExhausted", "WorkerError", "SilenvWarning"]


class SilenvError(Exception):
    """Base of every error that a user's input, files, settings or calls can cause."""


class SceneError(SilenvError, ValueError):
    """A scene name, description, MJCF model, pose-space setting or shape parameter that cannot be used."""


class CalibrationError(SilenvError, ValueError):
    """A calibration file or camera description that is missing fields or is inconsistent."""


class PoseError(SilenvError, ValueError):
    """A pose or action of the wrong shape, with NaN, outside the bounds, or a DOF name that does not exist."""


class OptionError(SilenvError, ValueError):
    """An unknown or invalid setting: an optimiser option or budget, a backend or its options, a resolution, a
    run setting (frames, fps, noise, clock)."""


class InputError(SilenvError, ValueError):
    """Data given to silenv that it cannot use: target silhouettes, sequences and their frames, poses from files."""


class OutputError(SilenvError, OSError):
    """A result that cannot be written where it was asked to go."""


class RendererError(SilenvError, RuntimeError):
    """A renderer backend that cannot run here (no OpenGL context, a process forked after EGL was used)."""


class UsageError(SilenvError, RuntimeError):
    """A call made in the wrong state, such as stepping an env whose episode is over."""


class BudgetExhausted(UsageError):
    """More renders were asked for than the frame's budget has left."""


class WorkerError(SilenvError, RuntimeError):
    """A worker process of a sweep died (killed, out of memory): the finished runs are kept."""


class SilenvWarning(UserWarning):
    """Something the user should know that does not stop the work (values clipped to bounds, costs)."""
