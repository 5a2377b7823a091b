import json

import cv2
import mujoco
import numpy as np
import pytest

import silenv
from silenv.model.cameras import CalibrationError, Camera, CameraRig

SPHERE_XML = """<mujoco><worldbody><body name="ball"><freejoint name="root"/><geom name="ball" size="0.02"/></body>
<camera name="mjcam" pos="0.146 -0.583 0.05" xyaxes="0.97 0.243 0 0 0 1" fovy="35"/></worldbody></mujoco>"""


@pytest.fixture
def sphere_scene_path(tmp_path):
    (tmp_path / "sphere.xml").write_text(SPHERE_XML)
    desc = {"mjcf": "sphere.xml", "dofs": {"bounds": {"root_t?": [-0.5, 0.5]}}}
    (tmp_path / "sphere.json").write_text(json.dumps(desc))
    return tmp_path / "sphere.json"


def _rig(width=160, height=120, cx=61.3, cy=71.8, fx=300.0, fy=300.0, dist=()):
    cam = Camera.look_at("c", eye=(0.0, -1.0, 0.0), target=(0.0, 0.0, 0.0), width=width, height=height,
                         fx=fx, fy=fy, cx=cx, cy=cy)
    return CameraRig([Camera(cam.name, cam.K, cam.R, cam.t, width, height, np.asarray(dist, dtype=float))])


def _centroid(mask: np.ndarray) -> np.ndarray:
    v, u = np.nonzero(mask)
    return np.array([u.mean(), v.mean()])


@pytest.mark.parametrize("backend", ["raycast", "mujoco"])
def test_render_agrees_with_cv2_project_points_off_centre(sphere_scene_path, backend, request):
    if backend == "mujoco":
        request.getfixturevalue("gl_ok")
    rig = _rig()
    scene = silenv.load_scene(sphere_scene_path, cameras=rig)
    renderer = silenv.make_renderer(scene, backend, (160, 120))
    for xyz in [(0.0, 0.0, 0.0), (0.12, 0.05, -0.08), (-0.15, -0.1, 0.1)]:
        pose = scene.pose_space.default.copy()
        pose[:3] = xyz
        sil = renderer.render(pose)[0]
        expected = rig[0].project(np.array([xyz]))[0]
        np.testing.assert_allclose(_centroid(sil), expected, atol=0.2)


def test_raycast_follows_lens_distortion(sphere_scene_path):
    rig = _rig(dist=(-0.5, 0.1, 0.002, -0.001, 0.0))
    scene = silenv.load_scene(sphere_scene_path, cameras=rig)
    renderer = silenv.make_renderer(scene, "raycast", (160, 120))
    pose = scene.pose_space.default.copy()
    pose[:3] = (0.14, -0.4, 0.10)  # near and off-axis, where distortion moves the image by pixels
    expected = rig[0].project(pose[None, :3])[0]
    undistorted = _rig()[0].project(pose[None, :3])[0]
    assert np.linalg.norm(expected - undistorted) > 3
    np.testing.assert_allclose(_centroid(renderer.render(pose)[0]), expected, atol=0.3)
    with pytest.raises(ValueError, match="lens distortion"):
        silenv.make_renderer(scene, "mujoco", (160, 120))


def test_mujoco_backend_refuses_non_square_pixels(sphere_scene_path):
    scene = silenv.load_scene(sphere_scene_path, cameras=_rig(fx=310.0))
    with pytest.raises(ValueError, match="fx=310.0000 != fy=300.0000"):
        silenv.make_renderer(scene, "mujoco", (160, 120))


def test_mjcf_cameras_match_mujocos_own_renderer(sphere_scene_path, gl_ok):
    scene = silenv.load_scene(sphere_scene_path, cameras="mjcf")
    assert scene.cameras.names == ["mjcam"]
    ours = silenv.make_renderer(scene, "mujoco", (160, 120)).render(scene.pose_space.default)[0]
    model = scene.model
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    with mujoco.Renderer(model, 120, 160) as theirs:
        theirs.enable_segmentation_rendering()
        theirs.update_scene(data, camera="mjcam")
        seg = theirs.render()[..., 0] >= 0
    assert seg.sum() > 50
    assert (ours & seg).sum() / (ours | seg).sum() > 0.97


@pytest.mark.parametrize("suffix", [".yaml", ".json", ".xml"])
def test_calibration_file_round_trip(tmp_path, suffix, hand3):
    rig = CameraRig([*_rig(dist=(0.1, -0.02, 0.001, 0.0, 0.003)), *hand3.cameras.at_resolution(160, 120)[:2]])
    path = tmp_path / f"rig{suffix}"
    rig.save(path)
    back = CameraRig.load(path)
    assert back.names == rig.names
    for a, b in zip(rig, back, strict=True):
        np.testing.assert_allclose(a.K, b.K)
        np.testing.assert_allclose(a.R, b.R)
        np.testing.assert_allclose(a.t, b.t)
        np.testing.assert_allclose(a.dist, b.dist)
        assert (a.width, a.height) == (b.width, b.height)


def test_single_camera_file_with_rvec_and_tvec(tmp_path):
    cam = _rig()[0]
    path = tmp_path / "one.yaml"
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    fs.write("camera_matrix", cam.K)
    fs.write("dist_coeffs", np.zeros((1, 5)))
    fs.write("rvec", cv2.Rodrigues(cam.R)[0])
    fs.write("tvec", cam.t.reshape(3, 1))
    fs.write("image_size", np.array([[160, 120]], dtype=np.float64))
    fs.release()
    back = CameraRig.load(path)[0]
    np.testing.assert_allclose(back.R, cam.R, atol=1e-12)
    np.testing.assert_allclose(back.project([[0.05, 0.02, 0.01]]), cam.project([[0.05, 0.02, 0.01]]))


def test_calibration_errors(tmp_path):
    path = tmp_path / "nok.yaml"
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    fs.write("camera_matrix", np.eye(3))
    fs.write("image_width", 160)
    fs.write("image_height", 120)
    fs.release()
    with pytest.raises(CalibrationError, match="has no rotation"):
        CameraRig.load(path)
    with pytest.raises(CalibrationError, match="does not exist"):
        CameraRig.load(tmp_path / "missing.yaml")
    (tmp_path / "junk.yaml").write_text("this: [is not: valid")
    with pytest.raises(CalibrationError, match="not a readable OpenCV FileStorage"):
        CameraRig.load(tmp_path / "junk.yaml")


def test_resolution_must_scale_the_calibration_uniformly(hand3):
    with pytest.raises(CalibrationError, match="another aspect ratio"):
        silenv.make_renderer(hand3, "raycast", (100, 60))
    half = hand3.cameras.at_resolution(80, 60)[0]
    full = hand3.cameras[0]
    assert half.fx == full.fx / 2
    assert half.cx == pytest.approx((full.cx + 0.5) / 2 - 0.5)
    np.testing.assert_allclose(half.project([[0, 0, 0.1]]), (full.project([[0, 0, 0.1]]) + 0.5) / 2 - 0.5)


def test_loading_a_calibration_file_as_cameras(tmp_path, hand3):
    path = tmp_path / "lab.yaml"
    hand3.cameras[1:].save(path)
    scene = silenv.load_scene("hand", cameras=str(path))
    assert scene.cameras.names == ["side", "top"]
