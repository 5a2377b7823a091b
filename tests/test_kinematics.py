import os

import gymnasium
import mujoco
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import silenv
from silenv.model.kinematics import Kinematics

DATA = os.path.join(os.path.dirname(__file__), "data")
HUMANOID = os.path.join(os.path.dirname(gymnasium.__file__), "envs", "mujoco", "assets", "humanoid.xml")
SCENES = ["hand", "body", os.path.join(DATA, "mixed_mesh.xml"), HUMANOID]


def _reference_qpos(space, poses):
    """The DOF -> qpos mapping written with scipy and numpy, as PoseSpace documents it."""
    qpos = np.repeat(space._qpos0[None], len(poses), axis=0)
    qpos[:, space._simple_adr_arr] = poses[:, space._simple_dof_arr]
    for first, adr in space._free:
        qpos[:, adr : adr + 3] = poses[:, first : first + 3]
        qpos[:, adr + 3 : adr + 7] = Rotation.from_euler("xyz", poses[:, first + 3 : first + 6]).as_quat(
            scalar_first=True)
    for first, adr in space._ball:
        qpos[:, adr : adr + 4] = Rotation.from_euler("xyz", poses[:, first : first + 3]).as_quat(scalar_first=True)
    for c in space._couplings:
        x = qpos[:, c.source] - c.source_ref
        qpos[:, c.dependent] = c.dependent_ref + np.polynomial.polynomial.polyval(x, c.coefficients)
    return qpos


@pytest.mark.parametrize("name", SCENES, ids=["hand", "body", "mixed_mesh", "humanoid"])
def test_compiled_qpos_and_geom_frames_equal_mujoco(name, rng):
    scene = silenv.load_scene(name)
    space = scene.pose_space
    poses = space.sample(rng, 40, spread=0.5)
    qpos = space.to_qpos(poses)
    np.testing.assert_array_equal(qpos, _reference_qpos(space, poses))
    every = Kinematics(scene.model).frames(qpos)  # all geoms, static ones too
    silhouette = scene.kinematics.frames(qpos)  # what renderers get: the silhouette geoms
    np.testing.assert_array_equal(silhouette.geoms, np.flatnonzero(scene.silhouette_geoms))
    data = mujoco.MjData(scene.model)
    for b in range(len(poses)):
        data.qpos[:] = qpos[b]
        mujoco.mj_kinematics(scene.model, data)
        np.testing.assert_allclose(every.pos[b], data.geom_xpos, atol=1e-12)
        np.testing.assert_allclose(every.mat[b].reshape(-1, 9), data.geom_xmat, atol=1e-12)
        np.testing.assert_allclose(silhouette.pos[b], data.geom_xpos[silhouette.geoms], atol=1e-12)


def test_mixed_model_has_ball_slide_and_coupled_joints():
    space = silenv.load_scene(os.path.join(DATA, "mixed_mesh.xml")).pose_space
    assert space.names == ["root_tx", "root_ty", "root_tz", "root_rx", "root_ry", "root_rz", "shoulder_rx",
                           "shoulder_ry", "shoulder_rz", "elbow", "slide", "tilt"]  # "wrist" follows "elbow"


def test_frames_follow_shape_changes():
    scene = silenv.load_scene("hand")
    kin = Kinematics(scene.model, shape=scene.shape)
    qpos = scene.pose_space.to_qpos(scene.pose_space.default)[None]
    tip = scene.model.geom("index3").id
    before = kin.frames(qpos).pos[0, tip].copy()
    scene.set_shape(index=1.2)
    try:
        after = kin.frames(qpos).pos[0, tip]
        data = mujoco.MjData(scene.model)
        data.qpos[:] = qpos[0]
        mujoco.mj_kinematics(scene.model, data)
        np.testing.assert_allclose(after, data.geom_xpos[tip], atol=1e-12)
        assert np.linalg.norm(after - before) > 0.01
    finally:
        scene.set_shape(index=1.0)
