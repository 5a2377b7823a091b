"""The body-compensation study's tracker with known DOFs (experiments/body_compensation.py): knowing nothing is
the tracker itself, known DOFs hold the truth, and noisy ones are seeded."""

import numpy as np
import pytest
from experiment_scripts import load_experiment

import silenv


@pytest.fixture(scope="module")
def study():
    return load_experiment("body_compensation")


@pytest.fixture(scope="module")
def setup(body3):
    renderer = silenv.make_renderer(body3, resolution=(80, 60), threads=1)
    return renderer, silenv.make_sequence("random", renderer, frames=6, seed=10)


def test_knowing_nothing_gives_the_trackers_poses(study, setup):
    renderer, sequence = setup
    poses, ious = study.track_knowing(renderer, sequence, [], 60, seed=10)
    tracked = silenv.Tracker(renderer, "hierarchical-greedy", 60, seed=10).run(sequence)
    np.testing.assert_array_equal(poses, tracked.poses)
    assert len(ious) == 6 and all(0.0 < i <= 1.0 for i in ious)


def test_known_dofs_hold_the_truth_or_seeded_noise_around_it(study, setup):
    renderer, sequence = setup
    space = renderer.scene.pose_space
    known = [space.index(n) for n in study.TRANSLATION]
    truths = np.stack([sequence.truth(i) for i in range(sequence.n_frames)])
    exact, _ = study.track_knowing(renderer, sequence, known, 60, seed=10)
    np.testing.assert_allclose(exact[:, known], truths[:, known])
    noisy, _ = study.track_knowing(renderer, sequence, known, 60, seed=10, noise=0.5)
    again, _ = study.track_knowing(renderer, sequence, known, 60, seed=10, noise=0.5)
    np.testing.assert_array_equal(noisy, again)
    off = (noisy[:, known] - truths[:, known]) / space.steps[known]
    assert 0.1 < np.abs(off).mean() < 1.5  # about 0.4 steps (a half-step spread's mean absolute value)


def test_anchors_are_seeded_guesses_around_the_truth_with_their_spread(study, setup):
    renderer, sequence = setup
    space = renderer.scene.pose_space
    dofs = [space.index(n) for n in study.TRANSLATION]
    first = study.noisy_anchor(sequence, space, dofs, 2.0, 0.9, seed=3)
    again = study.noisy_anchor(sequence, space, dofs, 2.0, 0.9, seed=3)
    for frame in range(sequence.n_frames):
        (guess, sd), (guess2, _) = first(frame), again(frame)
        np.testing.assert_array_equal(guess, guess2)
        others = np.setdiff1d(np.arange(space.n_dof), dofs)
        np.testing.assert_array_equal(guess[others], sequence.truth(frame)[others])
        assert not np.allclose(guess[dofs], sequence.truth(frame)[dofs])
        np.testing.assert_allclose(sd[dofs], 2.0 * space.steps[dofs])
        assert np.isinf(sd[others]).all()


def test_a_weightless_anchor_changes_nothing_and_a_heavy_one_holds_its_dofs(study, setup):
    renderer, sequence = setup
    space = renderer.scene.pose_space
    dofs = [space.index(n) for n in study.TRANSLATION]

    def anchor():  # drawn afresh for each run: the guesses depend on the frames asked for, in order
        return study.noisy_anchor(sequence, space, dofs, 1.0, 0.0, seed=10)

    plain, _ = study.track_knowing(renderer, sequence, [], 60, seed=10)
    weightless, _ = study.track_knowing(renderer, sequence, [], 60, seed=10, anchor=anchor(), weight=0.0)
    np.testing.assert_array_equal(weightless, plain)
    held, _ = study.track_knowing(renderer, sequence, [], 60, seed=10, anchor=anchor(), weight=1e6)
    guesses = anchor()
    guesses = np.stack([guesses(frame)[0] for frame in range(sequence.n_frames)])
    off = np.abs(held[:, dofs] - guesses[:, dofs]) / space.steps[dofs]
    free_off = np.abs(plain[:, dofs] - guesses[:, dofs]) / space.steps[dofs]
    assert off.max() < 0.75 < free_off.max()  # each anchored DOF brought within the search's last step of it


def test_carried_noise_follows_the_last_frame_and_fresh_noise_does_not(study, setup):
    renderer, _ = setup
    space = renderer.scene.pose_space

    class Still:  # a motion that stands at the default pose: the guesses' offsets are the noise alone
        def truth(self, frame):
            return space.default.copy()

    def lag_one(carry):
        anchor = study.noisy_anchor(Still(), space, [0], 1.0, carry, seed=5)
        z = np.array([anchor(f)[0][0] - space.default[0] for f in range(400)]) / space.steps[0]
        return np.corrcoef(z[:-1], z[1:])[0, 1], z.std()

    (carried, spread), (fresh, fresh_spread) = lag_one(0.9), lag_one(0.0)
    assert carried > 0.8 and abs(fresh) < 0.15
    assert 0.6 < spread < 1.4 and 0.8 < fresh_spread < 1.2  # the spread kept: about 1 step either way
