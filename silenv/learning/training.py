"""Train stable-baselines3 agents in the tracking env, save them, and evaluate them on held-back sequences.

:func:`train` writes a folder (refused if it already holds a training, unless ``overwrite``):

- ``model.zip``: the SB3 model; ``policy.json``: what rebuilds it and its env (algorithm, the kwargs of
  :func:`silenv.learning.wrappers.make_training_env`, seed, steps, versions, the env's run settings, timings).
  ``policy.json`` is written after the model: a folder without it holds no usable policy.
- ``monitor/<k>.monitor.csv``: SB3's ``Monitor`` log of env worker ``k`` (return, length, time per episode);
  ``learning_curve.csv`` and ``learning_curve.png``: all workers' episodes in the order they ended.
- ``tb/``: TensorBoard logs, when tensorboard is installed.
- ``evaluation.json``: :func:`silenv.learning.evaluation.evaluate`'s figures for the trained policy and for the
  "wait" baseline.

With ``clone_pairs`` (ppo, a2c), the policy is first warm-started by behaviour cloning of the true correction
(:func:`silenv.learning.cloning.clone_expert`, in one env of seed ``seed + 2000``) and then trained by the
algorithm for ``steps``; its action noise starts low (``log_std_init`` -2 unless ``policy_kwargs`` gives one),
so that the first rollouts act like the cloned policy. ``policy.json`` records the cloning's losses and time.

Seeds: env worker ``k`` is built with the run setting ``seed + k`` and first reset with the same seed. The
``random`` sequence draws its trajectory from the run setting when the env is built (a reset re-draws only
the segmentation noise), so a worker trains on one trajectory. The evaluation at the end of a training
builds and resets episode ``k`` with ``seed + 1000 + k``: other trajectories than any worker's (for fewer
than 1000 workers).

The algorithms are :mod:`silenv.learning.algorithms`'. ``dqn`` needs the discrete actions and the env is
made with them; ``sac``, ``td3`` and ``tqc`` need the continuous ones. On-policy algorithms collect whole
rollouts (``n_steps`` x envs), so they may train for more steps than asked: ``policy.json`` records both.
"""

from __future__ import annotations

import importlib.metadata
import importlib.util
import inspect
import os
import re
import shutil
import sys
import time
import warnings
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

import gymnasium as gym
import numpy as np
from tqdm.auto import tqdm

from silenv.core.checks import is_finite_number, mapping, whole
from silenv.core.exceptions import OptionError, OutputError, SilenvWarning
from silenv.core.limits import check_memory, check_workers
from silenv.core.threads import share_cores
from silenv.learning.algorithms import REPLAY_BUFFER, Algorithm, algorithm, versions
from silenv.learning.cloning import CLONE_ROUNDS, CLONEABLE, check_rounds, clone_expert
from silenv.learning.envs import make_env, tracking_env, training_env_kwargs, vec_env
from silenv.learning.evaluation import POLICY_FILES, evaluate_model
from silenv.learning.network_folder import NETWORK_FILES
from silenv.output.files import atomic_path, prepare_run_folder, remove_if_made_empty, to_json, write_text_atomic

if TYPE_CHECKING:  # torch and SB3 load on first use: the command line builds its parser without them
    from stable_baselines3.common.base_class import BaseAlgorithm
    from stable_baselines3.common.callbacks import BaseCallback

__all__ = ["TRAIN_FILES", "TrainResult", "train"]


# what a training writes into its folder (overwrite removes exactly these first)
TRAIN_FILES = (*POLICY_FILES, "evaluation.json", "learning_curve.csv", "learning_curve.png")
_TRAIN_FOLDERS = ("monitor", "tb")
_EVAL_SEED_OFFSET = 1000
_CLONE_SEED_OFFSET = 2000
_CLONED_LOG_STD = -2.0  # a cloned policy's initial action noise (log of the standard deviation)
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
def _prepare_folder(out: str | Path, overwrite: bool) -> Path:
    """``out``, created or (with ``overwrite``) emptied of a previous training's files; refused if it holds one, and
    if it holds a proposal network even with ``overwrite``.

    The previous policy itself (``model.zip``, ``policy.json``) stays until the new one is written over it, so
    a training that fails or is stopped leaves the old policy usable."""
    if not str(out).strip():  # before Path(), which makes "" the current folder
        raise OutputError(f"{_FLAG} is empty; give a folder")
    path = Path(out)
    present: list[str] = []
    network: list[str] = []
    if path.is_dir() and os.access(path, os.R_OK | os.X_OK):
        names = sorted(p.name for p in path.iterdir())
        present = [n for n in names if n in TRAIN_FILES or n in _TRAIN_FOLDERS or ".tmp-" in n]
        network = [n for n in names if n in NETWORK_FILES]
    if network:  # --overwrite replaces a policy, not a network: the folder would then hold both
        raise OutputError(f"{_FLAG} {path} holds a network ({', '.join(network)}); give another folder for "
                          "the policy")
    if present and not overwrite:
        what = "a policy" if set(POLICY_FILES) & set(present) else "a training's files"
        raise OutputError(f"{_FLAG} {path} already holds {what} ({', '.join(present)}); give another folder, or "
                          "overwrite (--overwrite) to replace it")
    prepare_run_folder(path, overwrite=overwrite, flag=_FLAG)  # a file, no permission, a tracking run in it
    for name in present:
        if name in POLICY_FILES:  # kept until the new policy replaces them
            continue
        if (path / name).is_dir():
            shutil.rmtree(path / name)
        else:
            (path / name).unlink()
    return path


