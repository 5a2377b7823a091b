"""Third-party MJCF: gymnasium's humanoid and a mesh arm on a fixed base among scenery load, render and track.

``fixed_mesh_arm.xml`` hangs from a mount welded to a table (no free joint), is made of inline meshes
(two of its links share one) and stands before a wall on a floor; none of that scenery may show.
"""

import json
import os
import re
from pathlib import Path

import gymnasium
import mujoco
import numpy as np
import pytest

import silenv
from silenv.cli import main
from silenv.model.cameras import Camera, CameraRig
from silenv.model.scene import SceneError

DATA = os.path.join(os.path.dirname(__file__), "data")
ARM = os.path.join(DATA, "fixed_mesh_arm.xml")
HUMANOID = os.path.join(os.path.dirname(gymnasium.__file__), "envs", "mujoco", "assets", "humanoid.xml")
SCENERY = ("floor", "wall", "table")


def _iou(a: np.ndarray, b: np.ndarray) -> float:
    return float((a & b).sum() / (a | b).sum())


def _arm_without_scenery(tmp_path) -> str:
    text = Path(ARM).read_text()
    for name in SCENERY:
        text, n = re.subn(rf'\s*<geom name="{name}"[^>]*/>', "", text)
        assert n == 1
    path = tmp_path / "arm_alone.xml"
    path.write_text(text)
    return str(path)


def _hand_camera(scene: silenv.Scene) -> CameraRig:
    """A narrow camera 1 m from the hand along its thinnest axis, so its area grows as its size squared."""
    m, d = scene.model, mujoco.MjData(scene.model)
    mujoco.mj_kinematics(m, d)
    hand = m.geom("hand").id
    frame = d.geom_xmat[hand].reshape(3, 3)
    centre = d.geom_xpos[hand] + frame @ m.geom_aabb[hand, :3]
    eye = centre + frame[:, np.argmin(m.geom_aabb[hand, 3:])]
    return CameraRig([Camera.look_at("hand", eye, centre, 160, 120, fovy_deg=14)])


# --- shape parameters on meshes --------------------------------------------------------------------------
@pytest.mark.parametrize("backend", ["fast", "raycast", "mujoco"])
def test_a_scaled_mesh_segment_grows_as_its_scale_squared_and_resets_exactly(backend, request):
    if backend == "mujoco":
        request.getfixturevalue("gl_ok")
    scene = silenv.load_scene(ARM, cameras=1)
    scene.cameras = _hand_camera(scene)
    pose = scene.pose_space.default
    hand = scene.part_names.index("hand")
    model = scene.model
    saved = {key: getattr(model, key).copy() for key in ("mesh_vert", "geom_aabb", "geom_rbound", "bvh_aabb")}
    renderer = silenv.make_renderer(scene, backend, (160, 120))
    before = renderer.render_parts(pose)[0]
    assert (before == hand).sum() > 2000
    scene.set_shape(hand=1.2)
    # the mujoco backend uploads meshes when its GL context is made: a new renderer sees the new vertices
    after = silenv.make_renderer(scene, backend, (160, 120)).render_parts(pose)[0]
    assert (after == hand).sum() / (before == hand).sum() == pytest.approx(1.2**2, rel=0.04)  # 1.466 at 160x120
    reference = silenv.make_renderer(scene, "raycast", (160, 120)).render(pose)[0]
    assert _iou(after >= 0, reference) > 0.97  # fast and raycast: 1.0; mujoco: 0.9998
    if backend != "mujoco":
        np.testing.assert_array_equal(renderer.render_parts(pose)[0], after)  # the same renderer follows
    scene.set_shape(hand=1.0)
    for key, value in saved.items():
        np.testing.assert_array_equal(getattr(model, key), value, err_msg=key)
    np.testing.assert_array_equal(silenv.make_renderer(scene, backend, (160, 120)).render_parts(pose)[0], before)


