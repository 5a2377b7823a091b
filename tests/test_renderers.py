import multiprocessing
import pickle

import numpy as np
import pytest

import silenv
from silenv.model.pose_space import PoseError
from silenv.rendering.counts import iou

RES = (80, 60)


def test_shapes_and_dtypes_single_and_batch(hand3, rng):
    r = silenv.make_renderer(hand3, "raycast", RES)
    one = r.render(hand3.pose_space.default)
    assert one.shape == (3, 60, 80) and one.dtype == bool
    batch = r.render(hand3.pose_space.sample(rng, 4))
    assert batch.shape == (4, 3, 60, 80)
    parts = r.render_parts(hand3.pose_space.default)
    assert parts.dtype == np.int16 and parts.shape == (3, 60, 80)
    assert parts.min() == -1 and parts.max() < len(hand3.part_names)
    np.testing.assert_array_equal(parts >= 0, one)


def test_unknown_backend_and_bad_poses(hand3):
    with pytest.raises(ValueError, match=r"backend 'vulkan'; available: \['auto', 'fast', 'mujoco', 'raycast'\]"):
        silenv.make_renderer(hand3, "vulkan")
    r = silenv.make_renderer(hand3, "raycast", RES)
    with pytest.raises(PoseError, match="21 DOFs"):
        r.render(np.zeros(7))
    with pytest.raises(PoseError, match="NaN"):
        r.render(np.full(21, np.nan))


@pytest.mark.parametrize("scene_name", ["hand", "body"])
def test_backends_agree_on_random_poses(scene_name, gl_ok, hand3, body3, rng):
    scene = hand3 if scene_name == "hand" else body3
    poses = scene.pose_space.sample(rng, 12)
    for res in [(80, 60), (160, 120)]:
        a = silenv.make_renderer(scene, "raycast", res).render_parts(poses)
        b = silenv.make_renderer(scene, "mujoco", res).render_parts(poses)
        assert np.all(iou(a >= 0, b >= 0) >= 0.99)
        assert np.mean(a == b) > 0.995  # the same parts where they agree


def test_mujoco_silhouettes_are_exactly_binary_and_name_the_right_parts(hand3, gl_ok, rng):
    """No blended ids at edges, and each pixel's part is the one the ray through it meets (raycast)."""
    poses = hand3.pose_space.sample(rng, 6)
    gl = silenv.make_renderer(hand3, "mujoco", (160, 120)).render_parts(poses)
    ray = silenv.make_renderer(hand3, "raycast", (160, 120)).render_parts(poses)
    assert hand3.model.vis.quality.offsamples == 0
    both = (gl >= 0) & (ray >= 0)
    assert np.mean(gl[both] == ray[both]) > 0.998  # a blended or mislabelled id would disagree here
    assert len(np.unique(gl[both])) == len(np.unique(ray[both])) > 10


def _render_in_child(payload: bytes) -> np.ndarray:
    renderer, pose = pickle.loads(payload)
    return renderer.render(pose)


@pytest.mark.parametrize("backend", ["raycast", "mujoco"])
def test_renderers_pickle_and_render_in_another_process(hand3, backend, request):
    if backend == "mujoco":
        request.getfixturevalue("gl_ok")
    r = silenv.make_renderer(hand3, backend, RES)
    pose = hand3.pose_space.default
    here = r.render(pose)  # the context exists in this process; pickling drops it
    ctx = multiprocessing.get_context("spawn")
    with ctx.Pool(1) as pool:
        there = pool.apply(_render_in_child, (pickle.dumps((r, pose)),))
    np.testing.assert_array_equal(here, there)
    np.testing.assert_array_equal(r.render(pose), here)


def _render_forked(renderer, pose, queue):
    try:
        queue.put(renderer.render(pose))
    except RuntimeError as exc:
        queue.put(str(exc))


def _fork_and_render(renderer, pose):
    ctx = multiprocessing.get_context("fork")
    queue = ctx.Queue()
    child = ctx.Process(target=_render_forked, args=(renderer, pose, queue))
    child.start()
    result = queue.get(timeout=60)
    child.join(timeout=60)
    return result


def test_a_used_raycast_renderer_works_in_a_forked_child(hand3):
    r = silenv.make_renderer(hand3, "raycast", RES)
    pose = hand3.pose_space.default
    here = r.render(np.stack([pose, pose]))[0]  # its thread pool now exists in this process
    np.testing.assert_array_equal(_fork_and_render(r, pose), here)


def test_opengl_after_fork_is_refused_with_an_explanation(hand3, gl_ok):
    r = silenv.make_renderer(hand3, "mujoco", RES)
    pose = hand3.pose_space.default
    r.render(pose)  # an OpenGL context now exists in this process
    message = _fork_and_render(r, pose)
    assert isinstance(message, str) and "EGL cannot be used across fork" in message and "'spawn'" in message
