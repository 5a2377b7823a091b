"""Load a trained policy and evaluate it, beside a "wait" baseline, on held-back sequences.

Episode ``k`` of an evaluation builds and resets its env with ``seed + k``; :func:`evaluate` writes nothing
(:func:`silenv.learning.training.train` writes its evaluation to ``evaluation.json``).
"""

from __future__ import annotations

import functools
import json
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import gymnasium as gym
import numpy as np

from silenv.core.checks import mapping, whole
from silenv.core.exceptions import InputError
from silenv.learning.algorithms import ALGORITHMS, algorithm
from silenv.learning.envs import make_env, tracking_env, wait_action
from silenv.tracking.metrics import summarize
from silenv.tracking.tracker import TrackingResult

if TYPE_CHECKING:
    from stable_baselines3.common.base_class import BaseAlgorithm

__all__ = ["load_policy", "read_policy_settings", "policy_model_file", "evaluate", "evaluate_model", "describe_spaces",
           "POLICY_FILES"]

POLICY_FILES = ("policy.json", "model.zip")  # what a policy is loaded from: its settings, the SB3 model


def read_policy_settings(policy_dir: str | Path) -> dict[str, Any]:
    """The ``policy.json`` :func:`train` wrote in ``policy_dir`` (InputError where there is none to read), without
    loading the model."""
    folder = Path(policy_dir)
    path = folder / "policy.json"
    if not folder.is_dir():
        raise InputError(f"{folder} is not a folder; give the folder silenv train wrote (with policy.json, model.zip)")
    if not path.is_file():
        raise InputError(f"{folder} holds no policy (no policy.json); train one with silenv train --out {folder}")
    try:
        settings = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError, OSError) as exc:
        raise InputError(f"cannot read {path}: {exc}") from None
    if not isinstance(settings, dict) or not isinstance(settings.get("env_kwargs"), dict):
        raise InputError(f"{path} is not a policy description written by silenv train (no env_kwargs)")
    algo = settings.get("algo")
    if algo not in ALGORITHMS:
        raise InputError(f"{path}: the policy was saved by an unknown algorithm {algo!r}; silenv loads "
                         f"{', '.join(ALGORITHMS)}")
    return settings


def policy_model_file(policy_dir: str | Path) -> Path:
    """The ``model.zip`` beside a policy's ``policy.json``; InputError where there is none."""
    path = Path(policy_dir) / "model.zip"
    if not path.is_file():
        raise InputError(f"{policy_dir} has policy.json but no model.zip; train again with silenv train --out "
                         f"{policy_dir} --overwrite")
    return path


def load_policy(policy_dir: str | Path) -> tuple[BaseAlgorithm, dict[str, Any]]:
    """The SB3 model saved in ``policy_dir`` by :func:`train`, and its ``policy.json``."""
    folder = Path(policy_dir)
    settings = read_policy_settings(folder)
    algo = settings["algo"]
    _, cls = algorithm(algo)
    model_path = policy_model_file(folder)
    try:
        return cls.load(model_path), settings
    except Exception as exc:  # noqa: BLE001  a damaged zip, or a model of another algorithm than policy.json says
        raise InputError(f"cannot load {model_path} as a {algo} model ({type(exc).__name__}: {exc}); train again "
                         "with silenv train --overwrite") from None


def _always(action: Any, obs: Any, first: bool) -> Any:
    return action


def _episode(env: gym.Env, act: Callable[[Any, bool], Any], seed: int) -> dict[str, Any]:
    """Run one episode with ``act(obs, first_step)``; its return, steps and tracking figures."""
    obs, _ = env.reset(seed=seed)
    total, steps, first, done = 0.0, 0, True, False
    while not done:
        obs, reward, terminated, truncated, _ = env.step(act(obs, first))
        total += float(reward)
        steps, first, done = steps + 1, False, terminated or truncated
    base = tracking_env(env)
    result = TrackingResult(base.scene, base.sequence, list(base.session.records))
    out: dict[str, Any] = {"seed": seed, "return": total, "steps": steps, "frames": len(result.records)}
    if not result.records:
        return out
    figures = summarize(result.scene, result.poses, result.truths, result.ious,
                        truth_scene=result.sequence.world_scene)
    out.update({k: figures[k] for k in ("mean_iou", "tracking_loss_rate", "mean_dof_error_deg",
                                        "mean_translation_error_mm", "mean_joint_error_mm") if k in figures})
    out["renders_per_frame"] = float(result.renders.mean())
    truths = result.truths
    if truths is not None:
        space = result.scene.pose_space
        err = np.abs(space.difference(result.poses, truths)).mean(axis=0)
        err = np.where(space.is_rotation, np.degrees(err), 1000.0 * err)
        out["dof_error"] = dict(zip(space.names, err.tolist(), strict=True))
    return out


