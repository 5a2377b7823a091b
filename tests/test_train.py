"""Training, saving, reloading and evaluating SB3 agents (silenv.learning.training), and the features extractor.

The trainings are tiny (a few hundred steps on 1 camera at 40x30, 3 frames of 10 renders): they check the
plumbing, not that anything is learnt.
"""

import argparse
import csv
import importlib.util
import json
import shutil

import cv2
import numpy as np
import pandas as pd
import pytest
import torch
from gymnasium import spaces

import silenv.learning.training
from silenv.cli.train import add_train_parser
from silenv.core.exceptions import InputError, OptionError, OutputError, SilenvError, SilenvWarning
from silenv.core.threads import available_cores, share_cores
from silenv.learning.evaluation import evaluate, load_policy
from silenv.learning.features import SilhouetteExtractor
from silenv.learning.training import train
from silenv.learning.wrappers import make_training_env

ENV = {"cameras": 1, "resolution": "40x30", "frames": 3, "renders_per_frame": 10}
TORCH_THREADS = torch.get_num_threads()  # what training must leave as it found
PPO = {"n_steps": 64, "batch_size": 32}


@pytest.fixture(scope="module")
def ppo_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("ppo") / "policy"
    return train(out, "ppo", steps=256, env_kwargs=ENV, seed=3, progress=False, eval_episodes=2, algo_kwargs=PPO)


def _images(shape, n=2):
    return spaces.Box(0, 255, (n, *shape), dtype=np.uint8)


@pytest.mark.parametrize("width, height", [(80, 60), (40, 30), (20, 15), (8, 8)])
def test_extractor_gives_features_dim_on_small_images(width, height):
    space = spaces.Dict({"target": _images((height, width)), "model": _images((height, width)),
                         "pose": spaces.Box(-1, 1, (21,), dtype=np.float32),
                         "budget_left": spaces.Box(0, 1, (1,), dtype=np.float32)})
    extractor = SilhouetteExtractor(space, features_dim=64)
    batch = {k: torch.as_tensor(np.stack([s.sample() for _ in range(3)])).float() for k, s in space.spaces.items()}
    assert extractor(batch).shape == (3, 64) and extractor.features_dim == 64
    assert extractor.image_keys == ["model", "target"] and extractor.vector_keys == ["budget_left", "pose"]


def test_extractor_reads_whatever_image_keys_there_are():
    space = spaces.Dict({"difference": _images((15, 20), n=3), "pose": spaces.Box(-1, 1, (28,), dtype=np.float32)})
    extractor = SilhouetteExtractor(space)
    batch = {"difference": torch.zeros(2, 3, 15, 20), "pose": torch.zeros(2, 28)}
    assert extractor(batch).shape == (2, 256) and extractor.image_keys == ["difference"]
    with pytest.raises(OptionError, match="Dict observations"):
        SilhouetteExtractor(_images((15, 20)))


