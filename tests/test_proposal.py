"""The proposal network of issue 21: a tiny training run learns a one-DOF correction, save and reload give the same
predictions, a folder of another scene, cameras or resolution is refused, and ``learned:FOLDER`` tracks through
``silenv track`` within the budget, the same with the same seed."""

import json
from pathlib import Path

import numpy as np
import pytest
from doors import assert_same_through_both_doors

import silenv
from silenv.core.exceptions import InputError, OptionError, OutputError
from silenv.learning.corrections import CorrectionStream
from silenv.learning.proposal import (
    SHIPPED,
    check_proposal_folder,
    held_out_pairs,
    load_proposal,
    network_folder,
    train_proposal,
)
from silenv.learning.proposal_tracking import DEFAULT_SEARCH, ProposalTracker, parse_learned


@pytest.fixture(scope="module")
def one_dof(tmp_path_factory):
    """A network trained on root_tx alone (hand, 1 camera, 40x30): about 10 s on one core."""
    out = tmp_path_factory.mktemp("proposal") / "net"
    return train_proposal(out, cameras=1, resolution="40x30", steps=150, batch=32, dofs=["root_tx"], eval_pairs=128,
                          threads=1, progress=False)


@pytest.fixture(scope="module")
def hand1():
    return silenv.make_renderer(silenv.load_scene("hand", cameras=1), resolution=(40, 30), threads=1)


def test_a_tiny_training_learns_a_one_dof_correction(one_dof):
    ev = one_dof.evaluation
    assert ev["before"] > 1.0  # Gaussian of 2 steps on root_tx
    assert ev["after_1"] < 0.5 * ev["before"] and ev["after_k"] < 0.5 * ev["before"]
    files = {p.name for p in one_dof.out.iterdir()}
    assert {"proposal.pt", "proposal.json", "learning_curve.csv", "learning_curve.png"} <= files
    settings = json.loads((one_dof.out / "proposal.json").read_text())
    assert settings["scene"] == "hand" and settings["cameras"] == ["front"] and settings["resolution"] == "40x30"
    assert settings["training"]["dofs"] == ["root_tx"] and len(settings["losses"]) == 150
    assert np.mean(settings["losses"][-20:]) < np.mean(settings["losses"][:20])


def test_root_steps_train_the_roots_corrections_alone_first(tmp_path, monkeypatch):
    import silenv.learning.proposal as proposal

    trained = []
    loss = proposal.nn.HuberLoss.forward
    monkeypatch.setattr(proposal.nn.HuberLoss, "forward", lambda self, out, label: trained.append(label.numpy()) or
                        loss(self, out, label))
    result = train_proposal(tmp_path / "net", cameras=1, resolution="40x30", steps=4, batch=16, root_steps=2,
                            eval_pairs=8, threads=1, progress=False)
    root = silenv.load_scene("hand").pose_space.levels[0]
    limbs = np.delete(np.arange(21), root)
    assert len(trained) == 4
    for step, label in enumerate(trained):  # the corrections trained on, in steps: the root's alone, then every DOF
        assert np.abs(label[:, root]).mean() > 1.0
        assert (np.abs(label[:, limbs]).max() == 0) == (step < 2)
    assert result.settings["training"]["root_steps"] == 2


@pytest.mark.parametrize(("change", "message"), [
    ({"root_steps": 4}, r"root_steps \(4\) must be fewer than steps \(4\)"),
    ({"root_steps": -1}, "root_steps must be a whole number"),
    ({"root_steps": 1, "dofs": ["root_tx"]}, "give one or the other")])
def test_bad_root_steps_are_refused(tmp_path, change, message):
    with pytest.raises(OptionError, match=message):
        train_proposal(tmp_path / "net", cameras=1, resolution="40x30", steps=4, progress=False, **change)
    assert not (tmp_path / "net").exists()  # refused before any folder is made


def test_a_folder_holding_a_network_is_refused_unless_overwritten(one_dof):
    with pytest.raises(silenv.OutputError, match="already holds a network"):
        train_proposal(one_dof.out, cameras=1, resolution="40x30", steps=1, progress=False)


