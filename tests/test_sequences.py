import numpy as np
import pytest

import silenv
from silenv.input.noise import SegmentationNoise, make_noise
from silenv.input.sequences import available_sequences, make_sequence

RES = (80, 60)


@pytest.fixture(scope="module")
def hand_renderer():
    return silenv.make_renderer(silenv.load_scene("hand", cameras=2), "raycast", RES)


def test_hand_and_body_offer_the_papers_motions(hand3, body3):
    assert available_sequences(hand3) == ["abduction", "flexion", "rotation", "occlusion", "random", "static",
                                       "leap:FILE"]
    assert available_sequences(body3) == ["arm-raise", "arms-cross", "walk", "random", "static", "bvh:FILE"]


@pytest.mark.parametrize("name", ["abduction", "flexion", "rotation", "occlusion", "random", "static"])
def test_sequences_give_true_poses_inside_bounds_and_targets(hand_renderer, name):
    seq = make_sequence(name, hand_renderer, frames=12)
    space = hand_renderer.scene.pose_space
    assert seq.n_frames == 12 and seq.has_ground_truth
    truths = np.stack([seq.truth(i) for i in range(12)])
    assert np.all(truths >= space.lower) and np.all(truths <= space.upper)
    np.testing.assert_allclose(truths[0], space.default, atol=1e-12)  # every motion starts at rest
    assert seq.target(3).shape == (2, 60, 80) and seq.target(3).dtype == bool
    np.testing.assert_array_equal(seq.target(3), hand_renderer.render(truths[3]))


def test_scripted_motion_follows_its_keyframes(hand_renderer):
    space = hand_renderer.scene.pose_space
    seq = make_sequence("flexion", hand_renderer, fps=25)  # 4 s: closes by t = 2 s, opens again
    assert seq.n_frames == 101
    mid = seq.truth(50)
    assert np.degrees(mid[space.index("index_flex1")]) == pytest.approx(65)
    assert np.degrees(mid[space.index("middle_flex2")]) == pytest.approx(75)
    np.testing.assert_allclose(seq.truth(100), space.default, atol=1e-12)
    slow = make_sequence("flexion", hand_renderer, fps=25, speed=0.5)
    np.testing.assert_allclose(slow.truth(50), seq.truth(25))
    looped = make_sequence("flexion", hand_renderer, frames=160, fps=25)
    np.testing.assert_allclose(looped.truth(150), seq.truth(50))


def test_a_non_periodic_motion_holds_its_last_pose(body3):
    renderer = silenv.make_renderer(body3, "raycast", RES)
    walk = make_sequence("walk", renderer, frames=200, fps=25)  # 4 s of walking, then 4 s standing
    space = body3.pose_space
    np.testing.assert_allclose(walk.truth(199), walk.truth(101))
    assert walk.truth(101)[space.index("root_ty")] == pytest.approx(-0.8)


def test_random_motion_is_seeded_and_smooth(hand_renderer):
    a = make_sequence("random", hand_renderer, frames=50, seed=3)
    b = make_sequence("random", hand_renderer, frames=50, seed=3)
    c = make_sequence("random", hand_renderer, frames=50, seed=4)
    ta, tb, tc = (np.stack([s.truth(i) for i in range(50)]) for s in (a, b, c))
    np.testing.assert_array_equal(ta, tb)
    assert not np.allclose(ta, tc)
    span = hand_renderer.scene.pose_space.span
    assert np.max(np.abs(np.diff(ta, axis=0)) / span) < 0.02  # small moves frame to frame


def test_unknown_sequence_lists_what_exists(hand_renderer):
    with pytest.raises(ValueError, match=r"unknown sequence 'fist'.*\['abduction', 'flexion'"):
        make_sequence("fist", hand_renderer)


def test_keyframes_outside_bounds_are_refused():
    scene = silenv.load_scene("hand", cameras=1)
    scene.sequences["bad"] = {"keyframes": [{"t": 0, "pose": {}}, {"t": 1, "pose": {"index_flex1": 120}}]}
    renderer = silenv.make_renderer(scene, "raycast", RES)
    with pytest.raises(ValueError, match="keyframe 1: DOF 'index_flex1' leaves its bounds"):
        make_sequence("bad", renderer)


def test_noise_is_seeded_per_frame_and_changes_pixels(hand_renderer):
    noisy = make_sequence("flexion", hand_renderer, frames=5, noise="high", seed=1)
    again = make_sequence("flexion", hand_renderer, frames=5, noise="high", seed=1)
    clean = noisy.clean_target(2)
    np.testing.assert_array_equal(noisy.target(2), again.target(2))
    np.testing.assert_array_equal(noisy.target(2), noisy.target(2))  # the same frame, the same noise
    assert np.count_nonzero(noisy.target(2) != clean) > 20
    noisy.reseed(2)
    assert not np.array_equal(noisy.target(2), again.target(2))


def test_noise_effects_one_by_one(rng):
    mask = np.zeros((1, 40, 40), bool)
    mask[0, 10:30, 12:28] = True
    grown_or_shrunk = SegmentationNoise(boundary=2).apply(mask, np.random.default_rng(0))
    assert grown_or_shrunk.sum() != mask.sum()
    holes = SegmentationNoise(missing_blobs=2, blob_size=0.3).apply(mask, rng)
    assert holes.sum() < mask.sum() and not np.any(holes & ~mask)
    salt = SegmentationNoise(salt_pepper=0.05).apply(mask, rng)
    assert 0.02 < np.mean(salt != mask) < 0.08
    with pytest.raises(ValueError, match="unknown noise level 'loud'"):
        make_noise("loud")
    with pytest.raises(ValueError, match=r"unknown noise setting\(s\) \['blur'\]"):
        make_noise({"blur": 1})
    with pytest.raises(ValueError, match="salt_pepper is a fraction"):
        make_noise({"salt_pepper": 2})
