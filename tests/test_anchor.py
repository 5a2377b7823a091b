"""Anchors (issue 21): a frame's Gaussian prior on the pose adds its exact cost to every error the searches rank by;
the pose network (silenv.learning.anchor) learns where the root is from the target silhouettes, saves and reloads
to the same guesses, and ``learned:FOLDER`` anchors each frame through both doors and ``silenv train --algo pose``."""

import argparse
import json

import numpy as np
import pytest
import torch
from doors import assert_same_through_both_doors

import silenv
from silenv.cli.train import add_train_parser
from silenv.core.exceptions import InputError, OptionError, SilenvWarning
from silenv.learning.anchor import (
    AnchorModel,
    centred,
    crop_window,
    default_search,
    moments,
    motion_poses,
    train_anchor,
)
from silenv.learning.proposal import load_proposal
from silenv.learning.proposal_tracking import ProposalTracker
from silenv.tracking.objective import Anchor, Objective
from silenv.tracking.session import TrackingSession


@pytest.fixture(scope="module")
def hand1():
    return silenv.make_renderer(silenv.load_scene("hand", cameras=1), resolution=(40, 30), threads=1)


@pytest.fixture(scope="module")
def root_net(tmp_path_factory):
    """A pose network of the hand's root (1 camera, 40x30): about 10 s on one core."""
    out = tmp_path_factory.mktemp("anchor") / "net"
    return train_anchor(out, cameras=1, resolution="40x30", steps=200, batch=32, motions=20, levels=1, threads=1,
                        progress=False)


def test_an_anchor_costs_its_weight_times_the_squared_distance_in_spreads():
    anchor = Anchor(np.array([0.0, 1.0, 5.0]), np.array([1.0, 0.5, np.inf]), 2.0)
    poses = np.array([[0.0, 1.0, 0.0], [1.0, 2.0, -30.0]])
    np.testing.assert_allclose(anchor.cost(poses), [0.0, 2.0 * (1.0 + 4.0)])  # no pull on the DOF of infinite spread
    robust = anchor._replace(tail=4.0)  # each z ** 2 becomes 4 log(1 + z ** 2 / 4): alike near the guess, then fading
    np.testing.assert_allclose(robust.cost(poses), [0.0, 2.0 * 4.0 * (np.log(1.25) + np.log(2.0))])
    far = np.array([[10.0, 1.0, 0.0], [20.0, 1.0, 0.0]])  # 10 and 20 spreads off
    assert np.diff(robust.cost(far))[0] < 0.05 * np.diff(anchor.cost(far))[0]  # far off, the guess pulls little
    for bad, match in [(Anchor(np.zeros(2), np.ones(3)), r"shape \(3,\); got \(2,\) and \(3,\)"),
                       (Anchor(np.zeros(3), np.array([1.0, 0.0, 1.0])), "spread positive"),
                       (Anchor(np.array([0.0, np.nan, 0.0]), np.ones(3)), "mean must be finite"),
                       (Anchor(np.zeros(3), np.ones(3), -1.0), "weight must be a finite number of at least 0"),
                       (Anchor(np.zeros(3), np.ones(3), 1.0, 0.0), "tail must be a positive number or inf")]:
        with pytest.raises(OptionError, match=match):
            bad.checked(3)


def test_the_objective_ranks_by_pixels_plus_the_anchor_and_keeps_the_pixels_apart(hand1):
    space = hand1.scene.pose_space
    truth = space.default.copy()
    target = hand1.render(truth)
    poses = np.stack([truth, truth + 3 * space.steps * (np.arange(space.n_dof) == 0)])
    plain = Objective(hand1, "xor", None)
    plain.set_target(target)
    pixels = plain.evaluate(poses)
    anchor = Anchor(poses[1], np.full(space.n_dof, 2.0 * space.steps[0]), 100.0)  # pulls towards the second pose
    anchored = Objective(hand1, "xor", None)
    anchored.set_target(target, anchor=anchor)
    errors = anchored.evaluate(poses)
    np.testing.assert_allclose(errors, pixels + anchor.cost(poses))
    assert errors[0] > errors[1] and pixels[0] < pixels[1]  # the anchor outweighs the pixels: the second is best
    np.testing.assert_array_equal(anchored.best_pose, poses[1])
    assert anchored.pixel_error(poses[1]) == pixels[1] and anchored.iou(truth) == 1.0
    by_chain, split = anchored.evaluate_affordable_by_chain(poses)
    np.testing.assert_allclose(by_chain, errors)
    np.testing.assert_array_equal(split.sum(axis=1), pixels)  # the split counts pixels: the anchor is in no column
    anchored.set_target(target, anchor=anchor._replace(weight=0.0))
    np.testing.assert_allclose(anchored.evaluate(poses), pixels)
    anchored.set_target(target)  # the next frame without one
    assert anchored.anchor is None