def _mean(episodes: list[dict[str, Any]]) -> dict[str, Any]:
    """Each figure averaged over the episodes that have it (an episode that closed no frame has none)."""
    keys = dict.fromkeys(k for e in episodes for k in e if k not in ("seed", "dof_error"))
    out: dict[str, Any] = {k if k.startswith("mean_") else f"mean_{k}":
                           float(np.mean([e[k] for e in episodes if k in e])) for k in keys}
    rows = [e["dof_error"] for e in episodes if "dof_error" in e]
    if rows:
        out["dof_error"] = {n: float(np.mean([r[n] for r in rows])) for n in rows[0]}
    return out


def describe_spaces(holder: Any) -> str:
    """The observation shapes and the actions of an env or a model, in short."""
    obs = holder.observation_space
    shapes = {k: s.shape for k, s in obs.spaces.items()} if isinstance(obs, gym.spaces.Dict) else obs.shape
    return f"observations {shapes} and actions {holder.action_space}"


def evaluate_model(model: Any, settings: Mapping[str, Any], episodes: int, seed: int,
              overrides: Mapping[str, Any]) -> dict[str, Any]:
    kwargs = {**settings["env_kwargs"], **mapping(overrides, "env settings", json_ready=True)}
    levels = kwargs.get("curriculum")
    if levels:  # held-back episodes at the curriculum's last level, the task it trains for
        kwargs = {**{k: v for k, v in kwargs.items() if k not in ("curriculum", "promote_at", "window")},
                  **levels[-1]}
    recurrent = settings["algo"] == "recurrentppo"
    state: Any = None

    def policy(obs: Any, first: bool) -> Any:
        nonlocal state
        if first:
            state = None
        action, state = model.predict(obs, state=state, episode_start=np.array([first]) if recurrent else None,
                                      deterministic=True)
        return int(action) if isinstance(model.action_space, gym.spaces.Discrete) else action

    runs: dict[str, list[dict[str, Any]]] = {"policy": [], "wait": []}
    for k in range(episodes):
        env = make_env(kwargs, seed + k)
        try:
            if env.observation_space != model.observation_space or env.action_space != model.action_space:
                raise InputError(f"the policy was trained on {describe_spaces(model)}; these env settings give "
                                 f"{describe_spaces(env)}: keep cameras, resolution, image, downsample and discrete as "
                                 "trained")
            runs["policy"].append(_episode(env, policy, seed + k))
            runs["wait"].append(_episode(env, functools.partial(_always, wait_action(env.action_space)), seed + k))
        finally:
            env.close()
    return {"algo": settings["algo"], "episodes": episodes, "seeds": [seed + k for k in range(episodes)],
            "env_kwargs": {k: v for k, v in kwargs.items() if k != "seed"},
            "policy": _mean(runs["policy"]), "wait": _mean(runs["wait"]), "per_episode": runs,
            "units": {"dof_error": "deg for rotations, mm for translations", "return": "sum of the env's rewards"}}


def evaluate(policy_dir: str | Path, episodes: int = 5, seed: int = 1000, **env_overrides: Any) -> dict[str, Any]:
    """Run the saved policy (deterministic actions) and the "wait" baseline on ``episodes`` sequences.

    Episode ``k`` is an env built from the saved env kwargs, updated with ``env_overrides`` (e.g.
    ``sequence="flexion"``, ``renders_per_frame=50``; not the observation's or action's shape), with the
    run setting ``seed + k`` and first reset with it: for the random sequence another trajectory than
    training's when ``seed`` is at least the training seed + the number of workers. Returns the
    figures averaged over the episodes, under ``policy`` and ``wait`` (return, steps, frames, IoU,
    tracking loss, per-DOF and joint error against the truth, renders per frame), and each episode's.
    Writes nothing: :func:`train` writes its evaluation to ``evaluation.json``.
    """
    episodes = whole(episodes, "episodes", 1)
    seed = whole(seed, "seed", 0)
    model, settings = load_policy(policy_dir)
    return evaluate_model(model, settings, episodes, seed, env_overrides)