def test_ppo_training_writes_model_settings_curve_and_evaluation(ppo_run):
    out = ppo_run.out
    for name in ("model.zip", "policy.json", "learning_curve.csv", "learning_curve.png", "evaluation.json"):
        assert (out / name).is_file(), name
    assert (out / "monitor" / "0.monitor.csv").is_file()
    assert not [p for p in out.iterdir() if ".tmp-" in p.name]
    if importlib.util.find_spec("tensorboard"):
        assert any((out / "tb").rglob("events.out.tfevents.*"))

    settings = json.loads((out / "policy.json").read_text())
    assert settings == json.loads(json.dumps(ppo_run.settings))
    assert settings["algo"] == "ppo" and settings["seed"] == 3 and settings["steps"] == 256
    assert settings["timesteps"] == 256 and settings["algo_kwargs"] == PPO
    assert settings["env_kwargs"] == {"scene": "hand", "max_steps": 3.0, "image": "full", "downsample": 1,
                                      "discrete": False, "curriculum": None, "promote_at": 0.0, "window": 10,
                                      "max_episode_steps": None, "new_motion": False, **ENV, "seed": 3}
    assert settings["run_settings"]["resolution"] == "40x30" and settings["run_settings"]["seed"] == 3
    assert settings["versions"]["silenv"] == silenv.__version__
    assert settings["steps_per_second"] > 0

    curve = pd.read_csv(out / "learning_curve.csv")
    assert list(curve.columns) == ["timesteps", "episode_return", "episode_return_mean", "episode_length"]
    assert len(curve) == settings["episodes"] > 0
    assert curve["timesteps"].is_monotonic_increasing and curve["timesteps"].iloc[-1] <= 256
    assert cv2.imread(str(out / "learning_curve.png")) is not None

    evaluation = json.loads((out / "evaluation.json").read_text())
    assert evaluation["seeds"] == [1003, 1004] and len(evaluation["per_episode"]["policy"]) == 2
    for who in ("policy", "wait"):
        figures = evaluation[who]
        assert 0 <= figures["mean_iou"] <= 1 and figures["mean_frames"] == 3
        assert figures["mean_dof_error_deg"] >= 0 and figures["mean_renders_per_frame"] <= 10
        assert len(figures["dof_error"]) == 21 and "index_flex1" in figures["dof_error"]
    assert evaluation["wait"]["mean_return"] == 0.0  # waiting never moves the model: no reward
    assert evaluation["wait"]["mean_renders_per_frame"] < 1  # the start pose's render only


def test_load_policy_predicts_as_the_trained_model(ppo_run):
    model, settings = load_policy(ppo_run.out)
    assert settings == json.loads((ppo_run.out / "policy.json").read_text())
    obs, _ = make_training_env(**settings["env_kwargs"]).reset(seed=11)
    before, _ = ppo_run.model.predict(obs, deterministic=True)
    after, _ = model.predict(obs, deterministic=True)
    np.testing.assert_array_equal(before, after)


def test_evaluate_on_other_sequences_and_refuses_another_observation(ppo_run):
    result = evaluate(ppo_run.out, episodes=1, seed=2000, sequence="flexion")
    assert result["seeds"] == [2000] and result["env_kwargs"]["sequence"] == "flexion"
    assert result["policy"]["mean_frames"] == 3 and "mean_iou" in result["wait"]
    with pytest.raises(InputError, match="keep cameras, resolution"):
        evaluate(ppo_run.out, episodes=1, resolution="20x15")


def test_dqn_trains_on_discrete_actions(tmp_path):
    result = train(tmp_path / "dqn", "dqn", steps=300, env_kwargs=ENV, progress=False, eval_episodes=1,
                   algo_kwargs={"learning_starts": 64, "batch_size": 32})
    assert result.settings["env_kwargs"]["discrete"] is True
    assert isinstance(result.model.action_space, spaces.Discrete) and result.model.action_space.n == 2 * 21 + 1
    assert result.model.replay_buffer.buffer_size == 300  # sized to the training, not a million images
    assert result.evaluation is not None and result.evaluation["wait"]["mean_return"] == 0.0


@pytest.mark.parametrize("algo, options", [("recurrentppo", {"n_steps": 64, "batch_size": 32}),
                                           ("tqc", {"learning_starts": 32, "batch_size": 16})])
def test_an_sb3_contrib_algorithm_trains_reloads_and_tracks(tmp_path, algo, options):
    pytest.importorskip("sb3_contrib")
    from silenv.tracking.build import build
    from silenv.tracking.config import RunConfig

    result = train(tmp_path / algo, algo, steps=128, env_kwargs=ENV, progress=False, eval_episodes=1,
                   algo_kwargs=options)
    model, settings = load_policy(result.out)
    assert settings["algo"] == algo and type(model).__name__ == type(result.model).__name__
    tracked = build(RunConfig(optimizer=f"sb3:{result.out}", cameras=1, resolution="40x30", frames=2,
                              renders_per_frame=10)).track()
    assert len(tracked.records) == 2