def test_the_session_anchors_each_frame_it_shows_from_that_frames_target(hand1):
    sequence = silenv.make_sequence("random", hand1, frames=3, seed=2)
    session = TrackingSession(sequence, hand1, 20)
    space = hand1.scene.pose_space
    seen = []

    def anchors(target):
        seen.append(target.copy())
        return Anchor(space.default, np.full(space.n_dof, np.inf))

    session.anchors = anchors
    session.start(space.default)
    while not session.done:
        assert session.objective.anchor is not None
        session.advance()
    assert len(seen) == 3
    for frame, target in enumerate(seen):
        np.testing.assert_array_equal(target, sequence.target(frame))


def test_moments_of_a_rectangle_and_of_an_empty_image():
    masks = np.zeros((2, 2, 60, 80), dtype=bool)
    masks[0, 0, 10:20, 20:40] = True  # 10 rows, 20 columns
    out = moments(masks, chunk=1).reshape(2, 2, 6)
    area, cx, cy, sx, sy, sxy = out[0, 0]
    assert area == pytest.approx(200 / 4800)
    assert cx == pytest.approx(30 / 80 - 0.5) and cy == pytest.approx(15 / 60 - 0.5)
    assert sx == pytest.approx(np.sqrt((20 ** 2 - 1) / 12) / 80, rel=1e-4)  # a uniform run of 20 pixels
    assert sy == pytest.approx(np.sqrt((10 ** 2 - 1) / 12) / 60, rel=1e-4)
    assert sxy == pytest.approx(0.0, abs=1e-6)
    np.testing.assert_array_equal(out[0, 1], 0.0)
    np.testing.assert_array_equal(out[1], 0.0)


def test_a_silhouette_is_cut_to_a_window_about_its_centroid():
    masks = np.zeros((2, 2, 6, 8), dtype=bool)
    masks[0, 0, 1:3, 5:7] = True  # a 2x2 block: centroid (1.5, 5.5), rounded to even (2, 6)
    masks[0, 1, 0, 0] = True  # a corner pixel: the window leaves the image
    out = centred(masks, (4, 4))
    assert out.shape == (2, 2, 4, 4) and out.dtype == bool
    np.testing.assert_array_equal(out[0, 0], masks[0, 0, 0:4, 4:8])  # rows 2 - 2 to 2 + 1, columns 6 - 2 to 6 + 1
    expected = np.zeros((4, 4), dtype=bool)
    expected[2, 2] = True  # the pixel at the window's centre, the rest outside the image
    np.testing.assert_array_equal(out[0, 1], expected)
    assert not out[1].any()  # an empty silhouette: an empty window
    np.testing.assert_array_equal(centred(masks, (4, 4), chunk=1), out)  # by chunks, the same
    # a block of 3 rows and 5 columns about its centroid: 1 row above, 2 below (its own row counts below), 2 left,
    # 3 right: a window twice that, rounded up to a multiple of 8 and at most the image
    block = np.zeros((1, 1, 30, 40), dtype=bool)
    block[0, 0, 2:5, 10:15] = True
    assert crop_window(block) == (8, 8)
    block[:] = False
    block[0, 0, 2:10, 10:14] = True  # 8 rows (centroid row 6: 4 above, 4 below) and 4 columns: an exact fit
    assert crop_window(block) == (8, 8)
    np.testing.assert_array_equal(centred(block, (8, 8))[0, 0], block[0, 0, 2:10, 8:16])
    assert crop_window(np.zeros((1, 1, 30, 40), dtype=bool)) == (30, 40)  # nothing seen: the whole image
    assert crop_window(np.ones((1, 1, 30, 40), dtype=bool)) == (30, 40)


