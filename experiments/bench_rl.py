"""Env steps per second for reinforcement learning: one env, vector envs, and SB3's PPO training rate.

Measures the training env stack (:func:`silenv.learning.wrappers.make_training_env`, random actions) on 1 camera
at 40x30 and 2 cameras at 80x60: one env in this process, ``gymnasium.make_vec`` with 2 envs (sync and
async), and PPO (``silenv.learning.training``) learning on one env. Prints a Markdown table; each figure is the best of
``--repeats`` windows of ``--steps`` steps. Run: ``python experiments/bench_rl.py`` (about a minute).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from typing import Any

import gymnasium as gym
import numpy as np

import silenv  # noqa: F401  (registers the env ids)
from silenv.learning.training import train
from silenv.learning.wrappers import make_training_env

SETTINGS = {"1 camera 40x30": {"cameras": 1, "resolution": "40x30"},
            "2 cameras 80x60": {"cameras": 2, "resolution": "80x60"}}
COMMON = {"frames": 20, "renders_per_frame": 50, "sequence": "random"}


def _rate(env: Any, steps: int, repeats: int, vector: bool) -> float:
    env.reset(seed=0)
    env.action_space.seed(0)
    best = np.inf
    for _ in range(repeats):
        begin = time.perf_counter()
        for _ in range(steps):
            out = env.step(env.action_space.sample())
            if not vector and (out[2] or out[3]):
                env.reset()
        best = min(best, time.perf_counter() - begin)
    env.close()
    return steps * (env.num_envs if vector else 1) / best


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=300, help="steps per measured window")
    parser.add_argument("--repeats", type=int, default=3, help="windows measured; the best is reported")
    parser.add_argument("--train-steps", type=int, default=2048, help="PPO steps for the training rate (0: skip)")
    args = parser.parse_args(argv)
    for name, least in (("steps", 1), ("repeats", 1), ("train_steps", 0)):
        if getattr(args, name) < least:
            parser.error(f"--{name.replace('_', '-')} must be at least {least}, got {getattr(args, name)}")
    print("| setting | one env | make_vec sync, 2 envs | make_vec async, 2 envs | PPO training, one env |")
    print("| --- | --- | --- | --- | --- |")
    for label, settings in SETTINGS.items():
        kwargs = {**COMMON, **settings}
        one = _rate(make_training_env(**kwargs), args.steps, args.repeats, vector=False)
        rates = [one]
        for mode in ("sync", "async"):
            vec = gym.make_vec("silenv/HandTrackingRL-v0", num_envs=2, vectorization_mode=mode,
                               vector_kwargs={"context": "spawn"} if mode == "async" else None, **kwargs)
            rates.append(_rate(vec, args.steps, args.repeats, vector=True))
        if args.train_steps:
            with tempfile.TemporaryDirectory() as out:
                result = train(f"{out}/p", "ppo", args.train_steps, kwargs, progress=False, eval_episodes=0)
            rates.append(result.steps_per_second)
        print(f"| {label} | " + " | ".join(f"{r:,.0f} steps/s" for r in rates) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