def test_a_mujoco_renderer_made_before_a_mesh_is_scaled_draws_the_new_mesh(gl_ok):
    scene = silenv.load_scene(ARM, cameras=1)
    scene.cameras = _hand_camera(scene)
    pose = scene.pose_space.default
    warm = silenv.make_renderer(scene, "mujoco", (160, 120))
    original = warm.render(pose)
    scene.set_shape(hand=1.2)
    scaled = warm.render(pose)
    np.testing.assert_array_equal(scaled, silenv.make_renderer(scene, "mujoco", (160, 120)).render(pose))
    assert np.count_nonzero(scaled) > np.count_nonzero(original)


def test_a_mesh_shared_by_segments_scales_only_alike(tmp_path):
    scene = silenv.load_scene(ARM, cameras=1)
    assert scene.shape.segments.keys() == {"upper_arm+forearm", "hand"}  # the bodies sharing 'link'; no mount
    vertices = scene.model.mesh_vert.copy()
    scene.set_shape({"upper_arm+forearm": 1.2})
    link = scene.model.mesh("link")
    rows = slice(int(link.vertadr[0]), int(link.vertadr[0] + link.vertnum[0]))
    np.testing.assert_allclose(scene.model.mesh_vert[rows], 1.2 * vertices[rows], rtol=1e-6)
    description = tmp_path / "split.json"  # a description may split them: then they must scale alike
    description.write_text(json.dumps({"mjcf": ARM, "segments": {"upper_arm": ["upper_arm"],
                                                                 "forearm": ["forearm"], "hand": ["hand"]}}))
    split = silenv.load_scene(str(description), cameras=1)
    with pytest.raises(SceneError, match=r"mesh 'link' is shared .*geom 'upper_arm' on body 'upper_arm' \(x1.2\), "
                                         r"geom 'forearm' on body 'forearm' \(x1\)"):
        split.set_shape(upper_arm=1.2)
    np.testing.assert_array_equal(split.model.mesh_vert, vertices)  # a refusal changes nothing
    assert split.shape.values["upper_arm"] == 1.0
    split.set_shape(upper_arm=1.2, forearm=1.2)
    np.testing.assert_allclose(split.model.mesh_vert[rows], 1.2 * vertices[rows], rtol=1e-6)
    split.set_shape(upper_arm=1.0, forearm=1.0, scale=0.9)  # the global scale scales every mesh alike


HFIELD_XML = """<mujoco><asset><hfield name="bumps" nrow="3" ncol="3" size="0.1 0.1 0.02 0.01"/></asset>
<worldbody><geom name="floor" type="plane" size="1 1 0.1"/>
<body name="paddle" pos="0 0 0.5"><joint name="swing" axis="1 0 0"/><geom name="pad" type="hfield" hfield="bumps"/>
<geom name="grip" type="capsule" size="0.02 0.05"/>
<body name="tip" pos="0 0 0.2"><joint name="bend" axis="1 0 0"/><geom name="ball" size="0.03"/></body></body>
</worldbody></mujoco>"""


def test_geoms_that_cannot_be_scaled_are_refused_with_the_reason(tmp_path):
    path = tmp_path / "hfield.xml"
    path.write_text(HFIELD_XML)
    scene = silenv.load_scene(path, cameras=1)
    for change, named in (({"paddle": 1.1}, "'paddle'"), ({"scale": 1.1}, "'scale'")):
        with pytest.raises(SceneError, match=rf"geom 'pad' on body 'paddle', scaled by \[{named}\]: a height field "
                                             r"is sized by its asset"):
            scene.set_shape(change)
    scene.set_shape(tip=1.3)  # the floor plane and the height field elsewhere do not stand in the way


