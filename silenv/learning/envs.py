"""The envs a training runs in: their settings as saved with a policy, one env, and vector envs of workers.

Env worker ``k`` is built with the run setting ``seed + k`` and first reset with the same seed; several
workers run in spawned processes that each build their own renderer.
"""

from __future__ import annotations

import functools
import inspect
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

import gymnasium as gym
import numpy as np

from silenv.core.checks import mapping
from silenv.core.exceptions import OptionError
from silenv.core.workers import become_worker
from silenv.learning.algorithms import Algorithm
from silenv.learning.wrappers import make_training_env

if TYPE_CHECKING:
    from stable_baselines3.common.vec_env import VecEnv

    from silenv.learning.env import SilhouetteTrackingEnv

__all__ = ["training_env_kwargs", "make_env", "tracking_env", "vec_env", "wait_action"]


def training_env_kwargs(name: str, algo: Algorithm, env_kwargs: Mapping[str, Any] | None) -> dict[str, Any]:
    """The env kwargs as saved with the policy: every argument of make_training_env written out (its defaults
    too, so that the saved policy rebuilds its env if those change) and discrete actions where needed."""

    kwargs = mapping(env_kwargs, "env_kwargs", json_ready=True)
    if "seed" in kwargs:
        raise OptionError("give the seed to train (seed=, --seed), not among the env settings: env worker k is made "
                          "with seed + k")
    if algo.actions == "discrete":
        if kwargs.get("discrete") is False:
            raise OptionError(f"{name} needs discrete actions; leave discrete out of the env settings, or choose a "
                              "continuous algorithm (ppo, a2c, sac, td3)")
        kwargs["discrete"] = True
    elif algo.actions == "continuous" and kwargs.get("discrete"):
        raise OptionError(f"{name} needs continuous actions; leave discrete out of the env settings, or use dqn, ppo "
                          "or a2c for discrete ones")
    bound = inspect.signature(make_training_env).bind_partial(**kwargs)
    bound.apply_defaults()
    settings = bound.arguments.pop("settings", {})
    return {**bound.arguments, **settings}


def make_env(env_kwargs: Mapping[str, Any], seed: int, monitor_file: str | None = None,
             worker: bool = False) -> gym.Env:
    """One training env; module-level so that SubprocVecEnv workers (spawned) can unpickle it and build there.
    In a ``worker`` the process first becomes one (:func:`silenv.core.workers.become_worker`: it leaves a
    terminal's Ctrl-C to the trainer, and ends with it)."""
    if worker:
        become_worker()
    env = make_training_env(**{**env_kwargs, "seed": seed})
    if monitor_file is None:
        return env
    from stable_baselines3.common.monitor import Monitor

    return Monitor(env, monitor_file)


def tracking_env(env: gym.Env) -> SilhouetteTrackingEnv:
    """The tracking env under the training wrappers (its settings, its session's frame records)."""
    return cast("SilhouetteTrackingEnv", env.unwrapped)


def vec_env(env_kwargs: Mapping[str, Any], seed: int, n_envs: int, monitor_dir: Path) -> VecEnv:
    """``n_envs`` monitored envs: in this process for one, else in spawned workers that each build their renderer."""
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    factories: list[Callable[[], gym.Env]] = [
        functools.partial(make_env, dict(env_kwargs), seed + k, str(monitor_dir / str(k)), n_envs > 1)
        for k in range(n_envs)]
    vec = DummyVecEnv(factories) if n_envs == 1 else SubprocVecEnv(factories, start_method="spawn")
    vec.seed(seed)  # the first reset of worker k: seed + k
    return vec


def wait_action(space: gym.Space) -> Any:
    """The action that moves nothing and waits for the next frame (the baseline's every action)."""
    if isinstance(space, gym.spaces.Discrete):
        return int(space.start) + int(space.n) - 1  # the last action: wait
    if not isinstance(space, gym.spaces.Box):
        raise OptionError(f"silenv's training envs have Box or Discrete actions, this one {space}")
    action = np.zeros(space.shape, dtype=np.float32)
    action[-1] = 1.0  # the last entry > 0: commit, i.e. wait for the next frame
    return action


# --- the folder -------------------------------------------------------------------------------------------