def test_save_and_reload_give_identical_predictions(one_dof, hand1):
    pairs = held_out_pairs(hand1, 16, 2.0, seeds=1)
    loaded = load_proposal(one_dof.out, hand1)
    np.testing.assert_array_equal(loaded.predict(pairs.target, pairs.model, pairs.model_pose),
                                  one_dof.proposal.predict(pairs.target, pairs.model, pairs.model_pose))
    assert loaded.iterations == one_dof.proposal.iterations == 3


def test_a_folder_of_other_cameras_resolution_or_scene_is_refused_naming_both(one_dof, tmp_path):
    hand2 = silenv.make_renderer(silenv.load_scene("hand", cameras=2), resolution=(40, 30))
    with pytest.raises(OptionError, match=r"trained on cameras \['front'\]; this run has \['front', '\w+'\]"):
        load_proposal(one_dof.out, hand2)
    with pytest.raises(OptionError, match="trained on resolution 40x30; this run has 80x60"):
        load_proposal(one_dof.out, silenv.make_renderer(silenv.load_scene("hand", cameras=1), resolution=(80, 60)))
    body = silenv.make_renderer(silenv.load_scene("body", cameras=1), resolution=(40, 30))
    with pytest.raises(OptionError, match="trained on scene hand; this run has body"):
        load_proposal(one_dof.out, body)
    with pytest.raises(InputError, match="holds no proposal network"):
        load_proposal(tmp_path, hand2)


def test_a_local_folder_named_like_a_shipped_network_says_it_hides_it(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "hand").mkdir()
    hint = (r"if you meant the shipped network hand, a folder of that name where the setting is read is taken before "
            r"it: rename it, or name the shipped one by its path, learned:.*networks/hand$")
    with pytest.raises(InputError, match=r"^hand holds no proposal network .*; " + hint):
        check_proposal_folder("hand")
    with pytest.raises(InputError, match="; " + hint):  # as a run's settings hold it
        check_proposal_folder(tmp_path / "hand")
    with pytest.raises(InputError) as missing:
        check_proposal_folder("elsewhere/hand")  # no such folder: nothing is hidden
    assert "taken before" not in str(missing.value)
    (tmp_path / "runs" / "hand").mkdir(parents=True)
    with pytest.raises(InputError, match="; " + hint):  # a path, not the bare name: the hint holds all the same
        check_proposal_folder("runs/hand")
    (tmp_path / "hand" / "proposal.json").write_text("{}")
    with pytest.raises(InputError, match=r"not the network's weights .*--overwrite; " + hint):
        check_proposal_folder("hand")
    (tmp_path / "hand" / "proposal.json").unlink()
    (tmp_path / "hand").rmdir()
    (tmp_path / "hand").write_text("a file")
    with pytest.raises(InputError, match="a file of that name where the setting is read is taken before it"):
        check_proposal_folder("hand")
    (tmp_path / "hand").unlink()
    assert check_proposal_folder("hand").parent == SHIPPED / "hand"  # nothing hides it: the shipped one
    assert network_folder("elsewhere/hand") == Path("elsewhere/hand")  # only the bare name is the shipped one


def test_the_refining_search_is_named_after_an_at_sign(tmp_path):
    assert parse_learned("learned:runs/p") == (tmp_path.__class__("runs/p"), *DEFAULT_SEARCH)
    assert parse_learned("learned:runs/p@hierarchical-greedy/paper")[1:] == ("hierarchical-greedy", "paper")
    assert parse_learned("learned:runs/p@random-search")[1:] == ("random-search", None)
    odd = tmp_path / "a@b"
    odd.mkdir()
    assert parse_learned(f"learned:{odd}")[0] == odd  # a folder that exists is taken whole
    with pytest.raises(OptionError, match="names no network"):
        parse_learned("learned:")
    with pytest.raises(OptionError, match="OPTIMIZER or OPTIMIZER/PRESET"):
        parse_learned("learned:runs/p@hierarchical-greedy/")


def _track(folder, out, seed=0):
    from silenv.cli import main

    assert main(["track", "--optimizer", f"learned:{folder}", "--cameras", "1", "--resolution", "40x30",
                 "--sequence", "random", "--frames", "6", "--budget", "50", "--init-noise", "2", "--seed", str(seed),
                 "--no-video", "--quiet", "--out", str(out)]) == 0
    return json.loads((out / "summary.json").read_text())


