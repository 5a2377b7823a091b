"""Automatic initialisation: start pose and shape found from the first frame."""

import json

import numpy as np
import pytest

from silenv.cli import main
from silenv.core.exceptions import InputError, OptionError
from silenv.input.sequences import SyntheticSequence
from silenv.tracking.build import build, build_model, build_world
from silenv.tracking.config import RunConfig
from silenv.tracking.initialise import GUESS_GRID_DEG, GUESS_YAW_DEG, _Fit, initialise, rotation_grid


def _world_and_model(scene: str, world_scale: float):
    config = RunConfig(scene=scene, sequence="static", cameras=2, world_shape={"scale": world_scale})
    world, _ = build_world(config)
    return world, build_model(config)


@pytest.mark.parametrize("scene, scale, offsets", [
    ("hand", 0.88, {"root_tx": 0.03, "root_ty": -0.02, "root_tz": 0.02, "root_rz": 25, "root_rx": -20,
                    "index_abd": 8, "little_abd": -10}),
    ("body", 0.87, {"root_tx": -0.15, "root_ty": 0.1, "root_rz": -25, "root_rx": 10}),
], ids=["hand", "body"])
def test_a_model_12_percent_off_recovers_scale_and_a_start_offset(scene, scale, offsets):
    world, model = _world_and_model(scene, scale)
    space = world.scene.pose_space
    truth = space.offset(offsets)
    fit = initialise(model, SyntheticSequence(world, truth[None]).target(0), renders=6000)
    assert fit.shape["scale"] == pytest.approx(scale, rel=0.03)
    assert model.scene.shape.values == fit.shape  # the model keeps the fitted shape
    error = space.difference(fit.pose, truth)
    root = space.levels[0]
    translation, rotation = root[~space.is_rotation[root]], root[space.is_rotation[root]]
    assert np.abs(error[translation]).max() < 0.01  # m: offsets of 3-18 cm found within 1 cm
    assert np.degrees(np.abs(error[rotation]).max()) < 5  # offsets of 10-25 deg found within 5 deg
    assert fit.iou > 0.95
    assert 0 < fit.renders <= 6000 + len(root) + 1  # a stage may finish its last probe batch
    assert [s["stage"] for s in fit.stages][:2] == ["centre", "orient"]


def test_initialisation_is_deterministic_and_pose_only_keeps_the_shape():
    world, model = _world_and_model("hand", 1.0)
    space = world.scene.pose_space
    target = SyntheticSequence(world, space.offset({"root_tx": 0.02, "root_rz": 15})[None]).target(0)
    model.scene.set_shape(scale=0.9)
    first = initialise(model, target, fit_shape=False, renders=1500, seed=3)
    again = initialise(model, target, fit_shape=False, renders=1500, seed=3)
    np.testing.assert_array_equal(first.pose, again.pose)
    assert first.shape == {**{name: 1.0 for name in model.scene.shape.names}, "scale": 0.9}  # kept as it was
    assert first.renders <= 1500 + 7


def test_bad_initialisation_input_is_refused_with_the_reason():
    world, model = _world_and_model("hand", 1.0)
    empty = np.zeros(model.image_shape, dtype=bool)
    with pytest.raises(InputError, match="empty in every camera"):
        initialise(model, empty)
    with pytest.raises(InputError, match=r"shape \(1, 60, 80\).*\(2, 60, 80\)"):
        initialise(model, empty[:1])
    target = SyntheticSequence(world, world.scene.pose_space.default[None]).target(0)
    with pytest.raises(OptionError, match="renders must be a whole number"):
        initialise(model, target, renders=0)
    with pytest.raises(OptionError, match="shape_range"):
        initialise(model, target, shape_range=(1.1, 1.4))


def test_rotation_grid_is_every_combination():
    grid = rotation_grid([(-30.0, 0.0, 30.0), (0.0, 90.0)])
    assert grid.shape == (6, 2)
    assert {tuple(np.round(np.degrees(row))) for row in grid} == {(a, b) for a in (-30, 0, 30) for b in (0, 90)}


