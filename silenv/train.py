"""Train stable-baselines3 agents in the tracking env, save them, and evaluate them on held-back sequences.

:func:`train` writes a folder (refused if it already holds a training, unless ``overwrite``):

- ``model.zip``: the SB3 model; ``policy.json``: what rebuilds it and its env (algorithm, the kwargs of
  :func:`silenv.wrappers.make_training_env`, seed, steps, versions, the env's run settings, timings).
  ``policy.json`` is written after the model: a folder without it holds no usable policy.
- ``monitor/<k>.monitor.csv``: SB3's ``Monitor`` log of env worker ``k`` (return, length, time per episode);
  ``learning_curve.csv`` and ``learning_curve.png``: all workers' episodes in the order they ended.
- ``tb/``: TensorBoard logs, when tensorboard is installed.
- ``evaluation.json``: :func:`evaluate`'s figures for the trained policy and for the "wait" baseline.

Seeds: env worker ``k`` is built with the run setting ``seed + k`` and first reset with the same seed. The
``random`` sequence draws its trajectory from the run setting when the env is built (a reset re-draws only
the segmentation noise), so a worker trains on one trajectory. The evaluation at the end of a training
builds and resets episode ``k`` with ``seed + 1000 + k``: other trajectories than any worker's (for fewer
than 1000 workers).

The algorithms are SB3's (``ppo``, ``a2c``, ``sac``, ``td3``, ``dqn``) and, when sb3-contrib is installed,
``recurrentppo`` and ``tqc``, all with ``MultiInputPolicy`` (``MultiInputLstmPolicy`` for recurrentppo) on
:class:`~silenv.features.SilhouetteExtractor`. ``dqn`` needs the discrete actions and the env is made with
them; ``sac``, ``td3`` and ``tqc`` need the continuous ones. On-policy algorithms collect whole rollouts
(``n_steps`` x envs), so they may train for more steps than asked: ``policy.json`` records both.
"""

from __future__ import annotations

import argparse
import functools
import importlib
import importlib.util
import inspect
import json
import math
import os
import shutil
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

import gymnasium as gym
import numpy as np

from silenv.exceptions import InputError, OptionError, OutputError
from silenv.limits import check_memory
from silenv.output import atomic_path, prepare_run_folder, write_text_atomic
from silenv.threads import share_cores

if TYPE_CHECKING:  # torch and SB3 load on first use: the command line builds its parser without them
    from stable_baselines3.common.base_class import BaseAlgorithm
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.vec_env import VecEnv

    from silenv.env import SilhouetteTrackingEnv

__all__ = ["ALGORITHMS", "TRAIN_FILES", "TrainResult", "train", "evaluate", "load_policy", "add_train_parser"]


@dataclass(frozen=True)
class _Algorithm:
    package: str  # the module the class is imported from
    cls: str
    policy: str
    actions: str  # "continuous", "discrete" or "any": the action spaces the class accepts


_REPLAY_BUFFER = ("sac", "td3", "dqn", "tqc")  # the off-policy algorithms: they keep every observation
ALGORITHMS: dict[str, _Algorithm] = {
    "ppo": _Algorithm("stable_baselines3", "PPO", "MultiInputPolicy", "any"),
    "a2c": _Algorithm("stable_baselines3", "A2C", "MultiInputPolicy", "any"),
    "sac": _Algorithm("stable_baselines3", "SAC", "MultiInputPolicy", "continuous"),
    "td3": _Algorithm("stable_baselines3", "TD3", "MultiInputPolicy", "continuous"),
    "dqn": _Algorithm("stable_baselines3", "DQN", "MultiInputPolicy", "discrete"),
    "recurrentppo": _Algorithm("sb3_contrib", "RecurrentPPO", "MultiInputLstmPolicy", "any"),
    "tqc": _Algorithm("sb3_contrib", "TQC", "MultiInputPolicy", "continuous"),
}
# what a training writes into its folder (overwrite removes exactly these first)
TRAIN_FILES = ("model.zip", "policy.json", "evaluation.json", "learning_curve.csv", "learning_curve.png")
_TRAIN_FOLDERS = ("monitor", "tb")
_KEPT_UNTIL_REPLACED = ("model.zip", "policy.json")
_EVAL_SEED_OFFSET = 1000
_CURVE_WINDOW = 10  # episodes in the learning curve's moving mean
_FLAG = "--out"