def test_learned_tracks_through_silenv_track_within_the_budget_and_repeats_with_a_seed(one_dof, tmp_path, capsys):
    first, again = _track(one_dof.out, tmp_path / "a"), _track(one_dof.out, tmp_path / "b")
    assert first["frames"] == 6 and first["optimizer"] == f"learned:{one_dof.out}"
    assert first["refine_optimizer"] == "hierarchical-greedy" and first["preset"] == "spend"
    assert first["proposal_iterations"] == 3
    assert 0 < first["mean_renders_used"] <= 50 and 0 <= first["mean_iou"] <= 1
    keys = ("mean_iou", "mean_joint_error_mm", "mean_renders_used", "mean_pixel_error")
    assert {k: first[k] for k in keys} == {k: again[k] for k in keys}


def test_every_frame_stays_within_its_renders_and_repeats_with_the_seed(one_dof, hand1):
    from silenv.input.sequences import make_sequence

    sequence = make_sequence("random", hand1, frames=5, seed=3)
    tracker = ProposalTracker(hand1, f"learned:{one_dof.out}", renders_per_frame=45, seed=1)
    result = tracker.run(sequence, init_noise=2.0)
    assert len(result.records) == 5 and max(result.renders) <= 45 and min(result.renders) > 0
    again = ProposalTracker(hand1, f"learned:{one_dof.out}", renders_per_frame=45, seed=1).run(sequence, init_noise=2.0)
    np.testing.assert_array_equal(result.poses, again.poses)
    with pytest.raises(OptionError, match="too small at 10"):  # the refining greedy search needs 2 x 21 renders
        ProposalTracker(hand1, f"learned:{one_dof.out}", renders_per_frame=10)


@pytest.mark.parametrize("search, budget", [("", 45), ("@random-search", 3), ("@random-search", 5)],
                         ids=["greedy", "rounds-spend-the-frame", "rounds-then-search"])
def test_the_learned_optimiser_visits_the_same_poses_through_both_doors(one_dof, search, budget):
    from gymnasium.wrappers import RecordEpisodeStatistics

    from silenv.learning.env import SilhouetteTrackingEnv
    from silenv.learning.proposal_tracking import ProposalPolicy

    env = SilhouetteTrackingEnv(resolution="40x30", cameras=1, sequence="random", frames=4, init_noise=2.0,
                                renders_per_frame=budget, error="xor", seed=3)
    name = f"learned:{one_dof.out}{search}"
    policy = ProposalPolicy(RecordEpisodeStatistics(env), name, seed=1)  # made from a wrapped env
    tracker = ProposalTracker(env.renderer, name, renders_per_frame=budget, seed=1)
    calls = {policy: [], tracker: []}
    for door in calls:  # the network's calls through each door
        door.proposal.predict = lambda *a, p=door.proposal.predict, seen=calls[door]: seen.append(1) or p(*a)
    for _ in range(2):  # a second episode: the search starts again from its seed, through both doors
        assert_same_through_both_doors(env, policy, tracker, budget)
    assert len(calls[policy]) == len(calls[tracker]) >= 2 * env.sequence.n_frames  # its rounds in every frame


def test_the_env_takes_a_learned_optimiser_setting_and_each_policy_refuses_the_others_kind(one_dof):
    from silenv.learning.env import SilhouetteTrackingEnv
    from silenv.learning.policies import OptimizerPolicy
    from silenv.learning.proposal_tracking import ProposalPolicy

    env = SilhouetteTrackingEnv(resolution="40x30", cameras=1, frames=2, optimizer=f"learned:{one_dof.out}")
    env.reset(seed=0)
    assert ProposalPolicy(env).search.optimizer.name == "hierarchical-greedy"  # the env's setting, its search
    with pytest.raises(OptionError, match=r"names a proposal network, not a search.*ProposalPolicy\(env\)"):
        OptimizerPolicy(env)
    with pytest.raises(OptionError, match=r"ProposalPolicy plays a proposal network.*got optimizer 'cma-es' "
                                          r"\(a search: play it with OptimizerPolicy\)"):
        ProposalPolicy(env, "cma-es")
    with pytest.raises(OptionError, match=r"'sb3:somewhere' \(a trained policy: load it and call its predict"):
        ProposalPolicy(env, "sb3:somewhere")
    with pytest.raises(InputError, match="proposal"):
        SilhouetteTrackingEnv(resolution="40x30", cameras=1, frames=2, optimizer="learned:/nowhere/net")
    # refused through the env as build() refuses them: a search that does not exist, settings the network ignores
    with pytest.raises(OptionError, match="no-such"):
        SilhouetteTrackingEnv(resolution="40x30", cameras=1, frames=2, optimizer=f"learned:{one_dof.out}@no-such")
    for extra in ({"preset": "paper"}, {"motion_prior": 0.5}, {"recovery": True}):
        with pytest.raises(OptionError, match="a proposal network .* takes no preset"):
            SilhouetteTrackingEnv(resolution="40x30", cameras=1, frames=2, optimizer=f"learned:{one_dof.out}",
                                  **extra)