def _dumps(value: Any) -> str:
    """policy.json and evaluation.json: strict JSON (NaN as null, classes in algo_kwargs by import name)."""
    return to_json(value) + "\n"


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
def train(out: str | Path, algo: str = "ppo", steps: int = 20000, env_kwargs: Mapping[str, Any] | None = None,
          seed: int = 0, n_envs: int = 1, progress: bool = True, eval_episodes: int = 3,
          algo_kwargs: Mapping[str, Any] | None = None, overwrite: bool = False, clone_pairs: int = 0,
          clone_rounds: int = CLONE_ROUNDS) -> TrainResult:
    """Train ``algo`` for ``steps`` env steps in :func:`~silenv.learning.wrappers.make_training_env` ``(**env_kwargs)``.

    ``algo_kwargs`` go to the SB3 class (``n_steps``, ``learning_rate``, ``policy_kwargs``, ...; the
    extractor is :class:`~silenv.learning.features.SilhouetteExtractor` unless ``policy_kwargs`` names another).
    Off-policy algorithms get a replay buffer of ``steps`` transitions unless ``buffer_size`` is given
    (SB3's default of a million image observations would not fit in memory). ``clone_pairs`` env steps of
    behaviour cloning over ``clone_rounds`` rounds warm-start the policy (0: none; see the module). Checks
    every setting and the folder before any training; see the module's docstring for the files and the seeds.
    """
    spec, cls = algorithm(algo)
    steps = whole(steps, "steps", 1)
    n_envs = whole(n_envs, "n_envs", 1)
    if n_envs > 1:
        check_workers(n_envs, "--envs (n_envs)", "train with fewer --envs")
    seed = whole(seed, "seed", 0)
    if seed + n_envs > 2**32 - 1:
        raise OptionError(f"seed must be below 2**32 - n_envs (SB3's and numpy's limit), got {seed}")
    eval_episodes = whole(eval_episodes, "eval_episodes", 0)
    clone_pairs, clone_rounds = whole(clone_pairs, "clone_pairs", 0), whole(clone_rounds, "clone_rounds", 1)
    if clone_pairs and algo not in CLONEABLE:
        raise OptionError(f"behaviour cloning (clone_pairs) warm-starts {' and '.join(CLONEABLE)}, not {algo}")
    kwargs = training_env_kwargs(algo, spec, env_kwargs)
    if clone_pairs:
        check_rounds(clone_pairs, clone_rounds)
        if kwargs.get("discrete"):
            raise OptionError("behaviour cloning (clone_pairs) needs the continuous actions: leave discrete out of "
                              "the env settings (--env)")
    options = mapping(algo_kwargs, "algo_kwargs")
    for reserved in ("env", "policy", "seed", "tensorboard_log"):
        if reserved in options:
            raise OptionError(f"algo_kwargs: {reserved!r} is set by silenv train, leave it out")
    probe = make_env(kwargs, seed)  # the settings checked here, not in a worker
    run_settings = tracking_env(probe).config.to_dict()
    try:
        _check_buffer_memory(algo, cls, probe, options, steps, n_envs)
    except OptionError:
        probe.close()
        raise
    from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm  # torch loads here, after the checks

    from silenv.learning.features import SilhouetteExtractor

    options["policy_kwargs"] = {"features_extractor_class": SilhouetteExtractor,
                                **({"log_std_init": _CLONED_LOG_STD} if clone_pairs else {}),
                                **options.get("policy_kwargs", {})}
    if issubclass(cls, OffPolicyAlgorithm):
        options.setdefault("buffer_size", steps)
    _check_options(cls, spec, probe, seed, options, algo_kwargs)  # closes the probe
    # the cores shared out: each env worker's renderer and the learner's PyTorch get their share, so that
    # envs x threads never exceeds the cores (stepping and learning alternate, each on its share)
    threads = share_cores(n_envs, kwargs.get("threads"), "envs (--envs)")
    new_folder = not Path(out).exists()
    folder = _prepare_folder(out, overwrite)  # only now: a refused setting leaves no folder behind
    tb = importlib.util.find_spec("tensorboard") is not None
    monitor_dir = folder / "monitor"
    monitor_dir.mkdir()
    import torch

    torch_threads = torch.get_num_threads()
    cloning = None
    try:  # the options were checked by _check_options
        vec = vec_env({**kwargs, "threads": threads}, seed, n_envs, monitor_dir)
        try:
            renderer_threads = [int(r.threads) for r in vec.get_attr("renderer")]  # as each worker built it
            torch.set_num_threads(threads)
            model = cls(spec.policy, vec, seed=seed, verbose=0, tensorboard_log=str(folder / "tb") if tb else None,
                        **options)
            if clone_pairs:
                teacher = make_env({**kwargs, "threads": threads}, seed + _CLONE_SEED_OFFSET)
                try:
                    cloning = clone_expert(model, teacher, clone_pairs, clone_rounds, seed=seed, progress=progress)
                finally:
                    teacher.close()
            callback = _progress_bar(steps, f"{algo} {kwargs['scene']}") if progress else None
            start = time.perf_counter()
            model.learn(total_timesteps=steps, callback=callback, tb_log_name=algo)
            seconds = time.perf_counter() - start
        finally:
            torch.set_num_threads(torch_threads)
            vec.close()  # the monitor files are complete from here; the workers have ended
    except BaseException:  # stopped (Ctrl-C, SIGTERM) or failed: a training that did not end keeps nothing
        for name in _TRAIN_FOLDERS:
            shutil.rmtree(folder / name, ignore_errors=True)
        remove_if_made_empty(folder, not new_folder)
        raise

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
        "cloning": None if cloning is None else cloning.as_dict(),
        "versions": versions(spec), "run_settings": run_settings,
    }
    write_text_atomic(files["policy"], _dumps(settings))
    evaluation = None
    if eval_episodes:
        if progress:  # no bar: the episodes' length is the motion's, and SB3 plays them
            print(f"silenv train: evaluating the policy on {eval_episodes} held-back episode(s) and the wait "
                  "baseline", file=sys.stderr, flush=True)
        try:
            evaluation = evaluate_model(model, settings, eval_episodes, seed + _EVAL_SEED_OFFSET, {})
        except KeyboardInterrupt:
            warnings.warn(f"the policy is written ({files['model']}, {files['policy']}); its evaluation was "
                          "stopped, so no evaluation.json", SilenvWarning, stacklevel=2)
            raise
        files["evaluation"] = folder / "evaluation.json"
        write_text_atomic(files["evaluation"], _dumps(evaluation))
    return TrainResult(folder, model, files, settings, evaluation)


