"""Optimisers for silhouette tracking, made by name: ``silenv.optimizers.make("hierarchical-greedy")``.

Each works on a :class:`~silenv.optimizers.base.Problem` (bounds, steps, hierarchy) through ask/tell and
knows nothing of hands or bodies; see :mod:`silenv.optimizers.base` for the protocol. The source lives in
the repository's top-level ``optimizers/`` folder and is installed as ``silenv.optimizers``.
"""

from silenv.optimizers import (  # noqa: F401  (register them)
    annealed_pf,
    cmaes,
    greedy,
    hybrid,
    nelder_mead,
    pso,
    random_search,
)
from silenv.optimizers.base import ByChain, Optimizer, OptionError, Problem, SequentialOptimizer
from silenv.optimizers.registry import available, describe, make, register

__all__ = ["ByChain", "Optimizer", "OptionError", "Problem", "SequentialOptimizer", "available", "describe", "make",
           "register"]
