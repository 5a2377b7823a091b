"""The data stream of labelled pairs for learning corrections (issue 21): shapes, labels equal to the
perturbation, silhouettes equal to renders of the poses, seeding, the motions it draws from, bad settings."""

import numpy as np
import pytest

import silenv
from silenv.core.data import data_root
from silenv.core.exceptions import OptionError
from silenv.input.sequences import random_trajectory, scripted_trajectory
from silenv.learning.corrections import TRAINING_SEEDS, CorrectionStream, perturbation, spread_per_dof

RES = (80, 60)


@pytest.fixture(scope="module")
def hand2():
    return silenv.make_renderer(silenv.load_scene("hand", cameras=2), resolution=RES)


def test_a_batch_holds_pairs_whose_labels_are_the_perturbation(hand2):
    space = hand2.scene.pose_space
    batch = CorrectionStream(hand2, batch=16, spread=3.0, seed=4).next_batch()
    assert len(batch) == 16
    assert batch.target.shape == batch.model.shape == (16, 2, 60, 80) and batch.target.dtype == bool
    assert batch.correction.shape == (16, 21) and batch.correction.dtype == np.float32
    np.testing.assert_allclose(batch.model_pose + batch.correction * space.steps, batch.true_pose, atol=1e-6)
    np.testing.assert_array_equal(batch.target, hand2.render(batch.true_pose))
    np.testing.assert_array_equal(batch.model, hand2.render(batch.model_pose))
    assert np.all(space.clip(batch.model_pose) == batch.model_pose)  # perturbed poses stay inside the bounds
    assert 1.5 < np.abs(batch.correction).mean() < 3.0  # Gaussian of 3 steps (clipped at the bounds)


def test_the_same_seed_gives_the_same_batches_and_another_seed_others(hand2):
    first, again = CorrectionStream(hand2, batch=8, seed=1), CorrectionStream(hand2, batch=8, seed=1)
    a = [first.next_batch().correction for _ in range(3)]
    b = [again.next_batch().correction for _ in range(3)]
    c = CorrectionStream(hand2, batch=8, seed=2).next_batch().correction
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)
    assert not np.array_equal(a[0], c)


def test_random_motions_are_new_training_motions_and_scripted_ones_their_frames(hand2):
    scene = hand2.scene
    stream = CorrectionStream(hand2, batch=10, seed=0, motion_frames=20)
    stream.next_batch()
    trained = stream._motion
    for seed in range(10):  # the motions an evaluation on seeds 0-9 tracks (all start at the default pose)
        assert not np.allclose(trained[1:], random_trajectory(scene, 20, seed=seed)[1:])
    stream.next_batch()
    third = stream.next_batch().true_pose  # 20 poses drawn: the third batch comes from a new motion
    motion = stream._motion
    assert all(np.any(np.all(np.isclose(motion, p), axis=1)) for p in third)
    scripted = CorrectionStream(hand2, motion="flexion", batch=12, seed=0).next_batch().true_pose
    frames = scripted_trajectory(scene, "flexion")
    assert all(np.any(np.all(np.isclose(frames, p), axis=1)) for p in scripted)
    assert TRAINING_SEEDS >= 1_000_000


def test_a_recording_is_a_motion_too():
    root = data_root()
    if root is None or not (root / "hand" / "leap_grab.json").is_file():
        pytest.skip("the shared data (hand/leap_grab.json) is not on this machine")
    renderer = silenv.make_renderer(silenv.load_scene("hand", cameras=1), resolution=(40, 30))
    batch = CorrectionStream(renderer, motion=f"leap:{root / 'hand' / 'leap_grab.json'}", batch=4).next_batch()
    assert batch.target.shape == (4, 1, 30, 40)