def test_a_tiny_training_learns_where_the_root_is_and_reloads_to_the_same_guesses(root_net, hand1):
    ev = root_net.evaluation
    # the DOF that 200 small batches learn first from the silhouettes about their centroids, the rotation about
    # the hand's long axis: measured 0.67 of the motions' own spread (the other root DOFs 0.83-1.05)
    assert ev["error_steps"]["root_ry"] < 0.8 * ev["motion_spread_steps"]["root_ry"]
    assert root_net.settings["anchor"] == {"dofs": list(hand1.scene.pose_space.names[:6]), "weight": 3.0, "tail": 4.0,
                                           "levels": 1}
    assert {p.name for p in root_net.out.iterdir()} == {"proposal.pt", "proposal.json", "learning_curve.csv",
                                                        "learning_curve.png"}
    poses = motion_poses(hand1.scene, 5, 1, 4)
    masks = hand1.render(poses)
    loaded = load_proposal(root_net.out, hand1)
    assert isinstance(loaded, AnchorModel)
    # saved in half precision, to which the training rounded its weights before its evaluation: the same guesses
    np.testing.assert_array_equal(loaded.guess(masks)[0], root_net.model.guess(masks)[0])
    window = root_net.settings["architecture"]["window"]  # the network reads each silhouette about its centroid
    assert loaded.window == tuple(window) and root_net.settings["architecture"]["grid"] == [-(-window[0] // 16),
                                                                                          -(-window[1] // 16)]
    with torch.no_grad():
        mean, _ = loaded.net(torch.from_numpy(centred(masks, window).astype(np.float32)),
                             torch.from_numpy(moments(masks)))
    np.testing.assert_allclose(loaded.guess(masks)[0], mean.numpy() * loaded._scale + loaded._default, rtol=1e-6)
    anchor = loaded.anchor(masks[0])
    assert np.isfinite(anchor.spread[:6]).all() and np.isinf(anchor.spread[6:]).all()
    assert anchor.weight == 3.0 and anchor.tail == 4.0


def test_a_pose_network_searches_with_the_chains_preset_only_where_it_anchors_no_leaf_chain(hand1):
    body = silenv.load_scene("body").pose_space
    root_and_trunk = np.concatenate(body.levels[:2])
    assert default_search(body, root_and_trunk) == ("hierarchical-greedy", "chains")
    hand = hand1.scene.pose_space
    assert default_search(hand, hand.levels[0]) == ("hierarchical-greedy", "chains")  # the root alone
    # the hand's second level is the fingers' first DOFs: the anchor's cost is in no finger's pixels
    assert default_search(hand, np.concatenate(hand.levels[:2])) == ("hierarchical-greedy", None)


def test_a_seeded_training_repeats(tmp_path, hand1):
    with pytest.warns(SilenvWarning, match="guesses the anchored DOFs worse than the default pose"):  # 5 steps
        runs = [train_anchor(tmp_path / name, cameras=1, resolution="40x30", steps=5, batch=8, motions=2, threads=1,
                             progress=False, seed=3) for name in ("a", "b")]
    masks = hand1.render(motion_poses(hand1.scene, 5, 1, 3))
    np.testing.assert_array_equal(runs[0].model.guess(masks)[0], runs[1].model.guess(masks)[0])
    assert runs[0].settings["losses"] == runs[1].settings["losses"]
    with pytest.warns(SilenvWarning, match="guesses the anchored DOFs worse"):
        whole = train_anchor(tmp_path / "c", cameras=1, resolution="40x30", steps=5, batch=8, motions=2, threads=1,
                             progress=False, seed=3, crop=False)
    assert whole.settings["architecture"]["window"] is None and whole.model.window is None
    assert whole.settings["architecture"]["grid"] == [2, 3]  # the whole 30x40 image, after four halvings


def test_bad_training_settings_are_refused_before_any_folder(tmp_path):
    for kwargs, match in [({"levels": 9}, "levels must be from 1 to 3"), ({"weight": 0}, "weight must be a positive"),
                          ({"tail": -1}, "tail must be a positive number, or inf"),
                          ({"crop": "yes"}, "crop must be true or false"),
                          ({"motions": 0}, "motions must be a whole number of at least 1"),
                          ({"motions": 10**9}, "would take .* GiB.*train on fewer motions")]:
        with pytest.raises(OptionError, match=match):
            train_anchor(tmp_path / "x", cameras=1, resolution="40x30", steps=2, progress=False, **kwargs)
    assert not (tmp_path / "x").exists()


def test_learned_anchors_every_frame_within_its_budget_and_repeats(root_net, hand1):
    sequence = silenv.make_sequence("random", hand1, frames=4, seed=3)
    tracker = ProposalTracker(hand1, f"learned:{root_net.out}", renders_per_frame=45, seed=1)
    result = tracker.run(sequence, init_noise=2.0)
    assert max(result.renders) <= 45 and tracker.iterations == 0 and tracker.search.optimizer.preset_name == "chains"
    for record in result.records:  # the recorded error is the pixels plus the best pose's anchor cost
        anchor = tracker.proposal.anchor(sequence.target(record.frame))  # the weights as loaded
        assert record.error == pytest.approx(record.pixel_error + anchor.cost(record.pose[None])[0])
    again = ProposalTracker(hand1, f"learned:{root_net.out}", renders_per_frame=45, seed=1).run(sequence,
                                                                                                init_noise=2.0)
    np.testing.assert_array_equal(result.poses, again.poses)


def test_learned_anchors_visit_the_same_poses_through_both_doors(root_net):
    from silenv.learning.env import SilhouetteTrackingEnv
    from silenv.learning.proposal_tracking import ProposalPolicy

    env = SilhouetteTrackingEnv(resolution="40x30", cameras=1, sequence="random", frames=4, init_noise=2.0,
                                renders_per_frame=45, error="xor", seed=3)
    name = f"learned:{root_net.out}"
    policy = ProposalPolicy(env, name, seed=1)  # before reset: the episode's first frame is anchored too
    tracker = ProposalTracker(env.renderer, name, renders_per_frame=45, seed=1)
    for _ in range(2):
        assert_same_through_both_doors(env, policy, tracker, 45)
    assert env.session.objective.anchor is not None


def test_the_command_line_trains_a_pose_network_and_refuses_what_it_does_not_take(tmp_path, capsys):
    parser = argparse.ArgumentParser(prog="silenv")
    add_train_parser(parser.add_subparsers(dest="command", required=True))
    out = tmp_path / "cli"
    base = ["train", "--algo", "pose", "--cameras", "1", "--resolution", "40x30", "--out", str(out), "--quiet"]
    args = parser.parse_args([*base, "--steps", "3", "--options", '{"motions": 2, "batch": 8, "threads": 1}'])
    with pytest.warns(SilenvWarning, match="worse than the default pose"):  # 3 steps learn nothing
        assert args.func(args) == 0
    printed = capsys.readouterr().out
    assert "trained the pose network for 3 steps of 8 poses of 2 random motions" in printed
    assert "mean absolute error of the anchored DOFs (root_tx, root_ty" in printed
    assert json.loads((out / "proposal.json").read_text())["architecture"]["class"] == "PoseNet"
    for extra, match in [(["--options", '{"spread": 2}'], r"--options \['spread'\] not taken by --algo pose"),
                         (["--envs", "2"], "--envs set an RL training; --algo pose takes"),
                         (["--overwrite", "--env", '{"frames": 3}'], "--env sets the RL env; --algo pose")]:
        args = parser.parse_args([*base, *extra])
        with pytest.raises(OptionError, match=match):
            args.func(args)


def test_the_shipped_body_network_anchors_the_root_and_trunk_and_tracks_better_than_the_greedy_search():
    from silenv.tracking.build import build

    settings = {"scene": "body", "cameras": 3, "resolution": "80x60", "renders_per_frame": 60, "sequence": "random",
                "frames": 20, "seed": 10, "threads": 1}
    run = build(optimizer="learned:body", **settings)
    model = run.tracker.proposal
    assert isinstance(model, AnchorModel) and model.tail == 4.0 and model.settings["anchor"]["dofs"] == [
        "root_tx", "root_ty", "root_tz", "root_rx", "root_ry", "root_rz", "trunk_flex", "trunk_lat", "trunk_rot"]
    learned = run.track().summary()
    greedy = build(optimizer="hierarchical-greedy", **settings).track().summary()
    assert learned["mean_renders_used"] <= 60 and learned["refine_optimizer"] == "hierarchical-greedy"
    assert learned["preset"] == "chains" and model.window == (56, 48)
    # measured 15.5 mm against 19.7, IoU 0.936 against 0.919 (README: 0.71x over seeds 10-39 of 60 frames)
    assert learned["mean_joint_error_mm"] < 0.85 * greedy["mean_joint_error_mm"]
    assert learned["mean_iou"] > greedy["mean_iou"]


def test_as_a_first_guess_a_pose_network_sets_the_anchored_dofs_to_its_guess(root_net, hand1):
    from silenv.learning.proposal import LearnedGuess

    space = hand1.scene.pose_space
    pose = space.default + space.steps  # every DOF a step off the default
    target = hand1.render(motion_poses(hand1.scene, 7, 1, 1))[0]
    moved = LearnedGuess(hand1, str(root_net.out))(target, hand1.render(pose), pose)
    guess = load_proposal(root_net.out, hand1).guess(target[None])[0][0]
    np.testing.assert_allclose(moved[:6], space.clip(guess[None])[0][:6])  # the root, its anchored level
    np.testing.assert_array_equal(moved[6:], pose[6:])  # the rest as it was


def test_a_frame_with_an_empty_camera_is_left_to_the_silhouettes(root_net, hand1):
    target = hand1.render(motion_poses(hand1.scene, 7, 1, 1))[0]
    assert root_net.model.anchor(target) is not None
    assert root_net.model.anchor(np.zeros_like(target)) is None  # a view the network never saw


def test_a_pose_network_is_refused_under_another_error_measure(root_net, hand1):
    from silenv.learning.env import SilhouetteTrackingEnv
    from silenv.learning.proposal_tracking import ProposalPolicy

    with pytest.raises(OptionError, match=r"weight in pixels; this run's error is 'iou', not a count of them"):
        ProposalTracker(hand1, f"learned:{root_net.out}", renders_per_frame=45, error="iou")
    env = SilhouetteTrackingEnv(resolution="40x30", cameras=1, frames=2, error="chamfer")
    listeners = len(env.session._listeners)
    with pytest.raises(OptionError, match="this run's error is 'chamfer'"):
        ProposalPolicy(env, f"learned:{root_net.out}")
    assert len(env.session._listeners) == listeners  # refused before its search listened to the session
    objective = Objective(hand1, "iou", None)
    with pytest.raises(OptionError, match="error measure 'iou' is not a count of them"):
        objective.set_target(hand1.render(hand1.scene.pose_space.default),
                             anchor=Anchor(np.zeros(21), np.ones(21)))


def test_under_the_normalized_error_an_anchor_costs_its_pixels_over_the_targets_area(hand1):
    space = hand1.scene.pose_space
    target = hand1.render(space.default)
    pose = space.default[None] + space.steps
    anchor = Anchor(space.default, np.full(space.n_dof, np.inf), 4.0)._replace(spread=np.where(
        np.arange(space.n_dof) == 0, space.steps[0], np.inf))  # one step off on root_tx: 4 pixels
    plain, anchored = Objective(hand1, "normalized", None), Objective(hand1, "normalized", None)
    plain.set_target(target)
    anchored.set_target(target, anchor=anchor)
    assert anchored.evaluate(pose) == pytest.approx(plain.evaluate(pose) + 4.0 / target.sum())


def test_the_env_is_anchored_only_while_a_pose_networks_policy_plays_it(root_net):
    import gc

    from silenv.learning.env import SilhouetteTrackingEnv
    from silenv.learning.policies import OptimizerPolicy
    from silenv.learning.proposal_tracking import ProposalPolicy

    env = SilhouetteTrackingEnv(resolution="40x30", cameras=1, frames=2, renders_per_frame=45)
    policy = ProposalPolicy(env, f"learned:{root_net.out}")
    env.reset(seed=0)
    assert env.session.objective.anchor is not None
    del policy
    gc.collect()
    env.reset(seed=0)
    assert env.session.anchors is None and env.session.objective.anchor is None  # it lapsed with the policy
    with pytest.warns(SilenvWarning, match=r"frame 0 is shown already and is not anchored.*before env.reset\(\)"):
        policy = ProposalPolicy(env, f"learned:{root_net.out}")
    OptimizerPolicy(env, "hierarchical-greedy")  # a search played on the env ranks by the silhouettes alone
    env.reset(seed=0)
    assert env.session.objective.anchor is None and policy.proposal.iterations == 0


def test_a_network_of_an_unknown_class_or_search_is_refused(root_net, hand1, tmp_path):
    from silenv.learning.proposal_tracking import parse_learned

    settings = json.loads((root_net.out / "proposal.json").read_text())
    for change, match in [({"architecture": {**settings["architecture"], "class": "Other"}}, "ProposalNet or PoseNet"),
                          ({"architecture": {**settings["architecture"], "window": [0, 8]}},
                           r"window must be null or \[height, width\] in pixels"),
                          ({"architecture": {**settings["architecture"], "window": [100, 8]}},
                           r"window, 100x8 pixels, is larger than the images, 30x40"),
                          ({"search": "greedy"}, r"its search must be \[OPTIMIZER, PRESET or null\]")]:
        folder = tmp_path / str(len(list(tmp_path.iterdir())))
        folder.mkdir()
        (folder / "proposal.pt").write_bytes((root_net.out / "proposal.pt").read_bytes())
        (folder / "proposal.json").write_text(json.dumps({**settings, **change}))
        with pytest.raises(InputError, match=match):
            load_proposal(folder, hand1) if "architecture" in change else parse_learned(f"learned:{folder}")


def test_a_diverged_training_writes_nothing_and_bad_anchor_settings_are_named(root_net, hand1, tmp_path):
    from silenv.learning.proposal_tracking import parse_learned

    with pytest.raises(OptionError, match="the training diverged: its loss is nan at step .*smaller learning_rate"):
        train_anchor(tmp_path / "x", cameras=1, resolution="40x30", steps=3, batch=8, motions=2, threads=1,
                     learning_rate=1e12, progress=False)
    assert not (tmp_path / "x").exists()
    with pytest.raises(OptionError, match=r"a batch of 1,000,000,000 poses would take .* GiB"):
        train_anchor(tmp_path / "x", cameras=1, resolution="40x30", steps=3, batch=10**9, progress=False)
    with pytest.raises(OptionError, match="after '@' give OPTIMIZER"):
        parse_learned(f"learned:{root_net.out}@")
    settings = json.loads((root_net.out / "proposal.json").read_text())
    for anchor, match in [({**settings["anchor"], "dofs": []}, "anchor's dofs must name one or more"),
                          ({**settings["anchor"], "weight": -1}, "anchor's weight must be a positive number, got -1"),
                          ({**settings["anchor"], "tail": 0}, "anchor's tail must be a positive number or null"),
                          (None, "anchor must be an object")]:
        folder = tmp_path / f"t{len(list(tmp_path.iterdir()))}"
        folder.mkdir()
        (folder / "proposal.pt").write_bytes((root_net.out / "proposal.pt").read_bytes())
        (folder / "proposal.json").write_text(json.dumps({**settings, "anchor": anchor}))
        with pytest.raises(InputError, match=match):
            load_proposal(folder, hand1)
    del settings["anchor"]
    (folder / "proposal.json").write_text(json.dumps(settings))
    with pytest.raises(InputError, match="has no 'anchor'"):
        load_proposal(folder, hand1)


def test_a_refused_anchor_leaves_the_objectives_frame_as_it_was(hand1):
    space = hand1.scene.pose_space
    objective = Objective(hand1, "iou", None)
    first = hand1.render(space.default)
    objective.set_target(first)
    before = objective.evaluate(space.default + space.steps)
    with pytest.raises(OptionError, match="not a count of them"):
        objective.set_target(hand1.render(space.default + 5 * space.steps), anchor=Anchor(space.default,
                                                                                          np.ones(space.n_dof)))
    np.testing.assert_array_equal(objective.target, first)
    assert objective.evaluate(space.default + space.steps) == before