# --- scenery, pose space and cameras of the fixed-base mesh arm -------------------------------------------
@pytest.mark.parametrize("backend", ["fast", "raycast", "mujoco"])
def test_the_scenery_never_shows_in_a_silhouette(backend, tmp_path, rng, request):
    if backend == "mujoco":
        request.getfixturevalue("gl_ok")
    scene = silenv.load_scene(ARM, cameras=3)
    alone = silenv.load_scene(_arm_without_scenery(tmp_path), cameras=3)
    alone.cameras = scene.cameras
    # the scenery is in view: rays that may hit static geoms mostly end on the floor, the wall or the table
    m, d = scene.model, mujoco.MjData(scene.model)
    mujoco.mj_kinematics(m, d)
    scenery = [m.geom(name).id for name in SCENERY]
    for cam in scene.cameras.at_resolution(80, 60):
        rays = np.ascontiguousarray(cam.pixel_rays().ravel())
        geomid, dist = np.empty(80 * 60, dtype=np.int32), np.empty(80 * 60)
        mujoco.mj_multiRay(m, d, np.ascontiguousarray(cam.center), rays, None, 1, -1, geomid, dist, None, 80 * 60,
                           1e6)
        assert np.isin(geomid, scenery).mean() > 0.5, cam.name
    poses = np.vstack([scene.pose_space.default, scene.pose_space.sample(rng, 4)])
    sils = silenv.make_renderer(scene, backend, (80, 60)).render(poses)
    np.testing.assert_array_equal(sils, silenv.make_renderer(alone, backend, (80, 60)).render(poses))
    assert 0.005 < sils.mean() < 0.2


def test_a_fixed_base_has_no_free_dofs_and_levels_follow_the_tree():
    scene = silenv.load_scene(ARM, cameras=3)
    space = scene.pose_space
    assert space.level_names() == [["shoulder_yaw", "shoulder_pitch"], ["elbow"], ["wrist_flex", "wrist_twist"]]
    assert set(space.kinds) == {"rotation"} and space.n_dof == scene.model.nv == 5
    np.testing.assert_allclose(np.degrees(space.upper), [90, 60, 100, 70, 90])
    assert scene.part_names == ["upper_arm", "forearm", "hand"]  # the mount is welded to the world: scenery
    sils = silenv.make_renderer(scene, "fast", (80, 60)).render(space.default)
    for sil in sils:  # the automatic rig frames the arm, not the room around it
        assert sil.mean() > 0.02
        assert not (sil[0].any() or sil[-1].any() or sil[:, 0].any() or sil[:, -1].any())


def test_derived_translations_follow_the_objects_extent_not_the_floors():
    scene = silenv.load_scene(HUMANOID, cameras=2)
    space = scene.pose_space
    lo, hi = scene.bounding_box(space.default)
    extent = float(np.linalg.norm(hi - lo))
    assert extent < 0.6 * scene.model.stat.extent  # MuJoCo's counts the floor: 4 m, 1.6 m without it
    t = space.match("root_t?")
    np.testing.assert_allclose(space.steps[t], 0.01 * extent, rtol=1e-3)  # at qpos0, here at the default pose
    np.testing.assert_allclose(space.upper[t] - space.lower[t], 2 * extent, rtol=1e-3)
    np.testing.assert_allclose(space.steps[space.match("root_r?")], 0.02)  # 1 step at the far end, extent / 2 away
    np.testing.assert_allclose(space.steps[space.match("*knee")], np.radians(3.0))


# --- tracking through the CLI -----------------------------------------------------------------------------
@pytest.mark.parametrize("mjcf, threshold", [(ARM, 0.9), (HUMANOID, 0.8)], ids=["fixed_mesh_arm", "humanoid"])
def test_silenv_track_follows_a_random_motion_of_a_bare_mjcf(tmp_path, mjcf, threshold):
    out = tmp_path / "run"
    assert main(["track", "--scene", mjcf, "--sequence", "random", "--frames", "15", "--out", str(out), "--quiet",
                 "--no-video"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["frames"] == 15 and summary["backend"] == "fast"
    assert summary["mean_iou"] > threshold
