"""Real input's translation bounds follow what the cameras see: the model can follow an object across the
whole image (beyond the hand's +-8 cm of synthetic motion), only along the axes the cameras see from the
side, never narrower than the scene's, and only on the axes the scene lets follow the view."""

import json

import cv2
import numpy as np
import pytest

from silenv.cli import main
from silenv.core.exceptions import SceneError
from silenv.model.cameras import Camera, CameraRig
from silenv.model.pose_space import PoseSpace
from silenv.model.scene import load_scene
from silenv.model.view_bounds import widen_translations_to_view
from silenv.rendering import make_renderer


def _bounds(space, name):
    i = space.index(name)
    return float(space.lower[i]), float(space.upper[i])


def test_one_front_camera_widens_the_image_plane_axes_to_its_edges_and_keeps_the_depth():
    scene = load_scene("hand", cameras=["front"])
    space, camera = scene.pose_space, scene.cameras[0]
    before = {n: _bounds(space, n) for n in ("root_tx", "root_ty", "root_tz")}
    widened = widen_translations_to_view(space, scene.cameras)
    assert set(widened) == {"root_tx", "root_tz"}  # the front camera looks along y: its depth stays
    assert _bounds(space, "root_ty") == before["root_ty"]
    centre = space.default[:3]
    for k, name in ((0, "root_tx"), (2, "root_tz")):
        lo, hi = _bounds(space, name)
        assert lo <= before[name][0] and hi >= before[name][1] and (lo, hi) != before[name]
        for end in {lo, hi} - set(before[name]):  # the root placed at a widened bound is on the image's edge
            point = centre.copy()
            point[k] = end
            u, v = camera.project(point[None])[0]
            at, size = (u, camera.width) if k == 0 else (v, camera.height)
            assert min(abs(at + 0.5), abs(at - size + 0.5)) < 1e-6, (name, end, u, v)
    assert widened == {n: _bounds(space, n) for n in widened}


def test_cameras_from_two_sides_widen_every_axis_to_what_both_see_and_never_narrow():
    scene = load_scene("hand", cameras=["front", "side"])
    space = scene.pose_space
    widen_translations_to_view(space, scene.cameras)
    for name in ("root_tx", "root_ty", "root_tz"):
        lo, hi = _bounds(space, name)
        assert lo <= -0.08 and hi >= 0.08
    lo, hi = _bounds(space, "root_tz")
    assert hi > 0.08
    for end in {lo, hi} - {-0.08, 0.08}:  # seen by both cameras: inside both images, on the edge of one
        point = space.default[:3].copy()
        point[2] = end
        vs = [c.project(point[None])[0][1] + 0.5 for c in scene.cameras]  # from the image's top edge
        assert all(-1e-6 <= v <= c.height + 1e-6 for v, c in zip(vs, scene.cameras, strict=True))
        assert min(min(abs(v), abs(v - c.height)) for v, c in zip(vs, scene.cameras, strict=True)) < 1e-6
    narrow = CameraRig([Camera(c.name, c.K * [[3], [3], [1]], c.R, c.t, c.width, c.height) for c in scene.cameras])
    assert widen_translations_to_view(space, narrow) == {}  # a narrower view (3x the focal length) narrows nothing
    assert _bounds(space, "root_tz") == (lo, hi)
    assert space.scene_lower[2] == -0.08 and space.scene_upper[2] == 0.08  # the scene's own, for learned models


def test_one_camera_looking_across_the_floor_axes_widens_neither_so_the_depth_stays_bounded():
    scene = load_scene("hand", cameras=["front"])
    target = scene.pose_space.default[:3]
    oblique = Camera.look_at("oblique", target + [0.28, -0.28, 0.0], target, 160, 120, fovy_deg=40)
    widened = widen_translations_to_view(scene.pose_space, CameraRig([oblique]))
    assert set(widened) == {"root_tz"}  # x and y are each half its depth: moving them slides along its sight
    assert _bounds(scene.pose_space, "root_tx") == _bounds(scene.pose_space, "root_ty") == (-0.08, 0.08)


def test_synthetic_runs_keep_the_scenes_bounds_and_real_input_widens_them(tmp_path):
    from silenv.tracking.build import build

    assert _bounds(build(sequence="flexion", frames=2).model.scene.pose_space, "root_tx") == (-0.08, 0.08)
    folder = tmp_path / "masks"
    folder.mkdir()
    world = make_renderer(load_scene("hand", cameras=["front"]), resolution="80x60")
    assert cv2.imwrite(str(folder / "0.png"), world.render(world.scene.pose_space.default)[0].astype(np.uint8) * 255)
    lo, hi = _bounds(build(sequence=f"masks:{folder}", cameras=1).model.scene.pose_space, "root_tx")
    assert lo < -0.15 and hi > 0.15


def test_the_body_keeps_its_pelvis_height_the_scene_says_which_axes_follow_the_view():
    scene = load_scene("body", cameras=["front"])
    before = _bounds(scene.pose_space, "root_tz")
    widened = widen_translations_to_view(scene.pose_space, scene.cameras)
    assert "root_tz" not in widened and _bounds(scene.pose_space, "root_tz") == before
    assert "root_tx" in widened
    with pytest.raises(SceneError, match=r"'view_bounds' names DOF\(s\) \['index_abd'\] that are not a free"):
        _space_with(["index_abd"])
    with pytest.raises(SceneError, match="must be a list of DOF name patterns"):
        _space_with("root_tx")
    assert _space_with([]).follows_view.size == 0  # a scene may let none follow


def _space_with(view_bounds):
    return PoseSpace(load_scene("hand").model, {"view_bounds": view_bounds})


def test_a_hand_filmed_crossing_the_image_is_followed_past_the_scenes_bounds(tmp_path):
    world = make_renderer(load_scene("hand", cameras=["front", "side"]), resolution="80x60")
    space = world.scene.pose_space
    widen_translations_to_view(space, world.rig)
    frames = 12
    poses = np.repeat(space.default[None], frames, axis=0)
    poses[:, 0] = np.linspace(0.0, 0.15, frames)  # 1.5 cm (7.5 steps) a frame, to twice the scene's 8 cm
    targets = world.render(poses)
    for c, camera in enumerate(world.rig):
        folder = tmp_path / "masks" / camera.name
        folder.mkdir(parents=True)
        for f in range(frames):
            assert cv2.imwrite(str(folder / f"{f:03d}.png"), targets[f, c].astype(np.uint8) * 255)
        CameraRig([camera]).save(folder / "calibration.yaml")
    out = tmp_path / "run"
    assert main(["track", "--masks", str(tmp_path / "masks"), "--resolution", "80x60", "--budget", "150",
                 "--quiet", "--no-video", "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["min_iou"] > 0.85, summary["min_iou"]
    last = np.genfromtxt(out / "metrics.csv", delimiter=",", names=True)[-1]
    assert last["pose_mm_root_tx"] == pytest.approx(150.0, abs=6.0)  # past the scene's 80 mm
