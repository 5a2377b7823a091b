import csv
import json

import gymnasium as gym
import numpy as np
import pytest

import silenv
from silenv.cli import main
from silenv.core.exceptions import InputError, OptionError
from silenv.learning.env import SilhouetteTrackingEnv
from silenv.tracking.build import build
from silenv.tracking.config import RunConfig

SMALL = dict(frames=4, renders_per_frame=60, resolution="80x60")


def test_the_defaults_are_the_main_job():
    c = RunConfig()
    assert (c.scene, c.cameras, c.resolution, c.sequence, c.frames, c.optimizer, c.renders_per_frame) == (
        "hand", 2, "80x60", "flexion", 60, "hierarchical-greedy", 150)


def test_configs_round_trip_through_json_and_name_bad_settings():
    c = RunConfig(scene="body", cameras=["front", "left"], resolution=(160, 120), noise={"boundary": 1},
                  world_shape={"scale": 1.1}, optimizer="pso", optimizer_options={"particles": 8}, seed=4)
    assert c.resolution == "160x120" and c.cameras == ["front", "left"]
    again = RunConfig.from_dict(json.loads(json.dumps(c.to_dict())))
    assert again == c
    with pytest.raises(OptionError, match=r"unknown run setting\(s\) \['budgit'\]; the settings are: scene, "):
        RunConfig.from_dict({"budgit": 3})
    with pytest.raises(OptionError, match="'renders_per_frame' must be a whole number from 1 to 1,000,000"):
        RunConfig(renders_per_frame=0)
    with pytest.raises(OptionError, match="'fps' must be a finite number or null, got nan"):
        RunConfig(fps=float("nan"))
    with pytest.raises(OptionError, match="'cameras' must be 1, 2 or 3"):
        RunConfig(cameras=True)
    with pytest.raises(OptionError, match="resolution 'big' is not of the form WIDTHxHEIGHT"):
        RunConfig(resolution="big")
    with pytest.raises(OptionError, match=r"unknown run setting\(s\) \['shape'\]"):
        c.replace(shape={})


def test_config_files(tmp_path):
    c = RunConfig(sequence="abduction", frames=5)
    (tmp_path / "bare.json").write_text(json.dumps(c.to_dict()))
    (tmp_path / "summary.json").write_text(json.dumps({"mean_iou": 0.9, "config": c.to_dict()}))
    assert RunConfig.from_file(tmp_path / "bare.json") == c == RunConfig.from_file(tmp_path / "summary.json")
    (tmp_path / "bad.json").write_text("{not json")
    with pytest.raises(InputError, match="is not valid JSON"):
        RunConfig.from_file(tmp_path / "bad.json")
    with pytest.raises(InputError, match="cannot read the run configuration"):
        RunConfig.from_file(tmp_path / "missing.json")
    (tmp_path / "list.json").write_text("[1, 2]")
    with pytest.raises(InputError, match="holds no run configuration"):
        RunConfig.from_file(tmp_path / "list.json")


def test_the_model_and_the_world_are_two_models():
    run = build(**SMALL)
    assert run.model.scene is not run.world.scene and run.model.scene.model is not run.world.scene.model
    target = run.sequence.target(0).copy()
    truth = run.sequence.truth(0)
    run.model.scene.set_shape(scale=1.1)  # a model of the wrong size...
    np.testing.assert_array_equal(run.sequence.target(0), target)  # ...leaves the input as it is
    assert np.count_nonzero(run.model.render(truth)) > np.count_nonzero(target)


def test_cached_targets_follow_the_world_s_own_shape():
    run = build(**SMALL)
    before = run.sequence.target(1).copy()
    run.world.scene.set_shape(index=1.3)
    after = run.sequence.target(1)
    np.testing.assert_array_equal(after, run.world.render(run.sequence.truth(1)))
    assert np.count_nonzero(after) > np.count_nonzero(before)


