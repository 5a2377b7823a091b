"""The 3D view in rerun: ``silenv track --save-rrd`` writes a recording that reads back frame by frame, the
geoms it draws sit where MuJoCo puts them, and without rerun-sdk, a display or the viewer's command it says
what to do in one line. Only the test of a missing rerun-sdk runs where it is not installed."""

import csv
import importlib.util
import json
import sys
from collections import defaultdict
from pathlib import Path

import mujoco
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import silenv
from silenv.cli import main
from silenv.core.exceptions import OutputError
from silenv.output.rerun_view import IMAGE_KINDS, RerunView
from silenv.tracking.session import FrameRecord

needs_rerun = pytest.mark.skipif(importlib.util.find_spec("rerun") is None,
                                 reason="rerun-sdk is not installed (pip install 'silenv[rerun]')")
MIXED = str(Path(__file__).parent / "data" / "mixed_mesh.xml")  # every geom type the fast backend draws


def _rows(path):
    """Every row of a .rrd file by entity path, static rows included (in no particular order)."""
    import rerun

    rows = defaultdict(list)
    for chunk in rerun.chunk.RrdReader(path).stream().to_chunks():
        rows[chunk.entity_path].extend(chunk.to_record_batch().to_pylist())
    return rows


def _static(rows):
    """The components of an entity's static rows, each row's one instance (they may come in one or several rows)."""
    return {name: value[0] for row in rows for name, value in row.items() if isinstance(value, list)}


def _by_frame(rows, component):
    """``{frame: value}`` of one component of an entity's rows on the ``frame`` timeline."""
    return {row["frame"]: row[component] for row in rows if row.get("frame") is not None}


@needs_rerun
def test_track_saves_a_recording_of_every_frame(tmp_path, capsys):
    rrd, out = tmp_path / "view" / "run.rrd", tmp_path / "run"
    assert main(["track", "--frames", "4", "--budget", "50", "--fps", "10", "--init-noise", "2", "--no-video",
                 "--quiet", "--save-rrd", str(rrd), "--out", str(out)]) == 0
    assert f"wrote {rrd}; open it with: rerun {rrd}" in capsys.readouterr().out
    summary = json.loads((out / "summary.json").read_text())
    cameras, (width, height) = summary["cameras"], summary["resolution"]
    with (out / "metrics.csv").open() as fh:
        metrics = list(csv.DictReader(fh))
    frames = [int(row["frame"]) for row in metrics]
    assert frames == [0, 1, 2, 3]

    rows = _rows(rrd)
    per_frame = [f"/cameras/{c}/{kind}" for c in cameras for kind in IMAGE_KINDS] + [
        "/world/tracked/capsules", "/world/truth/capsules", "/metrics/error", "/metrics/iou",
        *[f"/metrics/camera_iou/{c}" for c in cameras]]
    for path in per_frame:
        assert sorted(row["frame"] for row in rows[path]) == frames, path  # one row per frame, no more
    for row in rows["/metrics/error"]:
        assert row["time"].total_seconds() == pytest.approx(row["frame"] / 10)

    errors = _by_frame(rows["/metrics/error"], "Scalars:scalars")
    assert [errors[f][0] for f in frames] == [float(row["error"]) for row in metrics]  # xor: whole numbers, exact
    ious = _by_frame(rows["/metrics/iou"], "Scalars:scalars")
    assert [float(f"{ious[f][0]:.6g}") for f in frames] == [float(row["iou"]) for row in metrics]
    assert any(float(row["error"]) > 0 for row in metrics)  # the start was off: the overlay has two colours

    for camera in cameras:
        for kind, channels in zip(IMAGE_KINDS, (1, 1, 3), strict=True):
            for row in rows[f"/cameras/{camera}/{kind}"]:
                (fmt,) = row["Image:format"]
                assert (fmt["width"], fmt["height"]) == (width, height)
                assert len(row["Image:buffer"][0]) == width * height * channels
        assert _static(rows[f"/world/cameras/{camera}"])["Pinhole:resolution"] == [width, height]


_KINDS = {"capsules": ("Capsules3D", [mujoco.mjtGeom.mjGEOM_CAPSULE]),
          "ellipsoids": ("Ellipsoids3D", [mujoco.mjtGeom.mjGEOM_SPHERE, mujoco.mjtGeom.mjGEOM_ELLIPSOID]),
          "boxes": ("Boxes3D", [mujoco.mjtGeom.mjGEOM_BOX]),
          "cylinders": ("Cylinders3D", [mujoco.mjtGeom.mjGEOM_CYLINDER]),
          "meshes": ("Mesh3D", [mujoco.mjtGeom.mjGEOM_MESH])}


