"""The ``fast`` backend: agreement with ``raycast`` and ``mujoco``, fused counts, cameras, processes."""

import multiprocessing
import os
import pickle
import warnings

import numpy as np
import pytest

import silenv
from silenv.core.exceptions import InputError
from silenv.model.cameras import Camera, CameraRig
from silenv.rendering import BackendFallbackWarning, resolve_backend
from silenv.rendering.counts import count_pixels, iou, xor_count
from silenv.tracking.measures import make_error

DATA = os.path.join(os.path.dirname(__file__), "data")
MIXED = os.path.join(DATA, "mixed_mesh.xml")
RESOLUTIONS = [(80, 60), (160, 120)]


def _edge_pixels(a: np.ndarray, b: np.ndarray) -> int:
    return int(np.count_nonzero((a >= 0) != (b >= 0)))


@pytest.fixture(scope="module")
def mixed3():
    return silenv.load_scene(MIXED, cameras=3)


@pytest.mark.parametrize("res", RESOLUTIONS, ids=["80x60", "160x120"])
@pytest.mark.parametrize("name", ["hand", "body", "mixed"])
def test_equal_to_raycast_up_to_edge_pixels(name, res, hand3, body3, mixed3):
    scene = {"hand": hand3, "body": body3, "mixed": mixed3}[name]
    poses = scene.pose_space.sample(np.random.default_rng(7), 60, spread=0.4)
    fast = silenv.make_renderer(scene, "fast", res).render_parts(poses)
    ray = silenv.make_renderer(scene, "raycast", res).render_parts(poses)
    # every pixel is decided by the same ray; only rays within float rounding of an outline may differ
    assert _edge_pixels(fast, ray) <= 2
    assert np.mean(fast == ray) > 0.99999  # and the same part wherever both see one


@pytest.mark.parametrize("res", RESOLUTIONS, ids=["80x60", "160x120"])
@pytest.mark.parametrize("name", ["hand", "body", "mixed"])
def test_iou_against_mujoco_over_200_random_poses(name, res, hand3, body3, mixed3, gl_ok):
    scene = {"hand": hand3, "body": body3, "mixed": mixed3}[name]
    poses = scene.pose_space.sample(np.random.default_rng(11), 200)
    fast = silenv.make_renderer(scene, "fast", res).render(poses)
    gl = silenv.make_renderer(scene, "mujoco", res).render(poses)
    per_pose = iou(fast, gl)
    assert per_pose.mean() >= 0.99 and per_pose.min() >= 0.97


def test_batch_equals_one_pose_at_a_time_and_threads_agree(hand3, rng):
    poses = hand3.pose_space.sample(rng, 9)
    two = silenv.make_renderer(hand3, "fast", (80, 60), threads=2)
    one = silenv.make_renderer(hand3, "fast", (80, 60), threads=1)
    batch = two.render_parts(poses)
    np.testing.assert_array_equal(batch, np.stack([two.render_parts(p) for p in poses]))
    np.testing.assert_array_equal(batch, one.render_parts(poses))
    np.testing.assert_array_equal(two.render(poses), batch >= 0)
    assert two.render(poses[0]).shape == (3, 60, 80) and two.render(poses[0]).dtype == bool


def _single_camera(scene, **change):
    cam = scene.cameras[0]
    K = cam.K.copy()
    K[0, 0] *= change.get("fx_scale", 1.0)
    if "cx" in change:
        K[0, 2], K[1, 2] = change["cx"], change["cy"]
    dist = np.asarray(change.get("dist", np.zeros(5)), dtype=float)
    return CameraRig([Camera(cam.name, K, cam.R, cam.t, cam.width, cam.height, dist)])


@pytest.mark.parametrize("change", [{"fx_scale": 1.3}, {"cx": 58.0, "cy": 71.5},
                                    {"dist": [-0.3, 0.08, 0.003, -0.002, 0.0]},
                                    {"dist": [0.2, -0.1, 0.001, 0.001, 0.0, 0.1, -0.05, 0.02]}],
                         ids=["fx!=fy", "principal-point", "distortion-5", "distortion-8"])
