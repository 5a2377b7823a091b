import numpy as np
import pytest

import silenv
from silenv.core.exceptions import UsageError
from silenv.tracking.measures import make_error
from silenv.tracking.objective import BudgetExhausted, Objective


@pytest.fixture(params=["fast", "raycast"])
def setup(hand3, request):
    renderer = silenv.make_renderer(hand3, request.param, (80, 60))
    space = hand3.pose_space
    target_pose = space.default
    return renderer, space, target_pose, renderer.render(target_pose)


def _moved(space, name, deg):
    pose = space.default.copy()
    pose[space.index(name)] += np.radians(deg)
    return pose


def test_xor_error_counts_differing_pixels(setup):
    renderer, space, target_pose, target = setup
    obj = Objective(renderer, "xor", renders_per_frame=None)
    obj.set_target(target)
    assert obj.evaluate(target_pose) == 0
    pose = _moved(space, "index_flex1", 40)
    expected = np.count_nonzero(renderer.render(pose) != target)
    assert expected > 20
    assert obj.evaluate(pose) == expected


def test_budget_counts_renders_and_revisits_are_free(setup):
    renderer, space, target_pose, target = setup
    obj = Objective(renderer, renders_per_frame=5)
    obj.set_target(target)
    a, b, c = (_moved(space, "index_flex1", d) for d in (5, 10, 15))
    obj.evaluate(np.stack([a, b, a]))  # a twice in one batch: one render
    assert obj.renders_used == 2
    obj.evaluate(a)
    obj.evaluate(a + 1e-12)  # the same pose to within float noise
    assert obj.renders_used == 2 and obj.evaluations == 5
    assert obj.affordable(np.stack([c, a, _moved(space, "ring_flex1", 5), _moved(space, "ring_flex1", 9),
                                    _moved(space, "ring_flex1", 12)])) == 4
    obj.evaluate(np.stack([c, target_pose, _moved(space, "ring_flex1", 5)]))
    assert obj.renders_used == 5 and obj.exhausted and obj.renders_left == 0
    assert obj.evaluate(b) > 0  # still free
    with pytest.raises(BudgetExhausted, match="needs 1 new renders but the frame has 0 of 5 left"):
        obj.evaluate(_moved(space, "ring_flex1", 20))
    assert obj.best_error == 0 and np.array_equal(obj.best_pose, target_pose)


def test_new_frame_resets_the_count_and_keeps_the_carried_pose(setup):
    renderer, space, target_pose, target = setup
    obj = Objective(renderer, renders_per_frame=3)
    obj.set_target(target)
    pose = _moved(space, "middle_flex2", 30)
    e_old = obj.evaluate(pose)
    other = _moved(space, "thumb_abd", 10)
    obj.evaluate(other)
    obj.set_target(renderer.render(pose), carry=pose)
    assert obj.renders_used == 0
    assert obj.evaluate(pose) == 0 and e_old > 0  # re-scored against the new target, no render
    assert obj.renders_used == 0
    obj.evaluate(other)  # not carried: costs a render again
    assert obj.renders_used == 1


def test_target_shape_is_checked(setup):
    renderer, *_ = setup
    with pytest.raises(ValueError, match=r"target silhouettes must have shape \(3, 60, 80\)"):
        Objective(renderer).set_target(np.zeros((1, 60, 80), bool))
    with pytest.raises(RuntimeError, match="call set_target"):
        Objective(renderer).evaluate(np.zeros(21))


def test_error_measures_on_a_small_known_case():
    target = np.zeros((1, 5, 7), bool)
    target[0, 1:4, 1:4] = True  # 9 pixels
    model = np.zeros((2, 1, 5, 7), bool)
    model[0, 0, 1:4, 1:4] = True
    model[1, 0, 1:4, 2:6] = True  # 12 pixels: 6 shared, 6 extra, 3 missed
    np.testing.assert_array_equal(make_error("xor").score(model, make_error("xor").prepare(target)), [0, 9])
    np.testing.assert_allclose(make_error("normalized").score(model, make_error("normalized").prepare(target)),
                               [0, 1.0])
    np.testing.assert_allclose(make_error("iou").score(model, target), [0, 1 - 6 / 15])
    chamfer = make_error("chamfer")
    # extra pixels at distance 1 (column 4) and 2 (column 5); missed column 1 lies 1 deep inside the target
    np.testing.assert_allclose(chamfer.score(model, chamfer.prepare(target)), [0, 3 * 1 + 3 * 2 + 3 * 1])
    with pytest.raises(ValueError, match="unknown error measure 'l2'"):
        make_error("l2")