def test_the_proposal_costs_a_render_a_round_and_is_kept_only_when_better(one_dof, hand1):
    from silenv.input.sequences import make_sequence
    from silenv.tracking.session import TrackingSession

    sequence = make_sequence("random", hand1, frames=2, seed=3)
    space, truth = hand1.scene.pose_space, sequence.truth(0)
    start = space.clip(truth + 2.0 * space.steps)
    tracker = ProposalTracker(hand1, f"learned:{one_dof.out}", renders_per_frame=45)
    # further off every round: the carried pose stays; the truth at once: taken, and the rounds after it revisit
    # it at no cost
    for correction, kept, renders in ((lambda pose: np.full_like(pose, 3.0), False, 1 + tracker.iterations),
                                      (lambda pose: (truth - pose) / space.steps, True, 2)):
        tracker.proposal.predict = lambda target, model, pose, c=correction: c(pose)
        session = TrackingSession(sequence, hand1, 45)
        carried_error = session.start(start)  # one render
        tracker.propose(session)
        assert session.objective.renders_used == renders
        if kept:
            np.testing.assert_allclose(session.pose, truth, atol=1e-9)
            assert session.error < carried_error
        else:
            np.testing.assert_array_equal(session.pose, start)
            assert session.error == carried_error


def test_silenv_train_algo_proposal_writes_the_folder_and_prints_the_evaluation(tmp_path, capsys):
    from silenv.cli import main

    out = tmp_path / "net"
    assert main(["train", "--algo", "proposal", "--scene", "hand", "--cameras", "1", "--resolution", "40x30",
                 "--steps", "3", "--quiet", "--out", str(out), "--options",
                 '{"batch": 8, "eval_pairs": 16, "threads": 1, "scales": [0.5, 2], "root_steps": 1}']) == 0
    printed = capsys.readouterr().out
    assert "trained the proposal network for 3 steps of 8 pairs" in printed
    assert "held-out evaluation, 16 pairs" in printed and "after 3" in printed
    assert (out / "proposal.json").is_file() and (out / "proposal.pt").is_file()
    training = json.loads((out / "proposal.json").read_text())["training"]
    assert training["scales"] == [0.5, 2.0] and training["root_steps"] == 1
    with pytest.raises(SystemExit):
        main(["train", "--algo", "proposal", "--steps", "1", "--out", str(tmp_path / "x"), "--options",
              '{"n_steps": 4}'])
    assert "--options ['n_steps'] not taken by --algo proposal" in capsys.readouterr().err


def test_a_sweep_runs_a_network_named_from_its_file_labels_it_by_folder_and_refuses_a_missing_one(one_dof, tmp_path):
    import shutil

    from silenv.experiments.sweep import read_results, run_sweep, short_label, sweep_from_dict

    here = tmp_path / "experiment"
    shutil.copytree(one_dof.out, here / "nets" / "net")
    sweep = {"name": "learned", "base": {"cameras": 1, "resolution": "40x30", "sequence": "random", "frames": 3,
                                          "renders_per_frame": 50},
             "grid": {"optimizer": ["learned:nets/net@random-search", "hierarchical-greedy"]}}
    spec = sweep_from_dict(sweep, here)
    assert spec.runs[0].config.optimizer == f"learned:{(here / 'nets' / 'net').resolve()}@random-search"
    assert spec.runs[0].labels["optimizer"] == "learned:net@random-search"
    assert short_label(f"sb3:{tmp_path}/policies/ppo") == "sb3:ppo"
    run_sweep(spec, tmp_path / "out", workers=1, progress=False)
    rows = read_results(tmp_path / "out")
    assert sorted(r["status"] for r in rows) == ["done", "done"]
    learned = next(r for r in rows if r["config"]["optimizer"].startswith("learned:"))
    assert learned["run_dir"].startswith("learned-net-random-") and "-50-hand-random-seed0-" in learned["run_dir"]
    with pytest.raises(InputError, match=r"the run .*nowhere holds no proposal network \(no proposal.json\)"):
        sweep_from_dict({**sweep, "grid": {"optimizer": ["learned:nowhere"]}}, here)
    with pytest.raises(OptionError, match="names no network"):
        sweep_from_dict({**sweep, "grid": {"optimizer": ["learned:"]}}, here)


