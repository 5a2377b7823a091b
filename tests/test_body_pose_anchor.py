"""The absolute-pose study (experiments/body_pose_anchor.py): silhouette moments on a known case, a tiny seeded
training that learns where the root is, and the anchor it gives the greedy search."""

import numpy as np
import pytest
from experiment_scripts import load_experiment

import silenv


@pytest.fixture(scope="module")
def study():
    return load_experiment("body_pose_anchor")


@pytest.fixture(scope="module")
def renderer(body3):
    return silenv.make_renderer(body3, resolution=(80, 60), threads=1)


def test_moments_of_a_rectangle_and_of_an_empty_image(study):
    masks = np.zeros((2, 2, 60, 80), dtype=bool)
    masks[0, 0, 10:20, 20:40] = True  # 10 rows, 20 columns
    out = study.moments(masks, chunk=1).reshape(2, 2, 6)
    area, cx, cy, sx, sy, sxy = out[0, 0]
    assert area == pytest.approx(200 / 4800)
    assert cx == pytest.approx(30 / 80 - 0.5) and cy == pytest.approx(15 / 60 - 0.5)
    assert sx == pytest.approx(np.sqrt((20 ** 2 - 1) / 12) / 80, rel=1e-4)  # a uniform run of 20 pixels
    assert sy == pytest.approx(np.sqrt((10 ** 2 - 1) / 12) / 60, rel=1e-4)
    assert sxy == pytest.approx(0.0, abs=1e-6)
    np.testing.assert_array_equal(out[0, 1], 0.0)
    np.testing.assert_array_equal(out[1], 0.0)


def test_a_tiny_training_learns_the_root_and_repeats_with_its_seed(study, renderer):
    space = renderer.scene.pose_space
    guess = study.train(renderer, motions=20, batches=150, batch=32, report=0)
    poses = study.motion_poses(renderer.scene, study.HELD_OUT_SEEDS, 5, 30)
    masks = renderer.render(poses)
    error = study.held_out_error(guess, masks, poses)
    spread = (np.abs(poses - space.default) / space.steps).mean(axis=0)
    across = space.index("root_tx")  # the DOF that 150 small batches learn first
    assert error[across] < 0.35 * spread[across]  # measured 0.17 of the motions' own spread
    again = study.train(renderer, motions=20, batches=150, batch=32, report=0)
    np.testing.assert_array_equal(guess(masks[:4])[0], again(masks[:4])[0])


def test_the_anchor_holds_the_guess_and_spread_of_its_dofs_only(study, renderer):
    space = renderer.scene.pose_space
    guess = study.train(renderer, motions=2, batches=3, batch=8, report=0)
    sequence = silenv.make_sequence("random", renderer, frames=3, seed=10)
    dofs = [space.index(n) for n in study.GROUPS["root and trunk"]]
    centre, spread = guess.anchor(sequence, dofs)(2)
    expected, expected_spread = guess(sequence.target(2)[None])
    np.testing.assert_array_equal(centre, expected[0])
    np.testing.assert_array_equal(spread[dofs], expected_spread[0, dofs])
    assert np.isinf(np.delete(spread, dofs)).all()  # no anchor on the other DOFs
