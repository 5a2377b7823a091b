"""Any optimiser of nevergrad's registry as a silenv optimiser: ``optimizers.make("nevergrad:NGOpt")``.

This module imports nevergrad; :mod:`optimizers.registry` imports it only when a ``nevergrad:`` name is
used, so silenv runs without nevergrad installed.

Every frame gets a fresh nevergrad optimiser on ``ng.p.Array(init=x0)``: the pose carried in is the
centre, the problem's bounds are the array's (nevergrad's "bouncing" keeps every candidate inside them),
the mutation scale is ``sigma`` steps per DOF, the budget is the frame's render budget (so NGOpt picks
its algorithm knowing it), ``num_workers`` is ``batch``, and the random state is drawn from the frame's
generator, so a seeded run repeats exactly.

What it does not do:

- Sample the whole box: nevergrad's full-range sampling is off, so population methods (DE, PSO) draw
  their first population around ``x0`` rather than uniformly over the bounds; tracking searches near
  the pose carried in.
- Tell nevergrad the error of ``x0``: not every nevergrad optimiser accepts a candidate it did not ask
  for. Many ask ``x0`` itself first, which the objective's cache answers without a render.
- Spend renders nevergrad's budget did not count: a revisited pose costs no render but counts as an
  ask, so a frame can end (``ask()`` returns None) with renders left.
- Tell a partly evaluated batch: as in :mod:`optimizers.base`, the frame is over then, and the next
  frame's optimiser is a new one.

Importing this module changes nevergrad in one place, for the whole process: see
:func:`_surrogate_failures_fall_back`.
"""

from __future__ import annotations

import difflib
import functools
import warnings
from collections.abc import Callable
from typing import Any, ClassVar, cast

import nevergrad as ng
import numpy as np
from nevergrad.optimization import metamodel, optimizerlib
from silenv.optimizers.base import Optimizer, OptionError, Problem, check_positive, check_whole

__all__ = ["NevergradOptimizer", "PREFIX", "names", "optimizer_class"]

PREFIX = "nevergrad:"


def _surrogate_failures_fall_back() -> None:
    """Turn a TypeError in nevergrad's surrogate fit (``metamodel.learn_on_k_best``) into a MetaModelFailure.

    nevergrad 1.0.12, the latest release, calls ``float()`` there on a 1-element array, which numpy 2.4
    made a TypeError (nevergrad issue #1612 foresaw it). NGOpt picks MetaModel for most of silenv's
    problem sizes, and the fit runs once the archive holds about ``n_dof**2 / 2`` points (21 for 5 DOFs,
    253 for the hand's 21), so without this NGOpt crashes mid-frame; worse, the surrogate's inner Powell
    thread then keeps the process from exiting. Every caller of the fit (MetaModel, CMA and DE with
    ``high_speed``) already takes a MetaModelFailure to mean "no surrogate step this time", so they fall
    back to their base algorithm. Other failures are left alone. The exception is raised outside the
    handler so no traceback keeps the Powell optimiser (and its thread) alive.
    """
    learn: Callable[..., Any] = metamodel.learn_on_k_best

    @functools.wraps(learn)
    def learn_or_fail(*args: Any, **kwargs: Any) -> Any:
        try:
            return learn(*args, **kwargs)
        except TypeError as exc:
            reason = f"surrogate fit failed: {exc}"
        raise metamodel.MetaModelFailure(reason)

    metamodel.learn_on_k_best = learn_or_fail  # DE calls it through the module
    optimizerlib.learn_on_k_best = learn_or_fail  # MetaModel and CMA imported the name


_surrogate_failures_fall_back()


def names() -> list[str]:
    """The names of nevergrad's registry, without the ``nevergrad:`` prefix."""
    return sorted(ng.optimizers.registry)


@functools.cache
def optimizer_class(ng_name: str) -> type[NevergradOptimizer]:
    """The silenv optimiser class for nevergrad's ``ng_name``; an unknown name raises OptionError."""
    if ng_name not in ng.optimizers.registry:
        by_lower = {n.lower(): n for n in names()}
        close = [by_lower[c] for c in difflib.get_close_matches(ng_name.lower(), by_lower, n=5)]
        hint = f"; close matches: {', '.join(PREFIX + c for c in close)}" if close else ""
        raise OptionError(f"unknown nevergrad optimiser {PREFIX + ng_name!r}{hint}; all of them: "
                          "optimizers.available(include_nevergrad=True)")
    family = " ".join((ng.optimizers.registry[ng_name].__doc__ or "").split("\n\n")[0].split())
    doc = f"nevergrad's {ng_name}{f' ({family})' if family else ''}.\n\n{NevergradOptimizer.__doc__}"
    attrs = {"name": PREFIX + ng_name, "ng_name": ng_name, "__doc__": doc, "__module__": __name__}
    return cast(type[NevergradOptimizer], type(f"Nevergrad{ng_name}", (NevergradOptimizer,), attrs))