@pytest.mark.parametrize(("change", "message"), [
    ({"cameras": 2}, r"trained on cameras \['front'\]; this run has \['front', '\w+'\]"),
    ({"resolution": "80x60"}, "trained on resolution 40x30; this run has 80x60"),
    ({"scene": "body"}, "trained on scene hand; this run has body")])
def test_a_sweep_refuses_a_network_trained_for_other_runs_before_any_run(one_dof, tmp_path, change, message):
    from silenv.experiments.sweep import sweep_from_dict

    base = {"cameras": 1, "resolution": "40x30", "sequence": "random", "frames": 2}
    for grid in ({"optimizer": [f"learned:{one_dof.out}"]},
                 {"recovery": [True], "recovery_guess": [f"learned:{one_dof.out}"]},
                 {"init": ["auto"], "init_guess": [f"learned:{one_dof.out}"]}):
        assert len(sweep_from_dict({"name": "fits", "base": base, "grid": grid}, tmp_path).runs) == 1
        with pytest.raises(OptionError, match=r"the run .*" + message):
            sweep_from_dict({"name": "other", "base": {**base, **change}, "grid": grid}, tmp_path)


def test_a_runs_view_is_known_before_it_runs_only_for_synthetic_input(tmp_path):
    from silenv.tracking.config import RunConfig, run_view

    view = run_view(RunConfig(scene="hand", cameras=["side", "front"], resolution="40x30"))
    assert view is not None and view.cameras == ("side", "front") and view.resolution == "40x30"
    assert view.dof_names == tuple(silenv.load_scene("hand").pose_space.names) and view.scene == "hand"
    assert view.describe()["cameras"] == ["side", "front"]
    (tmp_path / "masks").mkdir()
    assert run_view(RunConfig(sequence=f"masks:{tmp_path / 'masks'}")) is None  # cameras may come with the input
    (tmp_path / "broken.json").write_text('{"mjcf": "hand.xml", "dofs": 5}')
    assert run_view(RunConfig(scene=str(tmp_path / "broken.json"))) is None  # the run says why, not this check


def test_a_network_is_the_initialisations_first_guess_through_init_guess(one_dof, monkeypatch):
    from silenv.learning.proposal import ProposalModel
    from silenv.tracking.build import build

    calls = []
    first_guess = ProposalModel.first_guess
    monkeypatch.setattr(ProposalModel, "first_guess", lambda self, *a: calls.append(1) or first_guess(self, *a))
    run = build(init="auto-pose", init_guess=f"learned:{one_dof.out}", cameras=1, resolution="40x30",
                sequence="static", frames=2, init_renders=1500)
    _, fit = run.start_pose()
    assert [s["stage"] for s in fit.stages][:2] == ["centre", "orient"] and fit.renders <= 1500 + 4
    assert len(calls) == 4 * (1 + 8)  # its rounds from the start and from the grid's best 8
    assert fit.iou > 0.9
    with pytest.raises(OptionError, match="cameras"):  # trained on 1 camera: refused for 2, naming both
        build(init="auto-pose", init_guess=f"learned:{one_dof.out}", cameras=2, resolution="40x30",
              sequence="static", frames=2).start_pose()