def test_without_a_budget_the_cache_is_bounded_but_keeps_the_best(setup, monkeypatch):
    import silenv.tracking.objective as objective_module

    renderer, space, target_pose, target = setup
    monkeypatch.setattr(objective_module, "_UNBUDGETED_CACHE", 3)
    obj = Objective(renderer, renders_per_frame=None)
    obj.set_target(target)
    obj.evaluate(target_pose)
    for deg in (5, 10, 15, 20):
        obj.evaluate(_moved(space, "index_flex1", deg))
    assert len(obj._cache) <= 3
    np.testing.assert_array_equal(obj.silhouettes(target_pose), target)  # the best survives
    assert obj.iou(obj.best_pose) == 1.0


def test_images_are_kept_only_when_asked_and_redrawn_for_free(setup):
    renderer, space, target_pose, target = setup
    obj = Objective(renderer, renders_per_frame=4)
    obj.set_target(target)
    pose = _moved(space, "index_flex1", 30)
    err = obj.evaluate(pose)
    assert obj._images == {}  # counts only: no image was written
    np.testing.assert_array_equal(obj.silhouettes(pose), renderer.render(pose))  # drawn again, no render charged
    assert obj.renders_used == 1
    assert obj.pixel_error(pose) == err == np.count_nonzero(renderer.render(pose) != target)
    inter = np.count_nonzero(renderer.render(pose) & target)
    assert obj.iou(pose) == pytest.approx(inter / np.count_nonzero(renderer.render(pose) | target))
    other = _moved(space, "thumb_abd", 10)
    obj.evaluate(other, keep_silhouettes=True)
    assert len(obj._images) == 2 and obj.renders_used == 2
    with pytest.raises(UsageError, match="has not been evaluated in the current frame"):
        obj.silhouettes(_moved(space, "ring_abd", 5))


def test_evaluate_affordable_stops_at_the_budget(setup):
    renderer, space, target_pose, target = setup
    obj = Objective(renderer, renders_per_frame=3)
    obj.set_target(target)
    obj.evaluate(target_pose)
    batch = np.stack([_moved(space, "index_flex1", d) for d in (5, 10, 15, 20)])
    errors = obj.evaluate_affordable(np.concatenate([target_pose[None], batch]))
    assert errors.shape == (3,) and errors[0] == 0 and obj.exhausted  # the revisit was free
    assert obj.evaluate_affordable(batch[2:]).shape == (0,)
    assert obj.evaluate_affordable(batch[:2]).shape == (2,)  # revisits only: still free


def test_a_measure_that_only_scores_images_still_works(setup):
    from silenv.tracking.measures import ErrorMeasure

    class MissedPixels(ErrorMeasure):
        """Target pixels the model misses: a user's measure written on images only."""

        name = "missed"

        def score(self, models, prepared):
            return np.count_nonzero(prepared.mask[None] & ~models, axis=(1, 2, 3)).astype(float)

    renderer, space, target_pose, target = setup
    assert not MissedPixels().uses_counts
    obj = Objective(renderer, MissedPixels(), renders_per_frame=5)
    obj.set_target(target)
    pose = _moved(space, "index_flex1", 40)
    assert obj.evaluate(target_pose) == 0
    assert obj.evaluate(pose) == np.count_nonzero(target & ~renderer.render(pose)) > 0
    assert obj.renders_used == 2


def test_without_a_budget_a_batch_at_the_cache_bound_keeps_its_revisits(setup, monkeypatch):
    import silenv.tracking.objective as objective_module

    renderer, space, target_pose, target = setup
    monkeypatch.setattr(objective_module, "_UNBUDGETED_CACHE", 3)
    obj = Objective(renderer, renders_per_frame=None)
    obj.set_target(target)
    seen = [_moved(space, "index_flex1", d) for d in (5, 10, 15)]
    obj.evaluate(np.stack(seen))
    errors = obj.evaluate(np.stack([seen[0], _moved(space, "index_flex1", 20), _moved(space, "index_flex1", 25)]))
    assert errors.shape == (3,) and len(obj._cache) <= 5


def test_a_shape_change_within_a_frame_forgets_what_was_rendered_with_the_old_shape(hand3):
    scene = hand3.copy()
    renderer = silenv.make_renderer(scene, "fast", (80, 60))
    obj = Objective(renderer, renders_per_frame=None)
    pose = scene.pose_space.default
    obj.set_target(renderer.render(pose))
    assert obj.evaluate(pose) == 0
    scene.set_shape(scale=1.2)
    assert obj.evaluate(pose) == np.count_nonzero(renderer.render(pose) != obj.target) > 0  # drawn again