def test_two_envs_train_in_worker_processes(tmp_path):
    result = train(tmp_path / "two", "ppo", steps=256, env_kwargs=ENV, n_envs=2, progress=False, eval_episodes=0,
                   algo_kwargs=PPO)
    assert result.settings["n_envs"] == 2 and result.settings["timesteps"] == 256
    threads = result.settings["threads"]  # the cores shared out: no worker or learner oversubscribes them
    assert threads["renderer_per_env"] == [share_cores(2)] * 2 and threads["torch"] == share_cores(2)
    assert sum(threads["renderer_per_env"]) <= available_cores() and torch.get_num_threads() == TORCH_THREADS
    assert sorted(p.name for p in (tmp_path / "two" / "monitor").iterdir()) == ["0.monitor.csv", "1.monitor.csv"]
    assert result.evaluation is None and not (tmp_path / "two" / "evaluation.json").exists()


def test_bad_input_is_refused_before_training(ppo_run, tmp_path):
    out = tmp_path / "new"
    cases = [
        ({"algo": "ddpg"}, OptionError, "unknown algorithm 'ddpg'; choose from ppo"),
        ({"steps": 0}, OptionError, "steps must be a whole number of at least 1"),
        ({"n_envs": 0}, OptionError, "n_envs must be"),
        ({"algo": "sac", "env_kwargs": {**ENV, "discrete": True}}, OptionError, "sac needs continuous actions"),
        ({"algo": "dqn", "env_kwargs": {**ENV, "discrete": False}}, OptionError, "dqn needs discrete actions"),
        ({"env_kwargs": {**ENV, "seed": 4}}, OptionError, "give the seed to train"),
        ({"env_kwargs": {**ENV, "cameras": 0}}, SilenvError, "run setting 'cameras' must be at least 1"),
        ({"env_kwargs": {**ENV, "image": "edges"}}, OptionError, "image must be one of"),
        ({"algo_kwargs": {"policy": "CnnPolicy"}}, OptionError, "'policy' is set by silenv train"),
    ]
    for kwargs, error, message in cases:
        with pytest.raises(error, match=message):
            train(out, **{"steps": 64, "env_kwargs": ENV, "progress": False, **kwargs})
    assert not out.exists()  # nothing written for a refused training
    (tmp_path / "file").write_text("x")
    with pytest.raises(OutputError, match="is a file, not a folder"):
        train(tmp_path / "file", steps=64, env_kwargs=ENV, progress=False)
    with pytest.raises(OutputError, match="already holds a policy .*model.zip.*overwrite"):
        train(ppo_run.out, steps=64, env_kwargs=ENV, progress=False)
    assert (ppo_run.out / "model.zip").is_file() and (ppo_run.out / "policy.json").is_file()
    with pytest.raises(OptionError, match="not accepted by PPO.*no_such_option"):
        train(out, steps=64, env_kwargs=ENV, progress=False, algo_kwargs={"no_such_option": 1})
    assert all(issubclass(e, SilenvError) for _, e, _ in cases)


def test_overwrite_replaces_the_previous_training(ppo_run, tmp_path):
    out = tmp_path / "again"
    shutil.copytree(ppo_run.out, out)
    (out / "notes.txt").write_text("mine")
    result = train(out, "a2c", steps=32, env_kwargs=ENV, progress=False, eval_episodes=0, overwrite=True,
                   algo_kwargs={"n_steps": 16})
    assert result.settings["algo"] == "a2c" and not (out / "evaluation.json").exists()
    assert (out / "notes.txt").read_text() == "mine"  # only the training's own files are replaced