@needs_rerun
@pytest.mark.parametrize("scene_name", ["hand", "body", MIXED], ids=["hand", "body", "mixed_mesh"])
def test_the_geoms_sit_where_mujoco_poses_them(tmp_path, scene_name):
    """Every primitive kind's centre, orientation and size against ``mj_kinematics``, tracked and true; the
    mixed scene has every kind (sphere, capsule, ellipsoid, cylinder, box, meshes)."""
    run = silenv.build(scene=scene_name, sequence="random", frames=2, resolution="40x30", cameras=1)
    scene = run.model.scene
    model, geoms = scene.model, scene.kinematics.geoms
    poses = scene.pose_space.sample(np.random.default_rng(1), 2)
    path = tmp_path / "view.rrd"
    view = RerunView(save=path)
    view.start(run.model, run.sequence)
    view.log_frame(FrameRecord(0, poses[0], 5.0, 5, 0.5, 1, 1, 0.0, truth=poses[1]))
    view.close()

    rows = _rows(path)
    data = mujoco.MjData(model)
    for entity, pose in (("tracked", poses[0]), ("truth", poses[1])):
        data.qpos[:] = scene.pose_space.to_qpos(pose)
        mujoco.mj_kinematics(model, data)
        drawn = 0
        for kind, (archetype, types) in _KINDS.items():
            members = geoms[np.isin(model.geom_type[geoms], [int(t) for t in types])]
            if not members.size:
                assert f"/world/{entity}/{kind}" not in rows
                continue
            (row,) = rows[f"/world/{entity}/{kind}"]
            component = {name.partition(":")[2]: np.array(value, dtype=np.float64) for name, value in row.items()
                         if name.startswith(f"{archetype}:") and value is not None}
            size = model.geom_size[members]
            if kind == "meshes":
                local = [model.mesh_vert[model.mesh_vertadr[m]:model.mesh_vertadr[m] + model.mesh_vertnum[m]]
                         for m in model.geom_dataid[members]]
                expected = np.concatenate([data.geom_xpos[g] + v @ data.geom_xmat[g].reshape(3, 3).T
                                           for g, v in zip(members, local, strict=True)])
                np.testing.assert_allclose(component["vertex_positions"], expected, atol=1e-5)
                drawn += members.size
                continue
            rotation = Rotation.from_quat(component["quaternions"]).as_matrix()
            np.testing.assert_allclose(rotation, data.geom_xmat[members].reshape(-1, 3, 3), atol=1e-5)
            if kind == "capsules":  # rerun's capsule starts at its translation and runs along its +z
                lengths = component["lengths"]
                centres = component["translations"] + rotation[:, :, 2] * lengths[:, None] / 2
            else:
                centres = component["centers"]
            np.testing.assert_allclose(centres, data.geom_xpos[members], atol=1e-5)
            if kind in ("capsules", "cylinders"):
                np.testing.assert_allclose(component["lengths"], 2 * size[:, 1], rtol=1e-6)
                np.testing.assert_allclose(component["radii"], size[:, 0], rtol=1e-6)
            else:
                spheres = model.geom_type[members] == mujoco.mjtGeom.mjGEOM_SPHERE
                expected = np.where(spheres[:, None], size[:, :1], size)
                np.testing.assert_allclose(component["half_sizes"], expected, rtol=1e-6)
            drawn += members.size
        assert drawn == geoms.size  # every silhouette geom is drawn
    (camera,) = run.model.rig
    static = _static(rows[f"/world/cameras/{camera.name}"])
    np.testing.assert_allclose(static["Transform3D:translation"], camera.center, atol=1e-6)
    np.testing.assert_allclose(np.reshape(static["Transform3D:mat3x3"], (3, 3), order="F"), camera.R.T, atol=1e-6)
    np.testing.assert_allclose(np.reshape(static["Pinhole:image_from_camera"], (3, 3), order="F"), camera.K,
                               rtol=1e-6)


@needs_rerun
def test_two_views_in_one_process_keep_their_own_frames(tmp_path):
    run = silenv.build(frames=3, resolution="40x30", cameras=1)
    pose = run.model.scene.pose_space.default
    views = [RerunView(save=tmp_path / f"{i}.rrd") for i in range(2)]
    for view in views:
        view.start(run.model, run.sequence)
    for frame in range(3):
        for i, view in enumerate(views):
            view.log_frame(FrameRecord(frame, pose, float(10 * i + frame), 0, 1.0, 1, 1, 0.0, truth=None))
    for view in views:
        view.close()
    for i in range(2):
        rows = _rows(tmp_path / f"{i}.rrd")
        errors = _by_frame(rows["/metrics/error"], "Scalars:scalars")
        assert errors == {frame: [float(10 * i + frame)] for frame in range(3)}
        assert "/world/truth/capsules" not in rows  # no truth given: none drawn


def test_without_rerun_the_command_says_how_to_install_it(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "rerun", None)  # `import rerun` now raises ImportError
    for flags in (["--save-rrd", str(tmp_path / "run.rrd")], ["--viewer", "rerun"]):
        with pytest.raises(SystemExit) as exc:
            main(["track", *flags, "--quiet", "--out", str(tmp_path / "run")])
        assert exc.value.code == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "pip install 'silenv[rerun]'" in err, err
    assert not (tmp_path / "run").exists()


@needs_rerun
def test_the_viewer_without_a_display_points_to_save_rrd(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(sys, "platform", "linux")
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    with pytest.raises(SystemExit) as exc:
        main(["track", "--viewer", "rerun", "--quiet", "--out", str(tmp_path / "run")])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no display" in err and "--save-rrd FILE" in err, err
    assert not (tmp_path / "run").exists()


@needs_rerun
def test_a_viewer_that_cannot_start_is_one_line(tmp_path, monkeypatch):
    monkeypatch.setenv("DISPLAY", ":99")
    monkeypatch.setenv("PATH", str(tmp_path))  # no `rerun` command anywhere
    monkeypatch.setattr(sys, "executable", str(tmp_path / "python"))
    run = silenv.build(frames=2, resolution="40x30", cameras=1)
    view = RerunView(spawn=True)
    with pytest.raises(OutputError, match="could not start rerun's viewer") as exc:
        view.start(run.model, run.sequence)
    assert "\n" not in str(exc.value) and "--save-rrd FILE" in str(exc.value)
