"""The optimiser interface: ask/tell over a bounded DOF vector, with a hierarchy and a render budget.

An optimiser knows a :class:`Problem` (bounds, step sizes, hierarchy levels as index groups) and nothing
of what the DOFs mean. Per video frame the driver calls ``start(x0, f0, rng)`` with the pose carried in
and its error, then alternates ``ask()`` (a batch of candidates, rows inside the bounds, or ``None`` when
the optimiser has nothing left worth trying this frame) and ``tell(X, f)``. When the frame's budget runs
out mid-batch the driver tells only the evaluated leading rows; the optimiser keeps its best but its
search state is not updated, since the next ``start`` begins a new frame anyway.

An optimiser whose pending ask has :attr:`Optimizer.wants_chain_errors` would also like each candidate's
error split by the problem's chains: a driver that can (the tracker's, with the fast renderer and a
pixel-count error) passes ``tell(X, f, chain_errors)``, ``(k, n_chains + 1)``, whose last column is what falls
to no chain; any other driver passes none and the optimiser does without.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Generator, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from silenv.core.checks import is_finite_number, is_flag, is_whole
from silenv.core.exceptions import OptionError, UsageError

__all__ = ["Problem", "Optimizer", "SequentialOptimizer", "ByChain", "OptionError", "GENERATIONS_PER_FRAME",
           "population_for"]


# how far a told candidate may be from the asked one, as np.allclose: a driver may have rounded it
_TELL_ATOL, _TELL_RTOL = 1e-9, 1e-5

# a population optimiser left to size its population runs this many generations per frame, as FORTH's PSO
# does (64 particles x 25 generations at 1,600 renders per frame): whole batches for the renderer, each
# generation's bookkeeping shared by many candidates, and still many updates of the search per frame
GENERATIONS_PER_FRAME = 25


def population_for(renders_per_frame: int | None, least: int) -> int:
    """A population for ``renders_per_frame``: that ``// GENERATIONS_PER_FRAME``, at least ``least``."""
    return least if renders_per_frame is None else max(least, int(renders_per_frame) // GENERATIONS_PER_FRAME)


@dataclass(frozen=True)
class Problem:
    """Bounds ``lower``/``upper``, default ``steps``, hierarchy ``levels`` (DOF index arrays, root first) and
    ``chains``: groups of DOFs that move together down the parameter tree (DOF index arrays, root first; the
    unbranched chains of a kinematic tree), which partitioned searches visit one at a time, with
    ``chain_parents``: each chain's parent chain (an earlier one), -1 for none. Either of ``levels``, ``chains``
    left empty is every DOF in one group, resp. the levels; ``chain_parents`` left empty makes each chain the
    child of the one before it."""

    lower: np.ndarray
    upper: np.ndarray
    steps: np.ndarray
    levels: tuple[np.ndarray, ...] = field(default=())
    names: tuple[str, ...] = field(default=())
    chains: tuple[np.ndarray, ...] = field(default=())
    chain_parents: tuple[int, ...] = field(default=())

    def __post_init__(self) -> None:
        lower, upper, steps = (np.asarray(v, dtype=np.float64).copy() for v in (self.lower, self.upper, self.steps))
        if not (lower.shape == upper.shape == steps.shape) or lower.ndim != 1:
            raise OptionError("lower, upper and steps must be 1-D arrays of one length")
        if np.any(lower >= upper) or np.any(steps <= 0):
            raise OptionError("bounds must have lower < upper and steps must be positive")
        levels = tuple(np.asarray(lv, dtype=np.int64) for lv in self.levels) or (np.arange(lower.size),)
        chains = tuple(np.asarray(c, dtype=np.int64) for c in self.chains) or levels
        for what, groups in (("levels", levels), ("chains", chains)):
            if not np.array_equal(np.sort(np.concatenate(groups)), np.arange(lower.size)):
                raise OptionError(f"{what} must cover every DOF index exactly once")
        object.__setattr__(self, "lower", lower)
        object.__setattr__(self, "upper", upper)
        object.__setattr__(self, "steps", steps)
        object.__setattr__(self, "levels", levels)
        parents = tuple(int(v) for v in self.chain_parents) or tuple(range(-1, len(chains) - 1))
        if len(parents) != len(chains) or any(not -1 <= q < c for c, q in enumerate(parents)):
            raise OptionError(f"chain_parents must give each of the {len(chains)} chains an earlier chain or -1, got "
                              f"{list(self.chain_parents)}")
        object.__setattr__(self, "chains", chains)
        object.__setattr__(self, "chain_parents", parents)

    @property
    def n_dof(self) -> int:
        return self.lower.size

    @property
    def leaf_chains(self) -> list[int]:
        """The chains that are no chain's parent (a kinematic tree's fingers or limbs), in order."""
        return [c for c in range(len(self.chains)) if c not in self.chain_parents]

    def clip(self, x: np.ndarray) -> np.ndarray:
        """``x`` moved inside the bounds (a new array; ``np.minimum``/``np.maximum``, several times cheaper
        than ``np.clip`` on the small batches searches ask for)."""
        return np.minimum(np.maximum(x, self.lower), self.upper)


class Optimizer(ABC):
    """Base of every optimiser: options, presets, best-so-far bookkeeping and ask/tell checking.

    Subclasses set ``defaults`` (every option with its default) and optionally ``presets``, and implement
    ``_start``, ``_ask`` and ``_tell``.
    """

    name: ClassVar[str] = ""
    defaults: ClassVar[dict[str, Any]] = {}
    presets: ClassVar[dict[str, dict[str, Any]]] = {}

    def __init__(self, preset: str | None = None, **options: Any):
        if preset is not None and preset not in self.presets:
            raise OptionError(f"{self.name}: unknown preset {preset!r}; presets: {sorted(self.presets) or 'none'}")
        unknown = sorted(set(options) - set(self.defaults))
        if unknown:
            raise OptionError(f"{self.name}: unknown option(s) {unknown}; options: {sorted(self.defaults)}")
        self.options: dict[str, Any] = {**self.defaults, **(self.presets.get(preset, {}) if preset else {}), **options}
        self.preset = preset
        self._problem: Problem | None = None
        self.renders_per_frame: int | None = None
        self.best_x: np.ndarray | None = None
        self.best_f = np.inf
        self._pending: np.ndarray | None = None
        self._chain_errors: np.ndarray | None = None

    @property
    def preset_name(self) -> str | None:
        """The preset whose options this optimiser runs with exactly, asked for or not; None when none matches.

        The preset asked for is preferred when several match (hierarchical-greedy's defaults are ``paper``).
        """
        names = ([self.preset] if self.preset else []) + sorted(self.presets)
        return next((n for n in names if self.options == {**self.defaults, **self.presets[n]}), None)

    # --- lifecycle ----------------------------------------------------------------------------------------
    def setup(self, problem: Problem, renders_per_frame: int | None = None) -> None:
        """Bind to a problem and a per-frame render budget (None: unlimited); refuses budgets too small."""
        need = self.min_renders_per_frame(problem)
        if renders_per_frame is not None and renders_per_frame < need:
            raise OptionError(
                f"{self.name} needs a budget of at least {need} renders per frame for this problem of "
                f"{problem.n_dof} DOFs ({self.min_renders_reason(problem)}); got {renders_per_frame}. Raise the "
                "budget or pick another optimiser."
            )
        self._problem, self.renders_per_frame = problem, renders_per_frame

    @property
    def problem(self) -> Problem:
        """The problem given to :meth:`setup`."""
        if self._problem is None:
            raise UsageError(f"{self.name}: call setup(problem, renders_per_frame) first")
        return self._problem

    def min_renders_per_frame(self, problem: Problem) -> int:
        """The fewest renders per frame this optimiser can do anything useful with."""
        return 1

    def min_renders_reason(self, problem: Problem) -> str:
        return "one evaluation"

    def start(self, x0: np.ndarray, f0: float, rng: np.random.Generator) -> None:
        """Begin a frame from ``x0`` (inside the bounds) whose error is ``f0``."""
        x0 = np.asarray(x0, dtype=np.float64)
        if x0.shape != (self.problem.n_dof,):
            raise OptionError(f"{self.name}: x0 must have shape ({self.problem.n_dof},), got {x0.shape}")
        self.best_x, self.best_f = x0.copy(), float(f0)
        self._pending = None
        self.rng = rng
        self._start(x0.copy(), float(f0))

    def ask(self) -> np.ndarray | None:
        """Candidates ``(k, n_dof)`` inside the bounds, or None when there is nothing left to try."""
        if self.best_x is None:
            raise UsageError(f"{self.name}: call start() before ask()")
        X = self._ask()
        if X is None:
            self._pending = None
            return None
        X = np.asarray(X, dtype=np.float64)
        X = self.problem.clip(X[None] if X.ndim == 1 else X)  # a new array, which nobody else holds
        X.flags.writeable = False
        self._pending = X
        return X

    @property
    def pending(self) -> np.ndarray | None:
        """The candidates of the last ask that have not been told yet."""
        return self._pending

    @property
    def wants_chain_errors(self) -> bool:
        """Whether the pending ask would like its errors split by chain (see the module docstring)."""
        return False

    def tell(self, X: np.ndarray, f: np.ndarray, chain_errors: np.ndarray | None = None) -> None:
        """Errors ``f`` of the asked candidates ``X`` (all of them, or a leading part when the frame ended), and
        optionally each one's error by chain ``(k, n_chains + 1)``."""
        if self._pending is None:
            raise UsageError(f"{self.name}: tell() without a pending ask()")
        f = np.asarray(f, dtype=np.float64).reshape(-1)
        if X is not self._pending:  # the asked array itself (the usual case) needs no comparison
            X = np.asarray(X, dtype=np.float64)
            X = X[None] if X.ndim == 1 else X
            k = X.shape[0]
            asked = self._pending[:k]
            if (k > self._pending.shape[0] or X.shape[1:] != self._pending.shape[1:]
                    or not ((X == asked).all()
                            or np.all(np.abs(X - asked) <= _TELL_ATOL + _TELL_RTOL * np.abs(asked)))):
                raise UsageError(f"{self.name}: tell() must get the asked candidates (or a leading part of them) "
                                 "and one error each")
        k = X.shape[0]
        if f.shape != (k,):
            raise UsageError(f"{self.name}: tell() must get the asked candidates (or a leading part of them) and one "
                             "error each")
        if chain_errors is not None:
            chain_errors = np.asarray(chain_errors)
            if chain_errors.shape != (k, len(self.problem.chains) + 1):
                raise UsageError(f"{self.name}: tell()'s chain_errors must have one row per candidate and one column "
                                 f"per chain and one more, ({k}, {len(self.problem.chains) + 1}); got "
                                 f"{chain_errors.shape}")
        self._chain_errors = chain_errors
        if k:
            i = int(f.argmin())
            if f[i] < self.best_f:
                self.best_x, self.best_f = X[i].copy(), float(f[i])
        complete = k == self._pending.shape[0]
        pending, self._pending = self._pending, None
        if complete:
            self._tell(pending, f)

    # --- for subclasses ---------------------------------------------------------------------------------
    @abstractmethod
    def _start(self, x0: np.ndarray, f0: float) -> None: ...

    @abstractmethod
    def _ask(self) -> np.ndarray | None: ...

    @abstractmethod
    def _tell(self, X: np.ndarray, f: np.ndarray) -> None: ...

    def close(self) -> None:
        """Release resources (threads); the optimiser can be started again afterwards."""

    def __repr__(self) -> str:
        shown = {k: v for k, v in self.options.items() if v != self.defaults.get(k)}
        preset = f"preset={self.preset!r}, " if self.preset else ""
        return f"{type(self).__name__}({preset}{', '.join(f'{k}={v!r}' for k, v in shown.items())})"


@dataclass(frozen=True)
class ByChain:
    """A batch ``X (k, n_dof)`` that a :class:`SequentialOptimizer`'s search yields to receive ``(f, E)``: the
    errors ``(k,)`` and the errors by chain ``E (k, n_chains + 1)``, or None where the driver gives none."""

    X: np.ndarray


Search = Generator[np.ndarray | ByChain, Any, None]


class SequentialOptimizer(Optimizer):
    """An optimiser written as a generator: ``yield`` a candidate, receive its error, repeat.

    This keeps a sequential search (such as the paper's greedy descent) readable as plain loops while
    still speaking ask/tell. Yielding one candidate ``(n_dof,)`` returns its error as a float; yielding a
    batch ``(k, n_dof)`` returns their errors ``(k,)``; yielding ``ByChain(X)`` returns ``(f, E)`` (see
    :class:`ByChain`). The generator returning means "nothing left to try this frame".
    """

    _by_chain = False

    def _start(self, x0: np.ndarray, f0: float) -> None:
        self._search_gen = self._search(x0, f0)
        self._take(next(self._search_gen, None))

    def _take(self, yielded: np.ndarray | ByChain | None) -> None:
        self._by_chain = isinstance(yielded, ByChain)
        self._candidate = yielded.X if isinstance(yielded, ByChain) else yielded

    @property
    def wants_chain_errors(self) -> bool:
        return self._pending is not None and self._by_chain

    def _ask(self) -> np.ndarray | None:
        return self._candidate

    def _tell(self, X: np.ndarray, f: np.ndarray) -> None:
        asked = self._candidate
        if asked is None:
            raise UsageError(f"{self.name}: tell() after the search ended")
        if self._by_chain:
            answer: Any = (f, self._chain_errors)
        else:
            answer = f if asked.ndim == 2 else float(f[0])
        try:
            self._take(self._search_gen.send(answer))
        except StopIteration:
            self._take(None)

    @abstractmethod
    def _search(self, x: np.ndarray, fx: float) -> Search:
        """Yield candidates or batches of them (inside the bounds) and receive their errors."""


def check_positive(name: str, options: Mapping[str, Any], keys: Sequence[str]) -> None:
    """Raise OptionError for any of ``keys`` that is not a positive, finite number (a bool is not one)."""
    for key in keys:
        value = options[key]
        if not (is_finite_number(value) and value > 0):
            raise OptionError(f"{name}: option {key!r} must be a positive, finite number, got {value!r}")


def check_whole(name: str, options: Mapping[str, Any], keys: Sequence[str], least: int = 1) -> None:
    """Raise OptionError for any of ``keys`` that is not a whole number of at least ``least``."""
    for key in keys:
        value = options[key]
        if not is_whole(value) or value < least:
            raise OptionError(f"{name}: option {key!r} must be a whole number of at least {least}, got {value!r}")


def check_flags(name: str, options: Mapping[str, Any], keys: Sequence[str]) -> None:
    """Raise OptionError for any of ``keys`` that is not True or False."""
    for key in keys:
        if not is_flag(options[key]):
            raise OptionError(f"{name}: option {key!r} must be true or false, got {options[key]!r}")