def test_load_policy_refuses_folders_without_a_known_policy(ppo_run, tmp_path):
    with pytest.raises(InputError, match="holds no policy"):
        load_policy(tmp_path)
    with pytest.raises(InputError, match="not a folder"):
        load_policy(tmp_path / "missing")
    copy = tmp_path / "copy"
    shutil.copytree(ppo_run.out, copy)
    settings = json.loads((copy / "policy.json").read_text())
    (copy / "policy.json").write_text(json.dumps({**settings, "algo": "ddpg"}))
    with pytest.raises(InputError, match="unknown algorithm 'ddpg'"):
        load_policy(copy)
    (copy / "policy.json").write_text("{not json")
    with pytest.raises(InputError, match="cannot read"):
        load_policy(copy)


def test_sb3_contrib_algorithms_say_how_to_install_it(monkeypatch):
    real = importlib.util.find_spec
    monkeypatch.setattr(silenv.learning.training.importlib.util, "find_spec",
                        lambda name, *a: None if name == "sb3_contrib" else real(name, *a))
    for algo in ("recurrentppo", "tqc"):
        with pytest.raises(OptionError, match="pip install sb3-contrib"):
            train("unused", algo, steps=64)


def test_command_line_trains_and_prints_the_evaluation(tmp_path, capsys):
    parser = argparse.ArgumentParser(prog="silenv")
    assert "(default: ppo)" in add_train_parser(parser.add_subparsers(dest="command", required=True)).format_help()
    out = tmp_path / "cli"
    args = parser.parse_args(["train", "--steps", "64", "--out", str(out), "--seed", "1", "--env", json.dumps(ENV),
                              "--options", json.dumps(PPO), "--eval-episodes", "1", "--quiet"])
    assert args.func(args) == 0
    printed = capsys.readouterr().out
    assert f"{out / 'model.zip'}" in printed and "mean_iou" in printed and "wait" in printed
    assert json.loads((out / "policy.json").read_text())["seed"] == 1
    args = parser.parse_args(["train", "--out", str(tmp_path / "x"), "--env", '{"scene": "body"}'])
    with pytest.raises(OptionError, match="give 'scene' with --scene"):
        args.func(args)
    with pytest.raises(SystemExit):
        parser.parse_args(["train", "--out", str(tmp_path / "x"), "--env", "[1]"])


