import numpy as np
import pytest

import silenv
from silenv.core.exceptions import SilenvWarning
from silenv.model.cameras import CalibrationError
from silenv.model.scene import SceneError


def test_unknown_scene_lists_the_builtin_ones():
    with pytest.raises(SceneError, match=r"unknown scene 'hnd'.*\['body', 'hand'\]"):
        silenv.load_scene("hnd")


def test_missing_and_malformed_mjcf(tmp_path):
    with pytest.raises(SceneError, match="does not exist"):
        silenv.load_scene(tmp_path / "nothing.xml")
    bad = tmp_path / "bad.xml"
    bad.write_text("<mujoco><worldbody><body><geom type='sphere'/></body></worldbody>")
    with pytest.raises(SceneError, match="could not load MJCF .*bad.xml"):
        silenv.load_scene(bad)


def test_camera_selection_errors(hand3):
    with pytest.raises(CalibrationError, match="asked for 4 cameras; this rig has 1 to 3"):
        silenv.load_scene("hand", cameras=4)
    with pytest.raises(CalibrationError, match="unknown camera"):
        silenv.load_scene("hand", cameras=["front", "back"])
    assert silenv.load_scene("hand", cameras=["side", "front"]).cameras.names == ["side", "front"]
    assert hand3.cameras.names == ["front", "side", "top"]


def test_shape_parameters_change_the_silhouette_and_reset_exactly():
    scene = silenv.load_scene("hand", cameras=1)
    renderer = silenv.make_renderer(scene, "raycast", (160, 120))
    pose = scene.pose_space.default
    base = renderer.render(pose)
    scene.set_shape(index=1.3)
    longer = renderer.render(pose)
    assert longer.sum() > base.sum() + 10
    assert np.all(longer[base])  # the longer finger covers the original one
    scene.set_shape(scale=1.1, index=1.0)
    bigger = renderer.render(pose)
    assert bigger.sum() > 1.15 * base.sum()
    tips_before = scene.keypoints(pose)
    scene.set_shape(scale=1.0)
    np.testing.assert_array_equal(renderer.render(pose), base)
    assert not np.allclose(scene.keypoints(pose), tips_before)
    assert scene.shape.names == ["scale", "palm", "thumb", "index", "middle", "ring", "little"]


def test_shape_parameter_errors():
    scene = silenv.load_scene("body", cameras=1)
    with pytest.raises(SceneError, match="unknown shape parameter"):
        scene.set_shape(tail=2.0)
    with pytest.raises(ValueError, match="must be a scale from 0.1 to 10"):
        scene.set_shape(left_arm=0.0)
    with pytest.raises(ValueError, match=r"a scale from 0.1 to 10 \(1 is the model as it is\), got 1000000000.0"):
        scene.set_shape(scale=1e9)


def test_fingers_separate_at_160x120(hand3):
    """Across the middle phalanges the front camera sees four fingers, plus the thumb lower down."""
    sil = silenv.make_renderer(hand3, "raycast", (160, 120)).render(hand3.pose_space.default)[0]
    runs = [int(np.sum(np.diff(np.concatenate([[0], row.astype(int), [0]])) == 1)) for row in sil]
    assert max(runs) == 5 and runs.count(4) >= 8


def test_keypoints_are_joint_centres_and_sites(body3):
    pts = body3.keypoints(body3.pose_space.default)
    assert pts.shape == (len(body3.keypoint_names), 3)
    head_top = pts[body3.keypoint_names.index("head_top")]
    assert 1.70 < head_top[2] < 1.80  # an adult of about 1.75 m


def test_a_copy_has_its_own_model_with_the_same_geometry_and_shape():
    scene = silenv.load_scene("hand", cameras=1)
    scene.set_shape(index=1.2)
    scene.model.geom_size[:, 0] *= 1.1  # a direct edit, announced
    scene.geometry_changed()
    twin = scene.copy()
    assert twin.model is not scene.model and twin.shape.values == scene.shape.values
    pose = scene.pose_space.default
    fast = silenv.make_renderer(scene, "fast", (80, 60))
    before = fast.render(pose)
    np.testing.assert_array_equal(silenv.make_renderer(twin, "fast", (80, 60)).render(pose), before)
    twin.set_shape(scale=1.3)
    assert scene.shape.values["scale"] == 1.0
    np.testing.assert_array_equal(fast.render(pose), before)  # the original is untouched by the copy's change


TETRAHEDRON = "v 0 0 0\nv 0.1 0 0\nv 0 0.1 0\nv 0 0 0.1\nf 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n"
BODY = '<worldbody><body name="b"><joint name="j" type="hinge"/><geom type="mesh" mesh="m"/></body></worldbody>'
MESH = '<asset><mesh name="m" file="{}"/></asset>'