@pytest.mark.parametrize("name", ["hand", "mixed"])
def test_camera_models_agree_with_raycast(name, change, hand3, mixed3):
    base = hand3 if name == "hand" else mixed3
    scene = silenv.load_scene("hand" if name == "hand" else MIXED, cameras=_single_camera(base, **change))
    poses = scene.pose_space.sample(np.random.default_rng(3), 20)
    fast = silenv.make_renderer(scene, "fast", (160, 120)).render_parts(poses)
    ray = silenv.make_renderer(scene, "raycast", (160, 120)).render_parts(poses)
    assert _edge_pixels(fast, ray) <= 2
    assert np.count_nonzero(fast >= 0) > 20 * 100  # the object is in view


def test_off_centre_principal_point_moves_the_silhouette_where_opencv_projects(hand3):
    centred = silenv.make_renderer(hand3, "fast", (160, 120)).render(hand3.pose_space.default)[0]
    cam = hand3.cameras[0]
    shifted_scene = silenv.load_scene("hand", cameras=_single_camera(hand3, cx=cam.cx + 12.0, cy=cam.cy - 7.0))
    shifted = silenv.make_renderer(shifted_scene, "fast", (160, 120)).render(hand3.pose_space.default)[0]
    np.testing.assert_array_equal(shifted[: 120 - 7 - 1, 12:], centred[7 : 120 - 1, :-12])


def test_cameras_inside_and_next_to_the_geometry(body3):
    cams = [Camera.look_at("inside_chest", eye=(0.0, -0.05, 1.3), target=(0.0, 1.0, 1.0), width=160, height=120,
                           fovy_deg=100),
            Camera.look_at("at_the_hip", eye=(0.3, -0.25, 1.0), target=(0.0, 0.0, 1.0), width=160, height=120,
                           fovy_deg=90)]
    scene = silenv.load_scene("body", cameras=CameraRig(cams))
    poses = scene.pose_space.sample(np.random.default_rng(2), 12, spread=0.2)
    fast = silenv.make_renderer(scene, "fast", (160, 120)).render_parts(poses)
    ray = silenv.make_renderer(scene, "raycast", (160, 120)).render_parts(poses)
    assert _edge_pixels(fast, ray) <= 2 and 0.05 < np.mean(fast >= 0) < 0.95


@pytest.mark.parametrize("measure", ["xor", "normalized", "iou", "chamfer"])
def test_fused_counts_equal_the_counts_of_rendered_images(measure, hand3, rng):
    renderer = silenv.make_renderer(hand3, "fast", (80, 60))
    error = make_error(measure)
    target = error.prepare(renderer.render(hand3.pose_space.sample(rng)))
    poses = hand3.pose_space.sample(rng, 12)
    fused, images = renderer.count(poses, target)
    assert images is None
    reference = count_pixels(renderer.render(poses), target)
    np.testing.assert_array_equal(fused.area, reference.area)
    np.testing.assert_array_equal(fused.inter, reference.inter)
    np.testing.assert_array_equal(fused.xor, xor_count(renderer.render(poses), target.mask))
    np.testing.assert_allclose(error.from_counts(fused, target), error.score(renderer.render(poses), target),
                               rtol=1e-6)
    with_images, kept = renderer.count(poses, target, images=True)
    np.testing.assert_array_equal(kept, renderer.render(poses))
    np.testing.assert_array_equal(with_images.area, fused.area)


def test_shape_changes_are_drawn_at_once():
    scene = silenv.load_scene("hand", cameras=2)
    fast = silenv.make_renderer(scene, "fast", (160, 120))
    ray = silenv.make_renderer(scene, "raycast", (160, 120))
    pose = scene.pose_space.default
    before = fast.render(pose)
    scene.set_shape(scale=1.1, index=1.25)
    try:
        after = fast.render_parts(pose)
        assert _edge_pixels(after, ray.render_parts(pose)) <= 2
        assert np.count_nonzero(after >= 0) > 1.15 * np.count_nonzero(before)
    finally:
        scene.set_shape(scale=1.0, index=1.0)
    np.testing.assert_array_equal(fast.render(pose), before)


