"""Nelder-Mead simplex from ``scipy.optimize.minimize``, driven through ask/tell.

SciPy calls the objective itself, so the minimiser runs in a helper thread whose objective hands each
point to ``ask`` and waits for ``tell``. ``start`` (a new frame) and ``close`` stop a running minimiser.
The simplex starts at the pose carried in plus ``initial_step`` steps along each DOF; the search is done
in step units and bounded by the DOF bounds (SciPy's bounded Nelder-Mead).
"""

from __future__ import annotations

import queue
import threading

import numpy as np
from scipy.optimize import minimize
from silenv.optimizers.base import Optimizer, check_positive
from silenv.optimizers.registry import register

__all__ = ["NelderMead"]

_DONE = object()
_ABORT = object()


class _Aborted(Exception):
    pass


@register("nelder-mead")
class NelderMead(Optimizer):
    """Adaptive Nelder-Mead (Gao and Han 2012) via SciPy; ``xatol`` in steps, ``fatol`` in error units."""

    defaults = {"initial_step": 2.0, "xatol": 0.1, "fatol": 1e-9}

    def __init__(self, preset: str | None = None, **options):
        super().__init__(preset, **options)
        check_positive(self.name, self.options, ["initial_step", "xatol", "fatol"])
        self._thread: threading.Thread | None = None

    def _start(self, x0: np.ndarray, f0: float) -> None:
        self.close()
        p = self.problem
        self._x0, self._scale = x0, p.steps
        self._points: queue.Queue = queue.Queue(maxsize=1)
        self._values: queue.Queue = queue.Queue(maxsize=1)
        lo, hi = (p.lower - x0) / p.steps, (p.upper - x0) / p.steps
        simplex = np.vstack([np.zeros(p.n_dof), np.eye(p.n_dof) * self.options["initial_step"]])
        simplex = np.clip(simplex, lo, hi)
        # a vertex pinned to a bound collapses the simplex: step the other way there
        pinned = np.all(simplex[1:] == 0, axis=1)
        simplex[1:][pinned] = np.clip(-np.eye(p.n_dof)[pinned] * self.options["initial_step"], lo, hi)
        self._thread = threading.Thread(target=self._run, args=(simplex, list(zip(lo, hi, strict=True))),
                                        daemon=True, name="silenv-nelder-mead")
        self._thread.start()
        self._next = self._points.get()

    def _run(self, simplex: np.ndarray, bounds: list[tuple[float, float]]) -> None:
        def objective(z: np.ndarray) -> float:
            self._points.put(self._x0 + z * self._scale)
            value = self._values.get()
            if value is _ABORT:
                raise _Aborted
            return value

        opts = {"initial_simplex": simplex, "xatol": self.options["xatol"], "fatol": self.options["fatol"],
                "maxfev": 10**9, "maxiter": 10**9, "adaptive": True}
        try:
            minimize(objective, simplex[0], method="Nelder-Mead", bounds=bounds, options=opts)
        except _Aborted:
            pass
        finally:
            self._points.put(_DONE)

    def _ask(self) -> np.ndarray | None:
        return None if self._next is _DONE else self._next[None]

    def _tell(self, X: np.ndarray, f: np.ndarray) -> None:
        self._values.put(float(f[0]))
        self._next = self._points.get()

    def close(self) -> None:
        if self._thread is None:
            return
        if self._thread.is_alive():
            if self._next is not _DONE:  # the minimiser waits for a value: make it stop
                self._values.put(_ABORT)
            self._thread.join()
        self._thread = None