class NevergradOptimizer(Optimizer):
    """A nevergrad optimiser, new at every frame; options: ``batch`` candidates per ask (nevergrad's
    ``num_workers``; 1 for algorithms that only run sequentially) and ``sigma``, the initial mutation scale
    in steps of each DOF.

    Made by name through :func:`optimizer_class`, one subclass per nevergrad name (``ng_name``).
    """

    ng_name: ClassVar[str] = ""
    defaults = {"batch": 8, "sigma": 3.0}

    def __init__(self, preset: str | None = None, **options: Any):
        super().__init__(preset, **options)
        check_whole(self.name, self.options, ["batch"])
        check_positive(self.name, self.options, ["sigma"])
        self._ng: Any = None
        self._asked: list[Any] = []
        # nevergrad refuses some settings only when an optimiser is made or first asked (a sequential-only
        # algorithm with several workers, a package it needs): find out now, with the option to blame
        if self._fails(self.options["batch"], 100) is not None:
            error = self._fails(1, 100)
            if error is None:
                raise OptionError(f"{self.name} asks one candidate at a time: set option 'batch' to 1, "
                                  f"not {self.options['batch']}")
            raise OptionError(f"{self.name} cannot run here: {error}")

    def _fails(self, num_workers: int, renders_per_frame: int | None) -> str | None:
        """Why nevergrad cannot make and ask this optimiser on a small problem, or None when it can."""
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # inefficient settings are fine for a trial
                array = ng.p.Array(shape=(2,))
                array.random_state = np.random.RandomState(0)  # unseeded, nevergrad would draw on np.random's
                self._make(array, renders_per_frame, num_workers).ask()
        except Exception as exc:  # nevergrad's algorithms fail in their own ways
            return f"{type(exc).__name__}: {exc}".rstrip(": ")
        return None

    def _make(self, parametrization: Any, renders_per_frame: int | None, num_workers: int) -> Any:
        return ng.optimizers.registry[self.ng_name](parametrization=parametrization, budget=renders_per_frame,
                                                    num_workers=num_workers)

    def setup(self, problem: Problem, renders_per_frame: int | None = None) -> None:
        """As :meth:`Optimizer.setup`; with no budget (a wall-clock rate), refuses algorithms that need one."""
        super().setup(problem, renders_per_frame)
        if renders_per_frame is None and (error := self._fails(self._workers, None)) is not None:
            raise OptionError(f"{self.name} needs a render budget per frame, so it cannot run under a wall-clock "
                              f"rate ({error})")

    @property
    def _workers(self) -> int:
        batch = int(self.options["batch"])
        return batch if self.renders_per_frame is None else min(batch, self.renders_per_frame)

    def _start(self, x0: np.ndarray, f0: float) -> None:
        p = self.problem
        # sigma before bounds: nevergrad checks the bounds' distance in sigmas when they are set
        array = ng.p.Array(init=x0).set_mutation(sigma=self.options["sigma"] * p.steps)
        array.set_bounds(p.lower, p.upper, full_range_sampling=False)
        array.random_state = np.random.RandomState(int(self.rng.integers(2**32)))
        # the last frame's goes, a recast one's thread too
        self._ng = self._make(array, self.renders_per_frame, self._workers)
        self._asked = []

    def _ask(self) -> np.ndarray | None:
        cap = self.renders_per_frame
        left = self._workers if cap is None else min(self._workers, cap - self._ng.num_ask)
        if left <= 0:
            return None
        self._asked = [self._ng.ask() for _ in range(left)]
        return np.array([c.value for c in self._asked])

    def _tell(self, X: np.ndarray, f: np.ndarray) -> None:
        # nevergrad takes back the candidates it gave (X holds their values, clipped to no effect)
        for candidate, value in zip(self._asked, f, strict=True):
            self._ng.tell(candidate, float(value))

    def close(self) -> None:
        """Drop the frame's nevergrad optimiser: recast ones (BFGS, Cobyla, ...) stop their thread then."""
        self._ng, self._asked = None, []