@dataclass
class TrainResult:
    """What :func:`train` wrote and measured."""

    out: Path
    model: BaseAlgorithm  # the trained model, as saved in model.zip
    files: dict[str, Path]  # name -> path of every file written (tb: the TensorBoard folder, when written)
    settings: dict[str, Any]  # the content of policy.json
    evaluation: dict[str, Any] | None  # the content of evaluation.json (None when eval_episodes is 0)

    @property
    def steps_per_second(self) -> float:
        return float(self.settings["steps_per_second"])


# --- the algorithm, the env -------------------------------------------------------------------------------
def _algorithm(name: str) -> tuple[_Algorithm, type[BaseAlgorithm]]:
    """The algorithm's description and SB3 class; OptionError for an unknown name or a missing sb3-contrib."""
    if not isinstance(name, str) or name not in ALGORITHMS:
        raise OptionError(f"unknown algorithm {name!r}; choose from {', '.join(ALGORITHMS)}")
    algo = ALGORITHMS[name]
    if importlib.util.find_spec(algo.package) is None:
        raise OptionError(f"algorithm {name!r} comes with sb3-contrib, which is not installed: pip install sb3-contrib")
    return algo, getattr(importlib.import_module(algo.package), algo.cls)


def _check_json(value: Any, what: str) -> dict[str, Any]:
    if value is None:
        return {}
    if not isinstance(value, Mapping) or not all(isinstance(k, str) for k in value):
        raise OptionError(f"{what} must be a mapping with names as keys (a JSON object), got {value!r:.80}")
    try:
        json.dumps(dict(value))
    except (TypeError, ValueError) as exc:
        raise OptionError(f"{what} must be JSON-serialisable, to be saved with the policy: {exc}") from None
    return dict(value)


def _env_kwargs(name: str, algo: _Algorithm, env_kwargs: Mapping[str, Any] | None) -> dict[str, Any]:
    """The env kwargs as saved with the policy: every argument of make_training_env written out (its defaults
    too, so that the saved policy rebuilds its env if those change) and discrete actions where needed."""
    from silenv.wrappers import make_training_env

    kwargs = _check_json(env_kwargs, "env_kwargs")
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


def _make_env(env_kwargs: Mapping[str, Any], seed: int, monitor_file: str | None = None) -> gym.Env:
    """One training env; module-level so that SubprocVecEnv workers (spawned) can unpickle it and build there."""
    from silenv.wrappers import make_training_env

    env = make_training_env(**{**env_kwargs, "seed": seed})
    if monitor_file is None:
        return env
    from stable_baselines3.common.monitor import Monitor

    return Monitor(env, monitor_file)


def _tracking_env(env: gym.Env) -> SilhouetteTrackingEnv:
    """The tracking env under the training wrappers (its settings, its session's frame records)."""
    return cast("SilhouetteTrackingEnv", env.unwrapped)


def _vec_env(env_kwargs: Mapping[str, Any], seed: int, n_envs: int, monitor_dir: Path) -> VecEnv:
    """``n_envs`` monitored envs: in this process for one, else in spawned workers that each build their renderer."""
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    factories: list[Callable[[], gym.Env]] = [
        functools.partial(_make_env, dict(env_kwargs), seed + k, str(monitor_dir / str(k))) for k in range(n_envs)]
    vec = DummyVecEnv(factories) if n_envs == 1 else SubprocVecEnv(factories, start_method="spawn")
    vec.seed(seed)  # the first reset of worker k: seed + k
    return vec


