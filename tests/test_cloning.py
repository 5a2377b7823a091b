"""Behaviour cloning of the true correction (silenv.learning.cloning): the expert's action on known cases, a
warm start that learns what the expert does, and the refusals."""

import numpy as np
import pytest

from silenv.core.exceptions import InputError, OptionError
from silenv.learning.cloning import COMMIT_WITHIN, clone_expert, expert_action
from silenv.learning.envs import tracking_env
from silenv.learning.training import train
from silenv.learning.wrappers import make_training_env

ENV = {"cameras": 1, "resolution": "40x30", "frames": 4, "renders_per_frame": 10, "sequence": "random",
       "new_motion": True}


def test_the_expert_moves_each_dof_by_its_correction_over_max_steps_and_commits_near_the_truth():
    env = make_training_env(**ENV, max_steps=4.0, seed=1)
    _, info = env.reset(seed=1)
    space = tracking_env(env).scene.pose_space
    truth = info["true_pose"]
    off = truth.copy()
    off[0] += 2 * space.steps[0]  # 2 steps too far on root_tx
    off[6] -= 10 * space.steps[6]  # 10 steps short on a finger: clipped to a whole action
    action = expert_action(env, {"true_pose": truth, "pose": off})
    assert action.dtype == np.float32 and action.shape == (space.n_dof + 1,)
    np.testing.assert_allclose(action[0], -0.5, atol=1e-6)
    np.testing.assert_allclose(action[6], 1.0)
    assert action[-1] == -1.0  # still far: keep moving
    near = truth + 0.9 * COMMIT_WITHIN * space.steps
    np.testing.assert_array_equal(expert_action(env, {"true_pose": truth, "pose": near})[-1], 1.0)
    with pytest.raises(InputError, match="needs the true pose of every frame"):
        expert_action(env, {"pose": off})


def test_a_cloned_policy_acts_like_the_expert_on_motions_it_did_not_see(tmp_path):
    result = train(tmp_path / "cloned", "ppo", steps=64, env_kwargs=ENV, seed=0, progress=False, eval_episodes=0,
                   algo_kwargs={"n_steps": 64, "batch_size": 32, "learning_rate": 0.0}, clone_pairs=1500,
                   clone_rounds=3)
    cloning = result.settings["cloning"]
    assert cloning["pairs"] == 1500 and cloning["rounds"] == 3 and len(cloning["losses"]) == 3
    env = make_training_env(**ENV, seed=77)
    obs, info = env.reset(seed=77)
    policy_error, still_error = [], []
    for _ in range(60):  # the expert's states on a held-back motion
        expert = expert_action(env, info)
        policy_error.append(np.mean((np.clip(result.model.predict(obs, deterministic=True)[0], -1, 1) - expert) ** 2))
        still_error.append(np.mean((np.append(np.zeros(len(expert) - 1), -1.0) - expert) ** 2))
        obs, _, _, truncated, info = env.step(expert)
        if truncated:
            obs, info = env.reset(seed=78)
    assert np.mean(policy_error) < 0.8 * np.mean(still_error)  # closer to the expert than standing still


def test_cloning_is_refused_where_it_cannot_work(tmp_path):
    with pytest.raises(OptionError, match="warm-starts ppo and a2c, not sac"):
        train(tmp_path / "x", "sac", steps=10, env_kwargs=ENV, clone_pairs=10, progress=False)
    with pytest.raises(OptionError, match="clone_pairs must be a whole number of at least 0"):
        train(tmp_path / "x", "ppo", steps=10, env_kwargs=ENV, clone_pairs=-1, progress=False)
    with pytest.raises(OptionError, match=r"clone_pairs \(3\) must be at least clone_rounds \(5\)"):
        train(tmp_path / "x", "ppo", steps=10, env_kwargs=ENV, clone_pairs=3, progress=False)
    with pytest.raises(OptionError, match="needs the continuous actions: leave discrete out"):
        train(tmp_path / "x", "ppo", steps=10, env_kwargs={**ENV, "discrete": True}, clone_pairs=10, progress=False)
    assert not (tmp_path / "x").exists()
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv

    from silenv.learning.features import SilhouetteExtractor

    discrete = make_training_env(**ENV, discrete=True, seed=0)
    model = PPO("MultiInputPolicy", DummyVecEnv([lambda: discrete]), n_steps=16, batch_size=16,
                policy_kwargs={"features_extractor_class": SilhouetteExtractor})
    with pytest.raises(OptionError, match="actor-critic policies of ppo and a2c with continuous actions"):
        clone_expert(model, discrete, 10)


def test_the_command_line_clones_then_trains_and_says_so(tmp_path, capsys):
    import argparse
    import json

    from silenv.cli.train import add_train_parser

    parser = argparse.ArgumentParser(prog="silenv")
    add_train_parser(parser.add_subparsers(dest="command", required=True))
    out = tmp_path / "cli"
    args = parser.parse_args(["train", "--steps", "32", "--out", str(out), "--env", json.dumps(ENV), "--options",
                              '{"n_steps": 32, "batch_size": 16}', "--clone-pairs", "64", "--clone-rounds", "2",
                              "--eval-episodes", "0", "--quiet"])
    assert args.func(args) == 0
    assert "cloned the true correction from 64 pairs in 2 rounds" in capsys.readouterr().out
    settings = json.loads((out / "policy.json").read_text())
    assert settings["cloning"]["pairs"] == 64 and len(settings["cloning"]["losses"]) == 2
    args = parser.parse_args(["train", "--algo", "proposal", "--out", str(tmp_path / "p"), "--clone-pairs", "10"])
    with pytest.raises(OptionError, match="--clone-pairs and --clone-rounds warm-start an RL policy"):
        args.func(args)
    args = parser.parse_args(["train", "--out", str(tmp_path / "p"), "--clone-rounds", "3"])
    with pytest.raises(OptionError, match="give --clone-pairs too"):
        args.func(args)