@pytest.mark.parametrize("change, message", [({"batch": 0}, "batch must be a whole number of at least 1"),
                                             ({"spread": -1.0}, "spread is the perturbation in DOF steps"),
                                             ({"motion": "jumping"}, "motion must be 'random'"),
                                             ({"seed": -3}, "seed must be a whole number of at least 0"),
                                             ({"motion_frames": 1}, "motion_frames must be a whole number"),
                                             ({"scales": [3, 0.5]}, "scales is the range"),
                                             ({"scales": [0, 2]}, "scales is the range"),
                                             ({"scales": [2]}, "scales is the range"),
                                             ({"scales": "2"}, "scales is the range")])
def test_bad_settings_are_refused(hand2, change, message):
    with pytest.raises(OptionError, match=message):
        CorrectionStream(hand2, **change)


def test_spread_is_one_number_or_one_per_level_of_the_tree():
    space = silenv.load_scene("hand").pose_space
    np.testing.assert_array_equal(spread_per_dof(space, 2), np.full(space.n_dof, 2.0))
    per_dof = spread_per_dof(space, [10, 3])
    assert set(per_dof[space.levels[0]]) == {10.0} and set(np.delete(per_dof, space.levels[0])) == {3.0}
    three = spread_per_dof(space, [10, 3, 1])  # the last value goes to every deeper level
    np.testing.assert_array_equal(three, np.where(space.level == 0, 10.0, np.where(space.level == 1, 3.0, 1.0)))
    for bad in (0, -1, [], [10, "x"], "10", [10, float("nan")]):
        with pytest.raises(OptionError, match="spread is the perturbation in DOF steps"):
            spread_per_dof(space, bad)
    with pytest.raises(OptionError, match="spread gives 4 values.*tree has 3 levels: give at most 3"):  # none dropped
        spread_per_dof(space, [3, 4, 1, 1])


def test_scales_multiply_each_pairs_perturbation_by_one_factor_within_the_range(hand2):
    spread = spread_per_dof(hand2.scene.pose_space, [3, 4, 1])
    rng, reference = np.random.default_rng(5), np.random.default_rng(5)
    plain = perturbation(rng, spread, 400)
    np.testing.assert_array_equal(plain, reference.normal(0.0, spread, (400, 21)))
    assert rng.bit_generator.state == reference.bit_generator.state  # no factor drawn: the draws of before scales
    np.testing.assert_allclose(perturbation(np.random.default_rng(5), spread, 400, (2.0, 2.0)), 2 * plain)
    factor = perturbation(np.random.default_rng(5), spread, 400, (0.5, 3.0)) / plain
    np.testing.assert_allclose(factor, factor[:, :1] * np.ones((1, 21)))  # one factor per row: proportions kept
    assert 0.5 <= factor.min() < 0.6 and 2.7 < factor.max() <= 3.0
    assert abs(np.log(factor[:, 0]).mean() - np.log(np.sqrt(1.5))) < 0.1  # log-uniform: the mean log at sqrt(lo*hi)'s


def test_the_stream_and_the_held_out_pairs_scale_their_perturbations(hand2):
    from silenv.learning.proposal import held_out_pairs

    space = hand2.scene.pose_space
    for draw in (lambda scales: CorrectionStream(hand2, batch=64, spread=0.5, scales=scales, seed=2).next_batch(),
                 lambda scales: held_out_pairs(hand2, 64, 0.5, seeds=1, scales=scales)):
        plain, doubled = draw(None), draw([2, 2])
        np.testing.assert_array_equal(plain.true_pose, doubled.true_pose)
        moved = (plain.model_pose - plain.true_pose) / space.steps
        twice = plain.true_pose + 2 * moved * space.steps
        inside = np.isclose(space.clip(twice), twice)
        assert inside.mean() > 0.9  # (the DOFs the bounds did not clip)
        np.testing.assert_allclose(-doubled.correction[inside], 2 * moved[inside], atol=1e-5)
        np.testing.assert_allclose(doubled.model_pose + doubled.correction * space.steps, doubled.true_pose, atol=1e-6)
