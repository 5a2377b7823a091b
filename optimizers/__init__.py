"""Optimisers for silhouette tracking, made by name: ``optimizers.make("hierarchical-greedy")``.

Each works on a :class:`~optimizers.base.Problem` (bounds, steps, hierarchy) through ask/tell and knows
nothing of hands or bodies; see :mod:`optimizers.base` for the protocol.
"""

from optimizers import cmaes, greedy, nelder_mead, pso, random_search  # noqa: F401  (register them)
from optimizers.base import Optimizer, OptionError, Problem, SequentialOptimizer
from optimizers.registry import available, describe, make, register

from . import annealed_pf, hybrid  # noqa: F401  (issue 18's search families; relative, for silenv.optimizers)

__all__ = ["Optimizer", "OptionError", "Problem", "SequentialOptimizer", "available", "describe", "make",
           "register"]