def test_track_init_auto_fits_a_model_made_13_percent_small(tmp_path):
    out = tmp_path / "run"
    assert main(["track", "--model-shape", '{"scale": 0.87}', "--init", "auto", "--frames", "8", "--no-video",
                 "--quiet", "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["init_shape"]["scale"] == pytest.approx(1.0, rel=0.03)  # the world's own scale
    assert summary["init_iou"] > 0.95 and summary["init_renders"] <= 6000 + 7
    assert summary["config"]["init"] == "auto" and summary["mean_iou"] > 0.9


def test_init_default_starts_at_the_default_pose_and_truth_at_the_true_one():
    run = build(RunConfig(sequence="abduction", frames=3, init="default"))
    pose, fit = run.start_pose()
    assert fit is None
    np.testing.assert_array_equal(pose, run.model.scene.pose_space.default)
    noisy = build(RunConfig(sequence="abduction", frames=3, init="default", init_noise=2.0, seed=1))
    again = build(RunConfig(sequence="abduction", frames=3, init="default", init_noise=2.0, seed=1))
    np.testing.assert_array_equal(noisy.start_pose()[0], again.start_pose()[0])  # drawn from the run's seed
    assert np.any(noisy.start_pose()[0] != noisy.model.scene.pose_space.default)
    truth_run = build(RunConfig(sequence="abduction", frames=3))
    np.testing.assert_array_equal(truth_run.start_pose()[0], truth_run.sequence.truth(0))
    with pytest.raises(OptionError, match="run setting 'init' must be one of truth, default, auto, auto-pose"):
        RunConfig(init="guess")


def test_an_interrupted_initialisation_leaves_the_shape_it_found(monkeypatch):
    world, model = _world_and_model("hand", 0.9)
    target = SyntheticSequence(world, world.scene.pose_space.default[None]).target(0)
    calls = {"n": 0}
    count = model.count_valid  # what the objective calls

    def interrupting(*args, **kwargs):
        calls["n"] += 1
        if calls["n"] > 300:
            raise KeyboardInterrupt
        return count(*args, **kwargs)

    monkeypatch.setattr(model, "count_valid", interrupting)
    with pytest.raises(KeyboardInterrupt):
        initialise(model, target)
    assert model.scene.shape.values == {name: 1.0 for name in model.scene.shape.names}


def test_env_episodes_with_init_auto_start_alike_from_the_configured_shape():
    import gymnasium as gym

    env = gym.make("silenv/HandTracking-v0", cameras=2, sequence="abduction", frames=3, init="auto",
                   init_renders=800, model_shape={"scale": 0.9})
    first = env.reset(seed=1)[1]["pose"]
    shape = dict(env.unwrapped.scene.shape.values)
    second = env.reset(seed=1)[1]["pose"]
    np.testing.assert_array_equal(first, second)
    assert env.unwrapped.scene.shape.values == shape and shape["scale"] != 0.9


def test_env_init_auto_pose_keeps_the_shape_of_the_model_it_was_given():
    import gymnasium as gym

    from silenv.learning.env import SilhouetteTrackingEnv

    world, _ = _world_and_model("hand", 1.2)
    model = build_model(RunConfig(cameras=2, model_shape={"scale": 1.2}))
    sequence = SyntheticSequence(world, world.scene.pose_space.offset({"root_rz": 10})[None].repeat(3, axis=0))
    env: SilhouetteTrackingEnv = gym.make("silenv/HandTracking-v0", sequence=sequence, renderer=model,
                                          init="auto-pose", init_renders=600).unwrapped
    _, info = env.reset(seed=0)
    assert model.scene.shape.values["scale"] == 1.2 and info["iou"] > 0.9


def test_a_first_guess_moves_the_grids_best_poses_its_proposals_re_centred_and_scored_each_round():
    world, model = _world_and_model("hand", 1.0)
    space = world.scene.pose_space
    truth = space.offset({"root_tx": 0.02, "root_rz": 25, "root_rx": -20})
    target = SyntheticSequence(world, truth[None]).target(0)
    seen = []

    def oracle(target_images, model_images, pose):  # the true rotations, with the translation off
        seen.append((target_images.shape, model_images.shape, pose.shape))
        guess = truth.copy()
        guess[0] += 0.01
        return guess

    fit = initialise(model, target, fit_shape=False, renders=1500, first_guess=oracle, guess_rounds=2)
    assert [s["stage"] for s in fit.stages][:2] == ["centre", "orient"]
    assert len(seen) == 2 * (1 + 8) and seen[0] == ((2, 60, 80), (2, 60, 80), (space.n_dof,))  # start + best 8
    error = space.difference(fit.pose, truth)
    assert np.abs(error[:3]).max() < 0.004 and np.degrees(np.abs(error[3:6]).max()) < 2  # re-centred, refined
    assert fit.iou > 0.97 and fit.renders <= 1500 + 7
    grid = initialise(model, target, fit_shape=False, renders=6000)
    assert fit.stages[1]["renders"] < grid.stages[1]["renders"] / 2  # moved by the guess, not searched
    # a proposal worse every round is not kept: the pose moved is the one given, with its error
    start = _Fit(model, target, 200, 0, False, (0.7, 1.4))
    x = start.joint(space.clip(space.default))
    error = float(start.errors(x)[0])
    root = space.levels[0]
    kept, kept_error = start.guess(x, error, lambda t, m, p: p + 1.0, 3, root[~space.is_rotation[root]], False)
    # rounds were spent: each re-centres by one Gauss-Newton step (4 renders) and scores (1)
    assert kept is x and kept_error == error and 3 < start.renders - 1 <= 3 * (4 + 1)
    with pytest.raises(OptionError, match="guess_rounds must be a whole number of at least 1"):
        initialise(model, target, first_guess=oracle, guess_rounds=0)


def test_with_a_first_guess_the_grid_is_coarser_four_poses_are_searched_and_restarts_wait(monkeypatch):
    """A learned guess starts from the 60-degree grid, four of its poses are searched over the root (150 renders
    each), and the two kept share every render left: restarts take only what their searches leave."""
    world, model = _world_and_model("hand", 0.9)
    space = world.scene.pose_space
    truth = space.offset({"root_tx": 0.02, "root_rz": 25, "root_rx": -20, "index_abd": 8})
    target = SyntheticSequence(world, truth[None]).target(0)
    seen, searched = [], []
    refine = _Fit.refine

    def spy(self, x, dims, renders):
        searched.append((len(dims), renders))
        return refine(self, x, dims, renders)

    monkeypatch.setattr(_Fit, "refine", spy)
    fit = initialise(model, target, renders=2000, guess_rounds=1,
                     first_guess=lambda t, m, pose: (seen.append(pose.copy()), pose)[1])  # moves nothing
    offsets = np.degrees(np.array(seen)[1:, 3:6])  # the grid's best 8, after the start
    assert len(offsets) == 8
    assert np.isin(np.round(offsets[:, :2]), GUESS_GRID_DEG).all()
    assert np.isin(np.round(offsets[:, 2]), GUESS_YAW_DEG).all()
    root = len(space.levels[0]) + 1  # and the global scale
    assert searched[:4] == [(root, 150)] * 4 and searched[4][0] > root
    centre, orient, *rest = fit.stages
    assert (centre["stage"], orient["stage"]) == ("centre", "orient")
    # the coarse grid (a centroid shift and a score each), 9 poses' round, 4 root searches (each may end its batch)
    assert orient["renders"] <= 2 * 54 + 4 + 9 * (1 + 5) + 4 * (150 + 4)
    left = 2000 - centre["renders"] - orient["renders"]  # under 1,200: the kept orientations take them all
    assert left < 1200 and sum(s["renders"] for s in rest if s["stage"] != "restart") >= left - 2
    assert 2000 <= fit.renders <= 2007


def test_init_guess_is_checked_and_needs_init_auto(capsys):
    with pytest.raises(OptionError, match="'init_guess' must be null unless init is auto or auto-pose"):
        RunConfig(init_guess="learned:nets/hand")
    with pytest.raises(OptionError, match=r"KIND:ARGUMENT of an installed first-guess plug-in \(learned:FOLDER\)"):
        RunConfig(init="auto", init_guess="grid")
    with pytest.raises(SystemExit):
        main(["track", "--init", "auto", "--init-guess", "learned:/nowhere", "--quiet", "--no-video", "--frames", "2"])
    assert "/nowhere holds no proposal network (no proposal.json)" in capsys.readouterr().err