def test_world_and_model_shapes_from_the_config():
    run = build(world_shape={"scale": 1.1}, model_shape={"index": 0.9}, **SMALL)
    assert run.world.scene.shape.values["scale"] == 1.1 and run.model.scene.shape.values["scale"] == 1.0
    assert run.model.scene.shape.values["index"] == 0.9
    result = run.track()
    assert result.summary()["mean_iou"] < 0.99  # the model does not fit the world exactly
    assert result.settings["config"] == run.config.to_dict()


def test_a_run_repeats_from_its_summary(tmp_path, capsys):
    first, again = tmp_path / "first", tmp_path / "again"
    assert main(["track", "--sequence", "abduction", "--frames", "6", "--budget", "60", "--noise", "low",
                 "--init-noise", "1.5", "--seed", "3", "--options", '{"refine": true}', "--no-video", "--quiet",
                 "--out", str(first)]) == 0
    assert main(["track", "--config", str(first / "summary.json"), "--no-video", "--quiet", "--out", str(again)]) == 0
    a, b = (json.loads((d / "summary.json").read_text()) for d in (first, again))
    assert a["config"] == b["config"] and a["config"]["optimizer_options"] == {"refine": True}
    rows = [[{k: v for k, v in r.items() if k != "seconds"} for r in csv.DictReader((d / "metrics.csv").open())]
            for d in (first, again)]
    assert rows[0] == rows[1] and len(rows[0]) == 6  # the same poses, errors and renders, frame by frame
    assert main(["track", "--config", str(first / "summary.json"), "--frames", "2", "--no-video", "--quiet",
                 "--out", str(tmp_path / "shorter")]) == 0  # a flag given overrides the saved setting
    assert json.loads((tmp_path / "shorter" / "summary.json").read_text())["frames"] == 2


def test_gym_make_takes_run_settings_and_a_config():
    env = gym.make("silenv/HandTracking-v0", config=RunConfig(cameras=3, sequence="abduction", frames=3),
                   renders_per_frame=20)
    assert env.unwrapped.config.cameras == 3 and env.unwrapped.renders_per_frame == 20
    assert env.unwrapped.sequence.name == "abduction"
    with pytest.raises(OptionError, match=r"unknown run setting\(s\) \['budget'\]"):
        gym.make("silenv/HandTracking-v0", budget=3)


def test_joint_error_poses_the_truth_on_the_world_s_geometry():
    matched = build(frames=2, renders_per_frame=60).track().summary()["mean_joint_error_mm"]
    bigger_world = build(frames=2, renders_per_frame=60, world_shape={"scale": 1.2}).track()
    assert matched < 2 and bigger_world.summary()["mean_joint_error_mm"] > 15  # a model 20 % too small shows


def test_the_env_refuses_settings_it_would_ignore():
    run = build(**SMALL)
    with pytest.raises(OptionError, match=r"setting\(s\) \['noise', 'world_shape'\] would be ignored"):
        SilhouetteTrackingEnv(sequence=run.sequence, noise="low", world_shape={"scale": 1.1})
    with pytest.raises(OptionError, match=r"setting\(s\) \['model_shape'\] would be ignored"):
        SilhouetteTrackingEnv(renderer=run.model, model_shape={"scale": 1.1}, frames=2)
    env = SilhouetteTrackingEnv(sequence=run.sequence, model_shape={"scale": 0.9})
    assert env.scene.shape.values["scale"] == 0.9 and run.world.scene.shape.values["scale"] == 1.0


def test_configs_hash_by_value_and_store_files_as_absolute_paths(tmp_path, monkeypatch):
    assert hash(RunConfig(frames=3)) == hash(RunConfig(frames=3)) and len({RunConfig(), RunConfig(seed=1)}) == 2
    scene = silenv.load_scene("hand", cameras=2)
    scene.cameras.save(tmp_path / "rig.yaml")
    monkeypatch.chdir(tmp_path)
    config = RunConfig(cameras="rig.yaml")
    assert config.cameras == str(tmp_path / "rig.yaml")  # repeats from another folder
    (tmp_path / "old_summary.json").write_text(json.dumps({"mean_iou": 0.9, "frames": 3}))
    with pytest.raises(InputError, match="a run summary without the run's settings"):
        RunConfig.from_file(tmp_path / "old_summary.json")
