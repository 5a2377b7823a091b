"""Behaviour cloning of the true correction before reinforcement learning: the warm start of ``silenv train``.

On synthetic input the engine knows the true pose of every frame, so the best action is known too: the
correction that brings the pose to the truth, in search steps, clipped to the action range, and the commit
switch on once no DOF is more than half a step off (:func:`expert_action`). :func:`clone_expert` trains an
SB3 actor-critic policy (PPO, A2C) to output that action from the observation, by DAgger (Ross et al.
2011): round ``r`` plays ``pairs / rounds`` env steps, each following the expert with probability
``0.5 ** r`` (the last of several rounds: never) and the policy otherwise, records the expert's action for every
observation seen, and fits the policy's mean action to all records so far (mean squared error, Adam). Later
rounds so learn the states the policy itself reaches, which a plain copy of the expert's states would never
show it; the last round, on the policy's own states alone, lifted the held-out IoU from 0.82 to 0.86 (README).

The policy needs no truth once trained: the expert is a teacher of training only. An env without ground
truth (real input) is refused.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import gymnasium as gym
import numpy as np
from tqdm.auto import tqdm

from silenv.core.checks import whole
from silenv.core.exceptions import InputError, OptionError
from silenv.core.limits import check_memory
from silenv.learning.envs import tracking_env

if TYPE_CHECKING:
    from stable_baselines3.common.base_class import BaseAlgorithm

__all__ = ["CloningResult", "clone_expert", "expert_action", "check_rounds", "CLONE_ROUNDS", "CLONEABLE",
           "COMMIT_WITHIN"]

CLONE_ROUNDS = 5  # DAgger rounds by default
CLONEABLE = ("ppo", "a2c")  # the algorithms that clone: actor-critic policies
COMMIT_WITHIN = 0.5  # the expert commits once every DOF is within this many search steps of the truth
_BATCH = 128
_LEARNING_RATE = 1e-3


@dataclass
class CloningResult:
    """What :func:`clone_expert` did: the mean squared error of each round's last epoch, pairs and seconds."""

    pairs: int
    rounds: int
    epochs: int
    losses: list[float]
    seconds: float

    def as_dict(self) -> dict[str, Any]:
        """The figures as ``policy.json`` records them under ``cloning``, with what the expert was."""
        return {"pairs": self.pairs, "rounds": self.rounds, "epochs": self.epochs, "losses": self.losses,
                "seconds": self.seconds, "expert": f"the true correction, committing within {COMMIT_WITHIN} steps",
                "schedule": "round r follows the expert with probability 0.5**r, the last of several rounds never"}


def check_rounds(pairs: int, rounds: int) -> None:
    """OptionError unless every DAgger round gets at least one pair."""
    if pairs < rounds:
        raise OptionError(f"clone_pairs ({pairs}) must be at least clone_rounds ({rounds}), a pair per round at "
                          "least: clone more pairs, or in fewer rounds")


def expert_action(env: gym.Env, info: Mapping[str, Any]) -> np.ndarray:
    """The action of :class:`~silenv.learning.wrappers.StepActions` that moves the pose in ``info`` towards
    ``info["true_pose"]``: each DOF's correction in search steps over ``max_steps``, clipped to [-1, 1], and
    the commit switch (the last entry) at 1 when every DOF is within :data:`COMMIT_WITHIN` steps, else -1."""
    if "true_pose" not in info:
        raise InputError("behaviour cloning needs the true pose of every frame: train on a synthetic sequence "
                         "(random, a scripted motion or a recording), not on real input")
    space = tracking_env(env).scene.pose_space
    correction = space.difference(info["true_pose"], info["pose"]) / space.steps
    action = np.clip(correction / float(env.get_wrapper_attr("max_steps")), -1.0, 1.0)
    return np.append(action, 1.0 if np.abs(correction).max() < COMMIT_WITHIN else -1.0).astype(np.float32)