# layouts of an MJCF (main.xml) and the files it names: each file exists only where MuJoCo reads it
LAYOUTS = {
    "compiler folders, assets in an include": {
        "main.xml": f'<mujoco><compiler meshdir="assets/meshes" texturedir="assets/textures"/>'
                    f'<include file="parts/assets.xml"/>{BODY}</mujoco>',
        "parts/assets.xml": '<mujoco><asset><mesh name="m" file="tet.obj"/><texture name="grid" type="2d" '
                            'file="grid.png"/></asset></mujoco>',
        "assets/meshes/tet.obj": TETRAHEDRON, "assets/textures/grid.png": "png"},
    "a nested include and a mesh found from the folder of the file naming them": {
        "main.xml": f'<mujoco><include file="sub/b.xml"/>{BODY}</mujoco>',
        "sub/b.xml": '<mujoco><include file="c.xml"/></mujoco>',
        "sub/c.xml": f'<mujoco>{MESH.format("m.obj")}</mujoco>', "sub/m.obj": TETRAHEDRON},
    "the last compiler wins, includes in place": {
        "main.xml": f'<mujoco><include file="base.xml"/><compiler meshdir="y"/>{MESH.format("m.obj")}{BODY}</mujoco>',
        "base.xml": '<mujoco><compiler meshdir="x"/></mujoco>', "y/m.obj": TETRAHEDRON},
    "a comment with -- in it (MuJoCo takes it)": {
        "main.xml": f'<mujoco><!-- v2 -- longer link -->{MESH.format("m.obj")}{BODY}</mujoco>', "m.obj": TETRAHEDRON},
    "-- in a comment and <!-- in CDATA": {
        "main.xml": f'<mujoco><!-- v2 -- longer --><![CDATA[ <!-- ]]><include file="c.xml"/><![CDATA[ --> ]]>'
                    f'{BODY}</mujoco>',
        "c.xml": f'<mujoco>{MESH.format("m.obj")}</mujoco>', "m.obj": TETRAHEDRON},
    "strippath keeps the file's name": {
        "main.xml": f'<mujoco><compiler meshdir="meshes" strippath="true"/>{MESH.format("a/m.obj")}{BODY}</mujoco>',
        "meshes/m.obj": TETRAHEDRON},
}


@pytest.mark.parametrize("layout", LAYOUTS)
def test_scene_files_list_what_mujoco_reads(tmp_path, layout):
    """A sweep reruns a run when a scene's files change: every file MuJoCo reads for an MJCF is listed (each placed
    only where MuJoCo reads it, and loading checks it is there), the description and its MJCF first."""
    import json

    import cv2
    import mujoco

    from silenv.model.scene import scene_files

    for name, text in LAYOUTS[layout].items():
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        if name.endswith(".png"):
            cv2.imwrite(str(tmp_path / name), np.zeros((4, 4, 3), np.uint8))
        else:
            (tmp_path / name).write_text(text)
    main = tmp_path / "main.xml"
    mujoco.MjModel.from_xml_path(str(main))  # each file is where MuJoCo looks for it
    listed = scene_files(main)
    assert listed[0] == main and {tmp_path / name for name in LAYOUTS[layout]} <= set(listed)
    assert len(listed) == len(set(listed))
    description = tmp_path / "arm.json"
    description.write_text(json.dumps({"mjcf": "main.xml"}))
    assert scene_files(description) == [description, *listed]


def test_scene_files_of_names_and_broken_files(tmp_path):
    from silenv.model.scene import scene_files

    assert scene_files("hand") == []  # the package's: changes only with silenv's version
    (tmp_path / "broken.xml").write_text("<mujoco><include file=")
    with pytest.warns(SilenvWarning, match=r"cannot list the files .*broken.xml names .*: a sweep will not notice"):
        assert scene_files(tmp_path / "broken.xml") == [tmp_path / "broken.xml"]  # loading it says what is wrong
    (tmp_path / "latin.json").write_bytes(b'{"mjcf": "caf\xe9.xml"}')
    assert scene_files(tmp_path / "latin.json") == [tmp_path / "latin.json"]
    with pytest.raises(SceneError, match=r"latin.json is not UTF-8 text .*; save it as UTF-8 JSON"):
        silenv.load_scene(tmp_path / "latin.json")


def test_scene_files_take_the_place_mujoco_reads_and_keep_a_linked_mjcf(tmp_path):
    """A file where MuJoCo would look second does not count while the first place holds one; a description's
    MJCF that is a link is read next to the link, as a bare MJCF path is."""
    import json

    import mujoco

    from silenv.model.scene import scene_files

    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "part.xml").write_text(f'<mujoco>{MESH.format("m.obj")}</mujoco>')
    main = tmp_path / "main.xml"
    main.write_text(f'<mujoco><include file="sub/part.xml"/>{BODY}</mujoco>')
    (tmp_path / "m.obj").write_text(TETRAHEDRON)
    assert scene_files(main) == [main, tmp_path / "sub" / "part.xml", tmp_path / "m.obj"]
    (tmp_path / "sub" / "m.obj").write_text(TETRAHEDRON)  # hidden by the first place: never read
    assert scene_files(main)[-1] == tmp_path / "m.obj"
    (tmp_path / "m.obj").unlink()
    mujoco.MjModel.from_xml_path(str(main))  # now read from the naming file's folder
    assert scene_files(main)[-1] == tmp_path / "sub" / "m.obj"

    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    (elsewhere / "main.xml").write_text(main.read_text())
    (tmp_path / "linked.xml").symlink_to(elsewhere / "main.xml")
    (tmp_path / "arm.json").write_text(json.dumps({"mjcf": "linked.xml"}))
    assert silenv.load_scene(tmp_path / "arm.json").pose_space.n_dof == 1  # its include is found next to the link
    assert scene_files(tmp_path / "arm.json")[1:3] == [tmp_path / "linked.xml", tmp_path / "sub" / "part.xml"]


def test_a_file_named_like_a_built_in_scene_says_it_hides_it(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "hand").write_text("junk")
    with pytest.raises(SceneError, match=r"could not load MJCF hand: .* \(a file named hand where the scene is read "
                                         r"is taken before the built-in scene hand: rename the file"):
        silenv.load_scene("hand")
    (tmp_path / "hand").unlink()
    assert silenv.load_scene("hand").name == "hand"