def test_a_network_refines_loss_recoverys_hypotheses_through_recovery_guess(one_dof):
    from silenv.tracking.build import build
    from silenv.tracking.recovery import LossRecovery

    run = build(recovery=True, recovery_guess=f"learned:{one_dof.out}", cameras=1, resolution="40x30",
                sequence="static", frames=2)
    hook = next(h for h in run.tracker.search.hooks if isinstance(h, LossRecovery))
    assert hook.guess is not None and "guess_rounds=4" in repr(hook)
    pose = run.model.scene.pose_space.default
    target = run.model.render(pose[None])[0]
    shifted = pose.copy()
    shifted[0] += 3 * run.model.scene.pose_space.steps[0]
    moved = hook.guess(target, run.model.render(shifted[None])[0], shifted)
    assert abs(moved[0] - pose[0]) < abs(shifted[0] - pose[0])  # the network's correction of root_tx
    np.testing.assert_array_equal(moved[1:], shifted[1:])  # the DOFs it was not trained on are kept
    with pytest.raises(OptionError, match="cameras"):  # trained on 1 camera: refused for 2, naming both
        build(recovery=True, recovery_guess=f"learned:{one_dof.out}", cameras=2, resolution="40x30",
              sequence="static", frames=2)


def test_a_sweep_anchors_guess_folders_at_its_file_and_refuses_a_missing_one(one_dof, tmp_path):
    import shutil

    from silenv.experiments.sweep import sweep_from_dict

    here = tmp_path / "experiment"
    shutil.copytree(one_dof.out, here / "nets" / "net")
    sweep = {"name": "guesses", "base": {"cameras": 1, "resolution": "40x30", "sequence": "static", "frames": 2,
                                         "recovery": True, "init": "auto"},
             "grid": {"recovery_guess": ["learned:nets/net", None], "init_guess": ["learned:nets/net"]}}
    runs = sweep_from_dict(sweep, here).runs
    net = (here / "nets" / "net").resolve()
    assert {r.config.recovery_guess for r in runs} == {f"learned:{net}", None}
    assert {r.config.init_guess for r in runs} == {f"learned:{net}"}
    with pytest.raises(InputError, match="recovery_guess: .*experiment/nowhere holds no proposal network"):
        sweep_from_dict({**sweep, "grid": {"recovery_guess": ["learned:nowhere"]}}, here)


@pytest.mark.parametrize("scene", ["hand", "body"])
def test_the_shipped_recovery_networks_correct_held_back_poses(scene):
    from silenv.learning.proposal import LearnedGuess, evaluate_proposal, shipped_networks

    assert {"hand-recovery", "body-recovery"} <= set(shipped_networks())
    renderer = silenv.make_renderer(silenv.load_scene(scene, cameras=2), resolution=(80, 60), threads=1)
    guess = LearnedGuess(renderer, f"{scene}-recovery")  # a name, not a folder: the network that ships
    assert guess.model.settings["training"]["spread"] == [10.0, 3.0]
    # poses of held-back motions perturbed as in its training: 4 rounds of error feedback cut the error
    ev = evaluate_proposal(guess.model, held_out_pairs(renderer, 96, [10, 3]), 4, None)
    assert ev["after_k"] < 0.75 * ev["before"]


def test_the_shipped_tracking_network_tracks_held_back_motion_closer_than_the_greedy_search():
    from silenv.learning.proposal import evaluate_proposal, load_proposal, network_folder
    from silenv.tracking.build import build

    renderer = silenv.make_renderer(silenv.load_scene("hand", cameras=2), resolution=(80, 60), threads=1)
    model = load_proposal(network_folder("hand"), renderer)  # a name, not a folder: the network that ships
    training = model.settings["training"]
    assert training["spread"] == [3, 4, 1] and training["batch"] == 128 and model.iterations == 3
    assert training["root_steps"] == 500
    pairs = held_out_pairs(renderer, 96, [3, 4, 1])
    ev = evaluate_proposal(model, pairs, 3, None)
    assert ev["after_k"] < 0.6 * ev["before"]
    space = renderer.scene.pose_space
    for name, most in (("root_rx", 0.6), ("root_ry", 0.6), ("root_rz", 0.9)):  # the root's rotations: root_steps
        one = evaluate_proposal(model, pairs, 3, [space.index(name)])
        assert one["after_k"] < most * one["before"], name
    settings = {"cameras": 2, "resolution": "80x60", "renders_per_frame": 50, "sequence": "random", "frames": 20,
                "seed": 0, "threads": 1}
    learned = build(optimizer="learned:hand", **settings).track().summary()
    greedy = build(optimizer="hierarchical-greedy", **settings).track().summary()
    assert learned["mean_renders_used"] <= 50 and learned["optimizer"] == "learned:hand"
    assert learned["mean_joint_error_mm"] < 0.8 * greedy["mean_joint_error_mm"]
    assert learned["mean_iou"] > greedy["mean_iou"]