def clone_expert(model: BaseAlgorithm, env: gym.Env, pairs: int, rounds: int = CLONE_ROUNDS, epochs: int = 3,
                 seed: int = 0, progress: bool = True) -> CloningResult:
    """Fit ``model``'s policy to :func:`expert_action` by DAgger over ``pairs`` env steps of ``env`` (see the module).

    ``env`` is a single training env with continuous actions (:func:`~silenv.learning.wrappers.make_training_env`);
    its episodes are reset with seeds drawn from ``seed``. The policy is trained in place.
    """
    import torch
    from stable_baselines3.common.policies import ActorCriticPolicy

    pairs, rounds, epochs = whole(pairs, "clone_pairs", 1), whole(rounds, "clone_rounds", 1), whole(epochs, "epochs", 1)
    check_rounds(pairs, rounds)
    policy = model.policy
    if not isinstance(policy, ActorCriticPolicy) or not isinstance(env.action_space, gym.spaces.Box):
        raise OptionError(f"behaviour cloning trains the actor-critic policies of {' and '.join(CLONEABLE)} with "
                          f"continuous actions; {type(model).__name__} with {env.action_space} cannot clone")
    spaces = env.observation_space.spaces if isinstance(env.observation_space, gym.spaces.Dict) else {}
    per_pair = sum(int(np.prod(s.shape or ())) * np.dtype(s.dtype).itemsize for s in spaces.values())
    check_memory(f"{pairs:,} cloned observations", 2.0 * pairs * per_pair, "clone fewer pairs (clone_pairs)")
    rng = np.random.default_rng(seed)
    optimizer = torch.optim.Adam(policy.parameters(), lr=_LEARNING_RATE)
    records: dict[str, list[np.ndarray]] = {k: [] for k in spaces}
    actions: list[np.ndarray] = []
    losses: list[float] = []
    start = time.perf_counter()
    bar = tqdm(total=pairs, desc="cloning the true correction", unit="pair", disable=not progress)
    obs, info = env.reset(seed=int(rng.integers(2**31)))
    for r in range(rounds):
        follow_expert = 0.5 ** r if r < rounds - 1 or rounds == 1 else 0.0
        for _ in range(pairs * (r + 1) // rounds - pairs * r // rounds):
            expert = expert_action(env, info)
            for k in records:
                records[k].append(np.array(obs[k]))
            actions.append(expert)
            action = expert if rng.random() < follow_expert else model.predict(obs, deterministic=True)[0]
            obs, _, terminated, truncated, info = env.step(action)
            if terminated or truncated:
                obs, info = env.reset(seed=int(rng.integers(2**31)))
            bar.update(1)
        losses.append(_fit(policy, records, actions, epochs, optimizer, rng))
        bar.set_postfix(loss=f"{losses[-1]:.4f}")
    bar.close()
    return CloningResult(pairs, rounds, epochs, losses, time.perf_counter() - start)


def _fit(policy: Any, records: dict[str, list[np.ndarray]], actions: list[np.ndarray], epochs: int, optimizer: Any,
         rng: np.random.Generator) -> float:
    """``epochs`` passes of minibatch MSE between the policy's mean action and the expert's; the last pass's mean."""
    import torch

    observed = {k: np.stack(v) for k, v in records.items()}
    target = torch.from_numpy(np.stack(actions))
    n = len(actions)
    policy.set_training_mode(True)
    mean_loss = float("nan")
    for _ in range(epochs):
        order = rng.permutation(n)
        total = 0.0
        for i in range(0, n, _BATCH):
            rows = order[i: i + _BATCH]
            obs, _ = policy.obs_to_tensor({k: v[rows] for k, v in observed.items()})
            loss = torch.nn.functional.mse_loss(policy.get_distribution(obs).distribution.mean, target[rows])
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            total += float(loss.detach()) * len(rows)
        mean_loss = total / n
    policy.set_training_mode(False)
    return mean_loss
