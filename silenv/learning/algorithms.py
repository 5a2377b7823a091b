"""The reinforcement-learning algorithms silenv trains: stable-baselines3's, and sb3-contrib's when installed.

All use ``MultiInputPolicy`` (``MultiInputLstmPolicy`` for recurrentppo) on
:class:`~silenv.learning.features.SilhouetteExtractor`. ``dqn`` needs discrete actions; ``sac``, ``td3`` and
``tqc`` continuous ones; the off-policy algorithms (:data:`REPLAY_BUFFER`) keep every observation.
"""

from __future__ import annotations

import importlib
import importlib.util
from dataclasses import dataclass
from typing import TYPE_CHECKING

import gymnasium as gym

from silenv.core.exceptions import OptionError
from silenv.core.version import __version__

if TYPE_CHECKING:  # torch and SB3 load on first use
    from stable_baselines3.common.base_class import BaseAlgorithm

__all__ = ["Algorithm", "ALGORITHMS", "REPLAY_BUFFER", "algorithm", "versions"]


@dataclass(frozen=True)
class Algorithm:
    """A stable-baselines3 (or sb3-contrib) algorithm as silenv trains it."""

    package: str  # the module the class is imported from
    cls: str
    policy: str
    actions: str  # "continuous", "discrete" or "any": the action spaces the class accepts


REPLAY_BUFFER = ("sac", "td3", "dqn", "tqc")  # the off-policy algorithms: they keep every observation
ALGORITHMS: dict[str, Algorithm] = {
    "ppo": Algorithm("stable_baselines3", "PPO", "MultiInputPolicy", "any"),
    "a2c": Algorithm("stable_baselines3", "A2C", "MultiInputPolicy", "any"),
    "sac": Algorithm("stable_baselines3", "SAC", "MultiInputPolicy", "continuous"),
    "td3": Algorithm("stable_baselines3", "TD3", "MultiInputPolicy", "continuous"),
    "dqn": Algorithm("stable_baselines3", "DQN", "MultiInputPolicy", "discrete"),
    "recurrentppo": Algorithm("sb3_contrib", "RecurrentPPO", "MultiInputLstmPolicy", "any"),
    "tqc": Algorithm("sb3_contrib", "TQC", "MultiInputPolicy", "continuous"),
}


def algorithm(name: str) -> tuple[Algorithm, type[BaseAlgorithm]]:
    """The algorithm's description and SB3 class; OptionError for an unknown name or a missing sb3-contrib."""
    if not isinstance(name, str) or name not in ALGORITHMS:
        raise OptionError(f"unknown algorithm {name!r}; choose from {', '.join(ALGORITHMS)}")
    algo = ALGORITHMS[name]
    if importlib.util.find_spec(algo.package) is None:
        raise OptionError(f"algorithm {name!r} comes with sb3-contrib, which is not installed: pip install sb3-contrib")
    return algo, getattr(importlib.import_module(algo.package), algo.cls)


def versions(spec: Algorithm) -> dict[str, str]:
    """The versions of silenv and of the libraries that train ``spec``, for policy.json."""
    import stable_baselines3
    import torch


    out = {"silenv": __version__, "stable_baselines3": stable_baselines3.__version__, "torch": torch.__version__,
           "gymnasium": gym.__version__}
    if spec.package != "stable_baselines3":
        out[spec.package] = importlib.import_module(spec.package).__version__
    return out
