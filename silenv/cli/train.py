"""``silenv train``: train an agent in the tracking env, save it, evaluate it, and say where it wrote."""

from __future__ import annotations

import argparse
from typing import Any

from silenv.cli.args import cameras_arg, json_object
from silenv.core.exceptions import OptionError
from silenv.learning.algorithms import ALGORITHMS
from silenv.learning.cloning import CLONE_ROUNDS
from silenv.learning.training import train
from silenv.model.scene import available_scenes

__all__ = ["add_train_parser"]


class _Help(argparse.ArgumentDefaultsHelpFormatter):
    """Shows the defaults, except where there is nothing to show (a required flag, an on/off switch)."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        if action.default is None or action.default is False or action.required:
            return action.help
        return super()._get_help_string(action)


_FLAG_SETTINGS = {"scene": "--scene", "image": "--image", "downsample": "--downsample", "seed": "--seed"}
# the RL trainings' own flags and their defaults, refused with --algo proposal or pose when set otherwise
_RL_DEFAULTS = {"envs": 1, "image": "full", "downsample": 1, "eval_episodes": 3}
_DEFAULT_STEPS = {"rl": 20000, "proposal": 2000, "pose": 2500}  # env steps for the RL algorithms; batches else
_NETWORK_OPTIONS = {"proposal": ("batch", "spread", "scales", "learning_rate", "iterations", "motion", "dofs",
                                 "root_steps", "eval_pairs", "threads", "backend"),
                    "pose": ("batch", "motions", "levels", "weight", "tail", "crop", "learning_rate", "threads",
                             "backend")}
NETWORKS = tuple(_NETWORK_OPTIONS)


def _cmd_network(args: argparse.Namespace) -> int:
    """``silenv train --algo proposal|pose``: train the network, save it, print its held-out evaluation."""
    from silenv.learning.anchor import train_anchor  # torch loads here
    from silenv.learning.proposal import train_proposal

    algo, options = args.algo, _NETWORK_OPTIONS[args.algo]
    if args.env:
        raise OptionError(f"--env sets the RL env; --algo {algo} takes --cameras, --resolution and --options")
    if args.clone_pairs or args.clone_rounds is not None:
        raise OptionError(f"--clone-pairs and --clone-rounds warm-start an RL policy (ppo, a2c); --algo {algo} "
                          "learns from the engine's labels itself")
    rl_only = [f"--{name.replace('_', '-')}" for name, value in _RL_DEFAULTS.items() if getattr(args, name) != value]
    if rl_only:
        raise OptionError(f"{', '.join(rl_only)} set an RL training; --algo {algo} takes --cameras, --resolution "
                          f"and --options ({', '.join(options)})")
    unknown = sorted(set(args.options) - set(options))
    if unknown:
        raise OptionError(f"--options {unknown} not taken by --algo {algo}; it takes {', '.join(options)}")
    steps = _DEFAULT_STEPS[algo] if args.steps is None else args.steps
    trainer = train_proposal if algo == "proposal" else train_anchor
    result = trainer(args.out, args.scene, 2 if args.cameras is None else args.cameras, args.resolution or "80x60",
                     steps, seed=args.seed, progress=not args.quiet, overwrite=args.overwrite, **args.options)
    s, t = result.settings, result.settings["training"]
    ev: dict[str, Any] = result.evaluation
    if algo == "proposal":
        print(f"trained the proposal network for {t['steps']} steps of {t['batch']} pairs in "
              f"{s['training_seconds']:.1f} s, {s['pairs_per_second']:.0f} pairs/s ({t['threads']} threads)")
    else:
        print(f"trained the pose network for {t['steps']} steps of {t['batch']} poses of {t['motions']} random "
              f"motions in {s['training_seconds']:.1f} s, {s['data_seconds']:.1f} s of it rendering "
              f"({t['threads']} threads)")
    print("wrote " + ", ".join(str(p) for p in result.files.values()))
    if algo == "proposal":
        print(f"held-out evaluation, {ev['pairs']} pairs of held-back random motions, mean absolute correction "
              f"error (DOF steps): before {ev['before']:.3f}, after 1 iteration {ev['after_1']:.3f}, after "
              f"{ev['iterations']} {ev['after_k']:.3f}")
    else:
        print(f"held-out evaluation, {ev['motions']} held-back random motions of {ev['frames']} frames, mean "
              f"absolute error of the anchored DOFs ({', '.join(s['anchor']['dofs'])}): "
              f"{ev['anchored_error_steps']:.2f} steps, where the motions spread "
              f"{ev['anchored_motion_spread_steps']:.2f} about the default pose; per DOF: " + ", ".join(
                  f"{n} {ev['error_steps'][n]:.2f}" for n in s["anchor"]["dofs"]))
    return 0


def _cmd_train(args: argparse.Namespace) -> int:
    """``silenv train``: train, save, evaluate, and print where it wrote and the evaluation."""
    if args.algo in NETWORKS:
        return _cmd_network(args)
    for key, flag in _FLAG_SETTINGS.items():
        if key in args.env:
            raise OptionError(f"--env: give {key!r} with {flag}, not in --env")
    flags = {k: v for k in ("cameras", "resolution") if (v := getattr(args, k)) is not None}
    if set(flags) & set(args.env):
        raise OptionError(f"give {sorted(set(flags) & set(args.env))} with --cameras/--resolution or in --env, "
                          "not both")
    env_kwargs = {"scene": args.scene, "image": args.image, "downsample": args.downsample, **args.env, **flags}
    if args.clone_rounds is not None and not args.clone_pairs:
        raise OptionError("--clone-rounds divides --clone-pairs into DAgger rounds; give --clone-pairs too")
    steps = _DEFAULT_STEPS["rl"] if args.steps is None else args.steps
    result = train(args.out, args.algo, steps, env_kwargs, seed=args.seed, n_envs=args.envs,
                   progress=not args.quiet, eval_episodes=args.eval_episodes, algo_kwargs=args.options,
                   overwrite=args.overwrite, clone_pairs=args.clone_pairs,
                   clone_rounds=CLONE_ROUNDS if args.clone_rounds is None else args.clone_rounds)
    s = result.settings
    if s["cloning"] is not None:
        c = s["cloning"]
        print(f"cloned the true correction from {c['pairs']} pairs in {c['rounds']} rounds in {c['seconds']:.1f} s "
              f"(mean squared action error {c['losses'][0]:.4f} -> {c['losses'][-1]:.4f})")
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
    p = subparsers.add_parser(
        "train", help="train a stable-baselines3 agent in the tracking env, save it and evaluate it",
        formatter_class=_Help,
        description="Train an agent (silenv.learning.wrappers.make_training_env; the features extractor for "
                    "small silhouettes, silenv.learning.features) and write model.zip, policy.json, the learning "
                    "curve (CSV, PNG, TensorBoard when installed) and evaluation.json: the policy and a 'wait' "
                    "baseline on held-back sequences. recurrentppo and tqc need sb3-contrib.")
    p.add_argument("--algo", choices=[*ALGORITHMS, *NETWORKS], default="ppo",
                   help="the algorithm; proposal: the proposal network (silenv.learning.proposal); pose: the "
                        "network of the absolute pose that anchors the search (silenv.learning.anchor)")
    p.add_argument("--scene", choices=available_scenes(), default="hand", help="the scene")
    p.add_argument("--steps", type=int, default=None,
                   help="env steps to train (on-policy algorithms round up to whole rollouts; default 20000); for "
                        "proposal and pose, batches (default 2000; pose 2500)")
    p.add_argument("--cameras", type=cameras_arg, default=None,
                   help="the cameras (default: the env's, 1; proposal and pose: 2)")
    p.add_argument("--resolution", default=None, help="WIDTHxHEIGHT (default: the env's; proposal and pose: 80x60)")
    p.add_argument("--out", required=True, help="folder to write; refused if it holds a training, unless --overwrite")
    p.add_argument("--envs", type=int, default=_RL_DEFAULTS["envs"],
                   help="envs stepped in parallel (more than 1: one process each)")
    p.add_argument("--seed", type=int, default=0, help="seed of the agent and of env worker 0 (worker k: seed + k)")
    p.add_argument("--image", choices=["full", "difference", "crop"], default=_RL_DEFAULTS["image"],
                   help="what the agent sees: both silhouettes, their difference, or crops around the object")
    p.add_argument("--downsample", type=int, default=_RL_DEFAULTS["downsample"],
                   help="shrink the images by this factor")
    p.add_argument("--env", type=json_object, default={},
                   help="more env settings as JSON: run settings (cameras, resolution, sequence, frames, "
                        "renders_per_frame, noise, ...), discrete, curriculum, max_steps, max_episode_steps")
    p.add_argument("--options", type=json_object, default={},
                   help="the algorithm's options as JSON, e.g. '{\"n_steps\": 256, \"learning_rate\": 0.0001}'; "
                        "proposal: " + ", ".join(_NETWORK_OPTIONS["proposal"]) + "; pose: " +
                        ", ".join(_NETWORK_OPTIONS["pose"]))
    p.add_argument("--clone-pairs", type=int, default=0,
                   help="first warm-start the policy (ppo, a2c) by behaviour cloning of the true correction over "
                        "this many env steps (DAgger, silenv.learning.cloning; 0: none)")
    p.add_argument("--clone-rounds", type=int, default=None,
                   help=f"DAgger rounds of --clone-pairs (default {CLONE_ROUNDS})")
    p.add_argument("--eval-episodes", type=int, default=_RL_DEFAULTS["eval_episodes"],
                   help="held-back episodes to evaluate on (0: none)")
    p.add_argument("--overwrite", action="store_true", help="replace the training already in --out")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_train)
    return p