def test_a_trained_policy_tracks_through_silenv_track_as_an_optimizer(ppo_run, tmp_path, capsys):
    from silenv.cli import main

    out = tmp_path / "run"
    assert main(["track", "--optimizer", f"sb3:{ppo_run.out}", "--cameras", "1", "--resolution", "40x30",
                 "--sequence", "flexion", "--frames", "4", "--budget", "10", "--no-video", "--quiet",
                 "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["frames"] == 4 and summary["optimizer"] == f"sb3:{ppo_run.out}"
    assert summary["config"]["optimizer"] == f"sb3:{ppo_run.out.resolve()}"
    assert 0 < summary["mean_renders_used"] <= 10 and 0 <= summary["mean_iou"] <= 1
    assert "mean_dof_error_deg" in summary


def test_a_policy_is_refused_where_its_observations_would_not_fit(ppo_run):
    from silenv.tracking.build import build
    from silenv.tracking.config import RunConfig

    with pytest.raises(OptionError, match=r"trained on cameras \['front'\] at 40x30; this run has \['front', '.*'\]"):
        build(RunConfig(optimizer=f"sb3:{ppo_run.out}", cameras=2, resolution="40x30", frames=2))
    with pytest.raises(OptionError, match="at 40x30; this run has .* at 80x60"):
        build(RunConfig(optimizer=f"sb3:{ppo_run.out}", cameras=1, resolution="80x60", frames=2))
    with pytest.raises(OptionError, match="trained on the 'hand' scene"):
        build(RunConfig(optimizer=f"sb3:{ppo_run.out}", scene="body", sequence="walk", cameras=1, resolution="40x30",
                        frames=2))
    with pytest.raises(OptionError, match="takes no preset"):
        build(RunConfig(optimizer=f"sb3:{ppo_run.out}", preset="paper", cameras=1, resolution="40x30", frames=2))
    with pytest.raises(InputError, match="holds no policy"):
        build(RunConfig(optimizer=f"sb3:{ppo_run.out.parent}", cameras=1, resolution="40x30", frames=2))


def test_a_sweep_refuses_a_policy_trained_for_other_runs_before_any_run(ppo_run, tmp_path):
    from silenv.experiments.sweep import sweep_from_dict

    base = {"optimizer": f"sb3:{ppo_run.out}", "cameras": 1, "resolution": "40x30", "sequence": "flexion"}
    assert sweep_from_dict({"name": "fits", "base": base, "seeds": [0, 1]}, tmp_path)
    for change, message in (({"cameras": 2}, r"trained on cameras \['front'\] at 40x30; this run has \['front', "),
                            ({"resolution": "80x60"}, "at 40x30; this run has .* at 80x60"),
                            ({"scene": "body", "sequence": "walk"}, "trained on the 'hand' scene")):
        with pytest.raises(OptionError, match=r"the run .*" + message):
            sweep_from_dict({"name": "other", "base": {**base, **change}}, tmp_path)


def test_a_policy_runs_in_a_sweep_beside_the_search_methods(ppo_run, tmp_path):
    from silenv.experiments.sweep import run_sweep, sweep_from_dict

    sweep = sweep_from_dict({"base": {**ENV, "frames": 3, "sequence": "flexion"},
                             "grid": {"optimizer": [f"sb3:{ppo_run.out}", "random-search"]}})
    table = list(csv.DictReader(run_sweep(sweep, tmp_path / "s", workers=1, progress=False).open()))
    assert [r["status"] for r in table] == ["done", "done"]
    assert table[0]["axis.optimizer"].startswith("sb3:")


def test_a_policy_sees_the_noisy_targets_the_search_methods_see(ppo_run):
    from silenv.tracking.build import build
    from silenv.tracking.config import RunConfig

    config = RunConfig(optimizer=f"sb3:{ppo_run.out}", cameras=1, resolution="40x30", frames=3, renders_per_frame=10,
                       noise="high", seed=3)
    run = build(config)
    before = [run.sequence.target(i).copy() for i in range(3)]
    run.track()
    assert all(np.array_equal(a, run.sequence.target(i)) for i, a in enumerate(before))
    assert run.sequence.seed == 3


def test_overwrite_keeps_the_old_policy_until_the_new_one_is_written(ppo_run, tmp_path, monkeypatch):
    out = tmp_path / "again"
    shutil.copytree(ppo_run.out, out)
    old = (out / "model.zip").read_bytes()

    def fail(*args, **kwargs):
        raise KeyboardInterrupt  # stopped during training

    monkeypatch.setattr(silenv.learning.training, "vec_env", fail)
    with pytest.raises(KeyboardInterrupt):
        train(out, "ppo", steps=64, env_kwargs=ENV, progress=False, eval_episodes=0, algo_kwargs=PPO, overwrite=True)
    assert (out / "model.zip").read_bytes() == old and (out / "policy.json").exists()
    assert not (out / "monitor").exists() and not (out / "tb").exists()  # the stopped training kept nothing
    load_policy(out)


def test_a_training_stopped_midway_keeps_nothing_of_itself(tmp_path, monkeypatch):
    from stable_baselines3 import PPO as SB3PPO

    def interrupted(self, *args, **kwargs):
        raise KeyboardInterrupt  # Ctrl-C while it learns

    monkeypatch.setattr(SB3PPO, "learn", interrupted)
    with pytest.raises(KeyboardInterrupt):
        train(tmp_path / "new", "ppo", steps=64, env_kwargs=ENV, progress=False, eval_episodes=0, algo_kwargs=PPO)
    assert not (tmp_path / "new").exists()  # the folder it made, gone again with its monitor files
    assert torch.get_num_threads() == TORCH_THREADS


def test_too_many_envs_are_refused_before_any_starts(tmp_path):
    with pytest.raises(OptionError, match=r"--envs \(n_envs\) asks for 1,000 worker processes, more than 256"):
        train(tmp_path / "x", "ppo", steps=64, env_kwargs=ENV, n_envs=1000, progress=False)
    assert not (tmp_path / "x").exists()


def test_bad_curriculum_levels_and_an_empty_out_are_refused_before_any_work(tmp_path, monkeypatch):
    with pytest.raises(OptionError, match="curriculum level 1: run setting 'speed'"):
        make_training_env(curriculum=[{"speed": 1}, {"speed": -1}], **ENV)
    monkeypatch.chdir(tmp_path)
    with pytest.raises(OutputError, match="--out is empty"):
        train("", "ppo", steps=64, env_kwargs=ENV, progress=False, eval_episodes=0)
    assert list(tmp_path.iterdir()) == []


def test_options_the_algorithm_refuses_leave_no_folder(tmp_path):
    for options in ({"n_steps": 0}, {"bogus": 1}, {"learning_rate": "x"}):
        with pytest.raises(OptionError, match="not accepted by PPO"):
            train(tmp_path / "o", "ppo", steps=64, env_kwargs=ENV, progress=False, eval_episodes=0,
                  algo_kwargs=options)
        assert not (tmp_path / "o").exists()


def test_a_rollout_too_big_for_memory_is_refused_before_any_folder(tmp_path):
    with pytest.raises(OptionError, match=r"a rollout of 200,000,000 steps x 1 env\(s\) would take [\d,.]+ GiB, "
                                          r"above silenv's limit .*; give a smaller n_steps in --options"):
        train(tmp_path / "big", "ppo", steps=64, env_kwargs=ENV, progress=False, algo_kwargs={"n_steps": 200_000_000})
    assert not (tmp_path / "big").exists()


def test_a_folder_holding_a_proposal_network_is_refused_even_with_overwrite(tmp_path):
    out = tmp_path / "net"
    out.mkdir()
    (out / "proposal.json").write_text("{}")
    for overwrite in (False, True):
        with pytest.raises(OutputError, match=r"holds a network \(proposal.json\); give another folder"):
            train(out, "ppo", steps=64, env_kwargs=ENV, progress=False, eval_episodes=0, algo_kwargs=PPO,
                  overwrite=overwrite)
    assert sorted(p.name for p in out.iterdir()) == ["proposal.json"]


def test_stopped_during_its_evaluation_a_training_keeps_its_policy_and_says_so(tmp_path, monkeypatch, capsys):
    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt  # Ctrl-C while the policy is evaluated

    monkeypatch.setattr(silenv.learning.training, "evaluate_model", interrupted)
    out = tmp_path / "stopped"
    with pytest.warns(SilenvWarning, match=r"the policy is written \(.*model.zip, .*policy.json\); its "
                                                  r"evaluation was stopped, so no evaluation.json"):
        with pytest.raises(KeyboardInterrupt):
            train(out, "ppo", steps=64, env_kwargs=ENV, progress=True, eval_episodes=1, algo_kwargs=PPO)
    assert "evaluating the policy on 1 held-back episode(s)" in capsys.readouterr().err
    assert not (out / "evaluation.json").exists()
    load_policy(out)


def test_a_rollout_that_is_not_a_finite_number_is_refused_by_the_algorithm_in_one_line(tmp_path):
    with pytest.raises(OptionError, match=r"algo_kwargs \['n_steps'\] not accepted by PPO"):
        train(tmp_path / "inf", "ppo", steps=64, env_kwargs=ENV, progress=False, algo_kwargs={"n_steps": float("inf")})
    assert not (tmp_path / "inf").exists()