def test_a_shipped_network_is_named_in_run_settings_and_sweeps(tmp_path):
    from silenv.experiments.sweep import sweep_from_dict
    from silenv.tracking.build import build

    run = build(recovery=True, recovery_guess="learned:hand-recovery", cameras=2, resolution="80x60",
                sequence="static", frames=2)
    assert run.config.recovery_guess == "learned:hand-recovery"  # no folder of that name here: the shipped one
    sweep = {"name": "shipped", "base": {"cameras": 2, "sequence": "static", "frames": 2, "recovery": True},
             "grid": {"recovery_guess": ["learned:hand-recovery"]}}
    assert sweep_from_dict(sweep, tmp_path).runs[0].config.recovery_guess == "learned:hand-recovery"
    with pytest.raises(InputError, match=r"recovery_guess: .*nowhere holds no proposal network .*or name a shipped "
                                         r"one \(body, body-recovery, hand, hand-recovery\)"):
        sweep_from_dict({**sweep, "grid": {"recovery_guess": ["learned:nowhere"]}}, tmp_path)


def test_a_sweep_takes_other_plug_in_folders_from_its_file_even_when_missing(tmp_path):
    from silenv.experiments.sweep import sweep_from_dict

    sweep = {"name": "missing", "base": {"frames": 2}, "grid": {"optimizer": ["sb3:policy"]}}
    with pytest.raises(InputError, match=str(tmp_path.resolve() / "policy")):  # named where the file says
        sweep_from_dict(sweep, tmp_path)


def test_a_batch_or_held_out_set_too_big_for_memory_is_refused_before_any_folder(tmp_path):
    for options, what, fix in (({"batch": 20_000_000}, "a batch of 20,000,000 pairs", "train with a smaller batch"),
                               ({"eval_pairs": 10_000_000}, "10,000,000 held-out pairs", r"hold out fewer pairs")):
        with pytest.raises(OptionError, match=rf"{what} would take [\d,.]+ GiB, above silenv's limit .*; {fix}"):
            train_proposal(tmp_path / "big", cameras=1, resolution="40x30", steps=1, progress=False, **options)
    assert not (tmp_path / "big").exists()


def test_a_folder_holding_an_rl_policy_is_refused_even_with_overwrite(tmp_path):
    out = tmp_path / "ppo"
    out.mkdir()
    for name in ("policy.json", "model.zip", "learning_curve.csv"):
        (out / name).write_text("")
    for overwrite in (False, True):
        with pytest.raises(OutputError, match=r"holds an RL policy \(model.zip, policy.json\); give another folder"):
            train_proposal(out, cameras=1, resolution="40x30", steps=1, progress=False, overwrite=overwrite)
    (out / "policy.json").unlink()
    (out / "model.zip").unlink()
    with pytest.raises(OutputError, match=r"already holds a training's files \(learning_curve.csv\)"):
        train_proposal(out, cameras=1, resolution="40x30", steps=1, progress=False)


def test_a_training_stopped_in_a_folder_it_made_leaves_no_folder(tmp_path, monkeypatch):
    def interrupted(self):
        raise KeyboardInterrupt  # Ctrl-C while it draws a batch

    monkeypatch.setattr(CorrectionStream, "next_batch", interrupted)
    with pytest.raises(KeyboardInterrupt):
        train_proposal(tmp_path / "new", cameras=1, resolution="40x30", steps=2, progress=False)
    assert not (tmp_path / "new").exists()


def test_rl_flags_are_refused_with_algo_proposal(tmp_path, capsys):
    from silenv.cli import main

    with pytest.raises(SystemExit) as stop:
        main(["train", "--algo", "proposal", "--envs", "3", "--image", "crop", "--out", str(tmp_path / "x")])
    assert stop.value.code == 2
    err = capsys.readouterr().err
    assert "--envs, --image set an RL training; --algo proposal takes --cameras, --resolution and --options" in err
    assert not (tmp_path / "x").exists()