def test_unsupported_geoms_fall_back_to_raycast_once_with_the_reason(tmp_path):
    xml = tmp_path / "hfield.xml"
    xml.write_text("""<mujoco><asset><hfield name="h" nrow="3" ncol="3" size="0.1 0.1 0.02 0.01"/></asset>
<worldbody><body name="b"><freejoint/><geom type="hfield" hfield="h"/></body></worldbody></mujoco>""")
    scene = silenv.load_scene(xml)
    with pytest.raises(ValueError, match="geom .* is a hfield, which the 'fast' backend does not draw.*'raycast'"):
        silenv.make_renderer(scene, "fast")
    with pytest.warns(BackendFallbackWarning, match="is a hfield.*slower 'raycast' backend instead"):
        assert silenv.make_renderer(scene).name == "raycast"
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert resolve_backend(scene) == "raycast"  # reported once, not every time
    assert silenv.make_renderer(silenv.load_scene("hand")).name == "fast"


def test_bad_thread_counts_are_refused(hand3):
    with pytest.raises(ValueError, match=r"backend option 'threads' must be from 1 to \d+ \(the cores this process"):
        silenv.make_renderer(hand3, "fast", threads=0)
    with pytest.raises(ValueError, match="parallel_units' must be a whole number of at least 1"):
        silenv.make_renderer(hand3, "fast", parallel_units=0)


def _render_in_child(payload: bytes) -> np.ndarray:
    renderer, poses = pickle.loads(payload)
    return renderer.render(poses)


@pytest.mark.parametrize("method", ["spawn", "fork"])
def test_renders_in_other_processes_after_parallel_use(hand3, method, rng):
    renderer = silenv.make_renderer(hand3, "fast", (80, 60))
    poses = hand3.pose_space.sample(rng, 8)
    here = renderer.render(poses)  # the render pool's helper threads now exist in this process
    with multiprocessing.get_context(method).Pool(1) as pool:
        there = pool.apply(_render_in_child, (pickle.dumps((renderer, poses)),))
    np.testing.assert_array_equal(here, there)


@pytest.mark.parametrize("aspect", [300, 1000])
def test_very_flat_ellipsoids_agree_with_raycast(tmp_path, aspect):
    (tmp_path / "flat.xml").write_text(f"""<mujoco><compiler boundmass="1e-6" boundinertia="1e-12"/><worldbody>
<body name="disc"><freejoint/><geom type="ellipsoid" size="0.3 0.3 {0.3 / aspect}"/></body></worldbody></mujoco>""")
    cam = Camera.look_at("c", (0.05, -0.8, 0.1), (0.0, 0.0, 0.0), 320, 240, fovy_deg=60)
    scene = silenv.load_scene(tmp_path / "flat.xml", cameras=CameraRig([cam]))
    poses = np.repeat(scene.pose_space.default[None], 12, axis=0)
    poses[:, 3:6] = np.random.default_rng(5).uniform(-1.5, 1.5, (12, 3))
    fast = silenv.make_renderer(scene, "fast", (320, 240))
    ray = silenv.make_renderer(scene, "raycast", (320, 240)).render_parts(poses)
    assert _edge_pixels(fast.render_parts(poses), ray) <= 4
    np.testing.assert_array_equal(fast.render(poses), fast.render_parts(poses) >= 0)


MULTI_GEOM = """<mujoco><worldbody><body name="a" pos="0 0 0.5"><freejoint/><geom type="box" size="0.05 0.05 0.05"/>
<body name="b" pos="0.2 0 0"><joint type="ball"/><geom type="sphere" size="0.05" pos="0.02 0 0"/>
<geom type="ellipsoid" size="0.02 0.04 0.06" pos="0 0.1 0" euler="30 0 60"/></body></body></worldbody></mujoco>"""