def _wait_action(space: gym.Space) -> Any:
    """The action that moves nothing and waits for the next frame (the baseline's every action)."""
    if isinstance(space, gym.spaces.Discrete):
        return int(space.start) + int(space.n) - 1  # the last action: wait
    if not isinstance(space, gym.spaces.Box):
        raise OptionError(f"silenv's training envs have Box or Discrete actions, this one {space}")
    action = np.zeros(space.shape, dtype=np.float32)
    action[-1] = 1.0  # the last entry > 0: commit, i.e. wait for the next frame
    return action


# --- the folder -------------------------------------------------------------------------------------------
def _prepare_folder(out: str | Path, overwrite: bool) -> Path:
    """``out``, created or (with ``overwrite``) emptied of a previous training's files; refused if it holds one.

    The previous policy itself (``model.zip``, ``policy.json``) stays until the new one is written over it, so
    a training that fails or is stopped leaves the old policy usable."""
    if not str(out).strip():  # before Path(), which makes "" the current folder
        raise OutputError(f"{_FLAG} is empty; give a folder")
    path = Path(out)
    present: list[str] = []
    if path.is_dir() and os.access(path, os.R_OK | os.X_OK):
        present = sorted(p.name for p in path.iterdir()
                         if p.name in TRAIN_FILES or p.name in _TRAIN_FOLDERS or ".tmp-" in p.name)
    if present and not overwrite:
        what = "a policy" if {"policy.json", "model.zip"} & set(present) else "a training's files"
        raise OutputError(f"{_FLAG} {path} already holds {what} ({', '.join(present)}); give another folder, or "
                          "overwrite (--overwrite) to replace it")
    prepare_run_folder(path, overwrite=overwrite, flag=_FLAG)  # a file, no permission, a tracking run in it
    for name in present:
        if name in _KEPT_UNTIL_REPLACED:
            continue
        if (path / name).is_dir():
            shutil.rmtree(path / name)
        else:
            (path / name).unlink()
    return path


def _dumps(value: Any) -> str:
    """JSON for people: classes in algo_kwargs (activation_fn=nn.Tanh) by their import name, NaN as null."""
    def default(obj: Any) -> Any:
        if isinstance(obj, type):
            return f"{obj.__module__}.{obj.__qualname__}"
        if isinstance(obj, np.generic | np.ndarray):
            return obj.tolist()
        return repr(obj)

    def clean(obj: Any) -> Any:
        if isinstance(obj, float) and not math.isfinite(obj):
            return None
        if isinstance(obj, dict):
            return {k: clean(v) for k, v in obj.items()}
        if isinstance(obj, list | tuple):
            return [clean(v) for v in obj]
        return obj

    return json.dumps(clean(value), indent=2, default=default) + "\n"


# --- the learning curve -----------------------------------------------------------------------------------
def _learning_curve(monitor_dir: Path, csv_path: Path, png_path: Path, title: str) -> int:
    """Write the curve of every worker's episodes (in the order they ended) as CSV and PNG; returns the episodes.

    ``timesteps`` is the sum of the lengths of the episodes ended so far, all workers together: the steps
    of episodes still running when training stopped are not counted.
    """
    import pandas as pd
    from matplotlib.figure import Figure
    from stable_baselines3.common.monitor import load_results

    episodes = load_results(str(monitor_dir))
    table = pd.DataFrame({
        "timesteps": episodes["l"].cumsum().astype(int),
        "episode_return": episodes["r"].astype(float),
        "episode_return_mean": episodes["r"].rolling(_CURVE_WINDOW, min_periods=1).mean(),
        "episode_length": episodes["l"].astype(int),
    })
    with atomic_path(csv_path) as temp:
        table.to_csv(temp, index=False)
    fig = Figure(figsize=(7, 5), layout="constrained")
    top, bottom = fig.subplots(2, 1, sharex=True)
    if len(table):
        top.plot(table["timesteps"], table["episode_return"], ".", alpha=0.3, color="tab:blue", label="episode")
        top.plot(table["timesteps"], table["episode_return_mean"], color="tab:blue",
                 label=f"mean of the last {_CURVE_WINDOW}")
        top.legend(loc="best")
        bottom.plot(table["timesteps"], table["episode_length"], ".", color="tab:gray")
    else:
        top.text(0.5, 0.5, "no episode ended during training", ha="center", va="center", transform=top.transAxes)
    top.set(ylabel="episode return", title=title)
    bottom.set(xlabel="timesteps (episodes ended)", ylabel="episode length (steps)")
    with atomic_path(png_path) as temp:
        fig.savefig(temp, dpi=100)
    return len(table)