def _check_buffer_memory(algo: str, cls: type, probe: gym.Env, options: Mapping[str, Any], steps: int,
                         n_envs: int) -> None:
    """OptionError where the algorithm's buffer of observations would not fit: an off-policy replay buffer of
    ``buffer_size`` (default ``steps``) transitions, or an on-policy rollout of ``n_steps`` per env (stored in the
    observations' own dtype since SB3 2.7.1, as float32 before). Values that are not finite numbers are left to
    the algorithm's own refusal (:func:`_check_options`)."""
    spaces = list(cast("gym.spaces.Dict", probe.observation_space).spaces.values())
    per_step = sum(int(np.prod(space.shape or ())) * np.dtype(space.dtype).itemsize for space in spaces)
    if algo in REPLAY_BUFFER:
        buffer = options.get("buffer_size", steps)
        if is_finite_number(buffer) and buffer > 0:
            check_memory(f"a replay buffer of {int(buffer):,} transitions", 2.0 * buffer * per_step,
                         "train fewer --steps, or give a smaller buffer_size in --options")
        return
    rollout = options.get("n_steps", inspect.signature(cls).parameters.get("n_steps"))
    rollout = rollout.default if isinstance(rollout, inspect.Parameter) else rollout
    if not (is_finite_number(rollout) and rollout > 0):
        return
    release = tuple(int(part) for part in re.findall(r"\d+", importlib.metadata.version("stable-baselines3"))[:3])
    if release < (2, 7, 1):
        per_step = 4 * sum(int(np.prod(space.shape or ())) for space in spaces)
    check_memory(f"a rollout of {int(rollout):,} steps x {n_envs} env(s)", 2.0 * rollout * n_envs * per_step,
                 "give a smaller n_steps in --options")  # 2: the buffer and the flattened copy SB3 trains on


def _check_options(cls: type, spec: Algorithm, probe: gym.Env, seed: int, options: Mapping[str, Any],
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


# --- load, evaluate ---------------------------------------------------------------------------------------