def test_raycast_culls_with_scaled_bounding_volumes(tmp_path):
    """mj_multiRay culls with each body's bounding-volume hierarchy, which set_shape must keep in step."""
    from silenv.model.shape import update_bvh

    (tmp_path / "multi.xml").write_text(MULTI_GEOM)
    cam = Camera.look_at("c", (0.0, -1.2, 0.6), (0.1, 0.0, 0.5), 160, 120, fovy_deg=50)
    scene = silenv.load_scene(tmp_path / "multi.xml", cameras=CameraRig([cam]))
    compiled = scene.model.bvh_aabb.copy()
    assert scene.model.nbvh > 0
    update_bvh(scene.model)
    np.testing.assert_allclose(scene.model.bvh_aabb, compiled, atol=1e-12)  # the compiler's boxes, recomputed
    scene.set_shape(scale=1.3)
    poses = scene.pose_space.sample(np.random.default_rng(0), 12, spread=0.5)
    ray = silenv.make_renderer(scene, "raycast", (160, 120)).render_parts(poses)
    assert _edge_pixels(silenv.make_renderer(scene, "fast", (160, 120)).render_parts(poses), ray) <= 2


def test_direct_geometry_edits_are_seen_after_geometry_changed():
    scene = silenv.load_scene("hand", cameras=1)
    fast = silenv.make_renderer(scene, "fast", (160, 120))
    pose = scene.pose_space.default
    before = np.count_nonzero(fast.render(pose))
    scene.model.geom_size[:, 0] *= 1.5
    scene.model.geom_rbound[:] *= 1.5
    scene.model.geom_aabb[:, 3:] *= 1.5
    scene.geometry_changed()
    after = fast.render_parts(pose)
    assert np.count_nonzero(after >= 0) > 1.3 * before
    assert _edge_pixels(after, silenv.make_renderer(scene, "raycast", (160, 120)).render_parts(pose)) <= 2


@pytest.mark.parametrize("backend", ["fast", "raycast"])
def test_empty_batches(hand3, backend):
    renderer = silenv.make_renderer(hand3, backend, (80, 60))
    none = np.zeros((0, hand3.pose_space.n_dof))
    assert renderer.render(none).shape == (0, 3, 60, 80) and renderer.render_parts(none).shape == (0, 3, 60, 80)
    counts, images = renderer.count(none, make_error("xor").prepare(renderer.render(hand3.pose_space.default)),
                                    images=True)
    assert counts.xor.shape == (0,) and images.shape == (0, 3, 60, 80)


def test_count_refuses_targets_it_cannot_read(hand3):
    from silenv.rendering.counts import Target

    renderer = silenv.make_renderer(hand3, "fast", (80, 60))
    sil = renderer.render(hand3.pose_space.default)
    with pytest.raises(InputError, match="needs a prepared Target"):
        renderer.count(hand3.pose_space.default, sil)
    with pytest.raises(ValueError, match="weights must be a C-contiguous float32 array of the mask's shape"):
        Target.of(sil, weights=np.ones((1, 1, 1)))
    with pytest.raises(ValueError, match="mask must be a bool array"):
        Target(sil.astype(np.int64), np.zeros(3, dtype=np.int64))
    with pytest.raises(ValueError, match=r"the target has shape \(1, 60, 80\); this renderer draws \(3, 60, 80\)"):
        renderer.count(hand3.pose_space.default, Target.of(sil[:1]))


def test_backend_options_are_checked_after_the_fallback(tmp_path, hand3):
    xml = tmp_path / "hfield.xml"
    xml.write_text("""<mujoco><asset><hfield name="h" nrow="3" ncol="3" size="0.1 0.1 0.02 0.01"/></asset>
<worldbody><body name="b"><freejoint/><geom type="hfield" hfield="h"/></body></worldbody></mujoco>""")
    scene = silenv.load_scene(xml)
    silenv.rendering.factory._fallbacks_reported.clear()  # this test wants to see the warning
    with pytest.warns(BackendFallbackWarning):
        with pytest.raises(ValueError, match=r"no option\(s\) \['parallel_units'\] \(backend 'auto' fell back"):
            silenv.make_renderer(scene, parallel_units=2)
    with pytest.raises(ValueError, match="threads' must be a whole number of threads from 1 to .*got 1.5"):
        silenv.make_renderer(hand3, "fast", threads=1.5)