def _progress_bar(total: int, desc: str) -> BaseCallback:
    """A tqdm bar over the training steps, as an SB3 callback (SB3's own bar needs rich as well)."""
    from stable_baselines3.common.callbacks import BaseCallback
    from tqdm.auto import tqdm

    class Bar(BaseCallback):
        def _on_training_start(self) -> None:
            self.bar = tqdm(total=total, desc=desc, unit="step")

        def _on_step(self) -> bool:
            self.bar.update(self.training_env.num_envs)
            return True

        def _on_training_end(self) -> None:
            self.bar.close()

    return Bar()


# --- train ------------------------------------------------------------------------------------------------
def _whole(value: Any, name: str, least: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < least:
        raise OptionError(f"{name} must be a whole number of at least {least}, got {value!r}")
    return int(value)


def train(out: str | Path, algo: str = "ppo", steps: int = 20000, env_kwargs: Mapping[str, Any] | None = None,
          seed: int = 0, n_envs: int = 1, progress: bool = True, eval_episodes: int = 3,
          algo_kwargs: Mapping[str, Any] | None = None, overwrite: bool = False) -> TrainResult:
    """Train ``algo`` for ``steps`` env steps in :func:`~silenv.wrappers.make_training_env` ``(**env_kwargs)``.

    ``algo_kwargs`` go to the SB3 class (``n_steps``, ``learning_rate``, ``policy_kwargs``, ...; the
    extractor is :class:`~silenv.features.SilhouetteExtractor` unless ``policy_kwargs`` names another).
    Off-policy algorithms get a replay buffer of ``steps`` transitions unless ``buffer_size`` is given
    (SB3's default of a million image observations would not fit in memory). Checks every setting and the
    folder before any training; see the module's docstring for the files and the seeds.
    """
    spec, cls = _algorithm(algo)
    steps = _whole(steps, "steps", 1)
    n_envs = _whole(n_envs, "n_envs", 1)
    seed = _whole(seed, "seed", 0)
    if seed + n_envs > 2**32 - 1:
        raise OptionError(f"seed must be below 2**32 - n_envs (SB3's and numpy's limit), got {seed}")
    eval_episodes = _whole(eval_episodes, "eval_episodes", 0)
    kwargs = _env_kwargs(algo, spec, env_kwargs)
    if algo_kwargs is not None and (not isinstance(algo_kwargs, Mapping) or not all(isinstance(k, str)
                                                                                    for k in algo_kwargs)):
        raise OptionError(f"algo_kwargs must be a mapping with names as keys, got {algo_kwargs!r:.80}")
    options = dict(algo_kwargs or {})
    for reserved in ("env", "policy", "seed", "tensorboard_log"):
        if reserved in options:
            raise OptionError(f"algo_kwargs: {reserved!r} is set by silenv train, leave it out")
    probe = _make_env(kwargs, seed)  # the settings checked here, not in a worker
    run_settings = _tracking_env(probe).config.to_dict()
    if algo in _REPLAY_BUFFER:
        buffer = int(options.get("buffer_size", steps))
        spaces = cast("gym.spaces.Dict", probe.observation_space).spaces.values()
        per_step = sum(int(np.prod(space.shape or ())) * np.dtype(space.dtype).itemsize for space in spaces)
        check_memory(f"a replay buffer of {buffer:,} transitions", 2.0 * buffer * per_step,
                     "train fewer --steps, or give a smaller buffer_size in --options")
    from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm  # torch loads here, after the checks

    from silenv.features import SilhouetteExtractor

    options["policy_kwargs"] = {"features_extractor_class": SilhouetteExtractor, **options.get("policy_kwargs", {})}
    if issubclass(cls, OffPolicyAlgorithm):
        options.setdefault("buffer_size", steps)
    _check_options(cls, spec, probe, seed, options, algo_kwargs)  # closes the probe
    folder = _prepare_folder(out, overwrite)  # only now: a refused setting leaves no folder behind
    tb = importlib.util.find_spec("tensorboard") is not None
    monitor_dir = folder / "monitor"
    monitor_dir.mkdir()
    # the cores shared out: each env worker's renderer and the learner's PyTorch get their share, so that
    # envs x threads never exceeds the cores (stepping and learning alternate, each on its share)
    threads = share_cores(n_envs, kwargs.get("threads"), "envs (--envs)")
    vec = _vec_env({**kwargs, "threads": threads}, seed, n_envs, monitor_dir)
    renderer_threads = [int(r.threads) for r in vec.get_attr("renderer")]  # as each worker built it
    import torch

    torch_threads = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:  # the options were checked by _check_options
        model = cls(spec.policy, vec, seed=seed, verbose=0, tensorboard_log=str(folder / "tb") if tb else None,
                    **options)
        callback = _progress_bar(steps, f"{algo} {kwargs['scene']}") if progress else None
        start = time.perf_counter()
        model.learn(total_timesteps=steps, callback=callback, tb_log_name=algo)
        seconds = time.perf_counter() - start
    finally:
        torch.set_num_threads(torch_threads)
        vec.close()  # the monitor files are complete from here

    files = {"model": folder / "model.zip", "policy": folder / "policy.json", "monitor": monitor_dir,
             "learning_curve_csv": folder / "learning_curve.csv", "learning_curve_png": folder / "learning_curve.png"}
    with atomic_path(files["model"]) as temp:
        model.save(temp)
    episodes = _learning_curve(monitor_dir, files["learning_curve_csv"], files["learning_curve_png"],
                               f"{algo}, {kwargs['scene']}, {steps} steps")
    if tb and (folder / "tb").is_dir():
        files["tb"] = folder / "tb"
    settings = {
        "algo": algo, "env_kwargs": {**kwargs, "seed": seed}, "seed": seed, "steps": steps,
        "timesteps": int(model.num_timesteps),
        "n_envs": n_envs, "threads": {"renderer_per_env": renderer_threads, "torch": threads},
        "algo_kwargs": dict(algo_kwargs or {}), "episodes": episodes,
        "training_seconds": seconds, "steps_per_second": model.num_timesteps / seconds,
        "versions": _versions(spec), "run_settings": run_settings,
    }
    write_text_atomic(files["policy"], _dumps(settings))
    evaluation = None
    if eval_episodes:
        evaluation = _evaluate(model, settings, eval_episodes, seed + _EVAL_SEED_OFFSET, {})
        files["evaluation"] = folder / "evaluation.json"
        write_text_atomic(files["evaluation"], _dumps(evaluation))
    return TrainResult(folder, model, files, settings, evaluation)


def _check_options(cls: type, spec: _Algorithm, probe: gym.Env, seed: int, options: Mapping[str, Any],
                   algo_kwargs: Mapping[str, Any] | None) -> None:
    """Refuse options the algorithm does not take, by making a throwaway model on ``probe`` (a small buffer)."""
    from stable_baselines3.common.vec_env import DummyVecEnv

    trial = dict(options)
    if "buffer_size" in trial and isinstance(trial["buffer_size"], int):
        trial["buffer_size"] = min(trial["buffer_size"], 256)
    vec = DummyVecEnv([lambda: probe])
    try:
        cls(spec.policy, vec, seed=seed, verbose=0, **trial)
    except (TypeError, ValueError, AssertionError) as exc:  # SB3 checks some options with assert
        if not algo_kwargs:
            raise
        raise OptionError(f"algo_kwargs {sorted(algo_kwargs)} not accepted by {cls.__name__}: {exc}") from None
    finally:
        vec.close()


def _versions(spec: _Algorithm) -> dict[str, str]:
    import stable_baselines3
    import torch

    from silenv import __version__

    out = {"silenv": __version__, "stable_baselines3": stable_baselines3.__version__, "torch": torch.__version__,
           "gymnasium": gym.__version__}
    if spec.package != "stable_baselines3":
        out[spec.package] = importlib.import_module(spec.package).__version__
    return out


# --- load, evaluate ---------------------------------------------------------------------------------------
def load_policy(policy_dir: str | Path) -> tuple[BaseAlgorithm, dict[str, Any]]:
    """The SB3 model saved in ``policy_dir`` by :func:`train`, and its ``policy.json``."""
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
    _, cls = _algorithm(algo)
    model_path = folder / "model.zip"
    if not model_path.is_file():
        raise InputError(f"{folder} has policy.json but no model.zip; train again with silenv train --overwrite")
    try:
        return cls.load(model_path), settings
    except Exception as exc:  # noqa: BLE001  a damaged zip, or a model of another algorithm than policy.json says
        raise InputError(f"cannot load {model_path} as a {algo} model ({type(exc).__name__}: {exc}); train again "
                         "with silenv train --overwrite") from None


def _always(action: Any, obs: Any, first: bool) -> Any:
    return action


def _episode(env: gym.Env, act: Callable[[Any, bool], Any], seed: int) -> dict[str, Any]:
    """Run one episode with ``act(obs, first_step)``; its return, steps and tracking figures."""
    from silenv.metrics import summarize
    from silenv.tracker import TrackingResult

    obs, _ = env.reset(seed=seed)
    total, steps, first, done = 0.0, 0, True, False
    while not done:
        obs, reward, terminated, truncated, _ = env.step(act(obs, first))
        total += float(reward)
        steps, first, done = steps + 1, False, terminated or truncated
    base = _tracking_env(env)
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


def _describe(holder: Any) -> str:
    """The observation shapes and the actions of an env or a model, in short."""
    obs = holder.observation_space
    shapes = {k: s.shape for k, s in obs.spaces.items()} if isinstance(obs, gym.spaces.Dict) else obs.shape
    return f"observations {shapes} and actions {holder.action_space}"


def _evaluate(model: Any, settings: Mapping[str, Any], episodes: int, seed: int,
              overrides: Mapping[str, Any]) -> dict[str, Any]:
    kwargs = {**settings["env_kwargs"], **_check_json(overrides, "env settings")}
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
        env = _make_env(kwargs, seed + k)
        try:
            if env.observation_space != model.observation_space or env.action_space != model.action_space:
                raise InputError(f"the policy was trained on {_describe(model)}; these env settings give "
                                 f"{_describe(env)}: keep cameras, resolution, image, downsample and discrete as "
                                 "trained")
            runs["policy"].append(_episode(env, policy, seed + k))
            runs["wait"].append(_episode(env, functools.partial(_always, _wait_action(env.action_space)), seed + k))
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
    episodes = _whole(episodes, "episodes", 1)
    seed = _whole(seed, "seed", 0)
    model, settings = load_policy(policy_dir)
    return _evaluate(model, settings, episodes, seed, env_overrides)


# --- the command line -------------------------------------------------------------------------------------
class _Help(argparse.ArgumentDefaultsHelpFormatter):
    """Shows the defaults, except where there is nothing to show (a required flag, an on/off switch)."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        if action.default is None or action.default is False or action.required:
            return action.help
        return super()._get_help_string(action)


_FLAG_SETTINGS = {"scene": "--scene", "image": "--image", "downsample": "--downsample", "seed": "--seed"}


def _cmd_train(args: argparse.Namespace) -> int:
    """``silenv train``: train, save, evaluate, and print where it wrote and the evaluation."""
    for key, flag in _FLAG_SETTINGS.items():
        if key in args.env:
            raise OptionError(f"--env: give {key!r} with {flag}, not in --env")
    env_kwargs = {"scene": args.scene, "image": args.image, "downsample": args.downsample, **args.env}
    result = train(args.out, args.algo, args.steps, env_kwargs, seed=args.seed, n_envs=args.envs,
                   progress=not args.quiet, eval_episodes=args.eval_episodes, algo_kwargs=args.options,
                   overwrite=args.overwrite)
    s = result.settings
    print(f"trained {s['algo']} for {s['timesteps']} steps ({s['episodes']} episodes) in "
          f"{s['training_seconds']:.1f} s, {s['steps_per_second']:.0f} steps/s")
    print("wrote " + ", ".join(str(p) for p in result.files.values()))
    if result.evaluation is not None:
        ev = result.evaluation
        print(f"evaluation, {ev['episodes']} held-back episodes (seeds {ev['seeds'][0]}..{ev['seeds'][-1]}):")
        keys = [k for k in ev["policy"] if k != "dof_error"]
        print(f"  {'':<28} {'policy':>10} {'wait':>10}")
        for k in keys:
            print(f"  {k:<28} {ev['policy'][k]:>10.3f} {ev['wait'].get(k, float('nan')):>10.3f}")
    return 0


def add_train_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add ``train`` to ``subparsers`` (an ``ArgumentParser.add_subparsers()`` result); the handler is ``func``."""
    from silenv.cli import _json_object
    from silenv.scene import available_scenes

    p = subparsers.add_parser(
        "train", help="train a stable-baselines3 agent in the tracking env, save it and evaluate it",
        formatter_class=_Help,
        description="Train an agent (silenv.wrappers.make_training_env; the features extractor for small "
                    "silhouettes, silenv.features) and write model.zip, policy.json, the learning curve (CSV, PNG, "
                    "TensorBoard when installed) and evaluation.json: the policy and a 'wait' baseline on "
                    "held-back sequences. recurrentppo and tqc need sb3-contrib.")
    p.add_argument("--algo", choices=list(ALGORITHMS), default="ppo", help="the algorithm")
    p.add_argument("--scene", choices=available_scenes(), default="hand", help="the scene")
    p.add_argument("--steps", type=int, default=20000,
                   help="env steps to train (on-policy algorithms round up to whole rollouts)")
    p.add_argument("--out", required=True, help="folder to write; refused if it holds a training, unless --overwrite")
    p.add_argument("--envs", type=int, default=1, help="envs stepped in parallel (more than 1: one process each)")
    p.add_argument("--seed", type=int, default=0, help="seed of the agent and of env worker 0 (worker k: seed + k)")
    p.add_argument("--image", choices=["full", "difference", "crop"], default="full",
                   help="what the agent sees: both silhouettes, their difference, or crops around the object")
    p.add_argument("--downsample", type=int, default=1, help="shrink the images by this factor")
    p.add_argument("--env", type=_json_object, default={},
                   help="more env settings as JSON: run settings (cameras, resolution, sequence, frames, "
                        "renders_per_frame, noise, ...), discrete, curriculum, max_steps, max_episode_steps")
    p.add_argument("--options", type=_json_object, default={},
                   help="the algorithm's options as JSON, e.g. '{\"n_steps\": 256, \"learning_rate\": 0.0001}'")
    p.add_argument("--eval-episodes", type=int, default=3, help="held-back episodes to evaluate on (0: none)")
    p.add_argument("--overwrite", action="store_true", help="replace the training already in --out")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_train)
    return p

