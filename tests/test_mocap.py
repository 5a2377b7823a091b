"""BVH reading, forward kinematics and retargeting to the body scene (silenv.input.mocap).

Synthetic clips pin the conventions (a known joint rotation gives a known DOF value, for each skeleton
variant); the real CMU and boxing clips under the shared data folder (``SILENV_DATA`` overrides where it
is; the tests that need it skip without it) check that whole recordings convert into valid poses whose
limbs point where the recording's do.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest

import silenv
from silenv.core.data import data_root
from silenv.input.bvh import forward_kinematics, read_bvh
from silenv.input.mocap import bvh_trajectory
from silenv.input.trajectory import MotionTrajectory

DATA = data_root() or Path(__file__).resolve().parents[2] / "shared" / "data"
MOCAP = DATA / "mocap"
REAL_FILES = {  # file: (joints, frames, frames per second)
    "cmu_13_26_direct_traffic_wave.bvh": (31, 3029, 120),
    "cmu_131_01_start_walk_stop.bvh": (31, 994, 120),
    "cmu_01_01_forward_jumps.bvh": (31, 2752, 120),
    "boxing_toes.bvh": (21, 3069, 100),
}
CMU_UNIT = 0.056444


@pytest.fixture(scope="module")
def body():
    return silenv.load_scene("body")


def real(name: str) -> Path:
    path = MOCAP / name
    if not path.is_file():
        pytest.skip(f"the shared mocap data is not here ({path}); set SILENV_DATA to the data folder")
    return path


def trajectory(scene, path, **kwargs) -> MotionTrajectory:
    """bvh_trajectory with its warnings (clipping, a frame count that undercounts) silenced."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return bvh_trajectory(scene, path, **kwargs)


def deg(scene, traj: MotionTrajectory, name: str) -> np.ndarray:
    return np.degrees(traj.poses[:, scene.pose_space.index(name)])


# --- the reader ----------------------------------------------------------------------------------------------
TINY = """HIERARCHY
ROOT Hips
{
  OFFSET 0 1 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT Chest
  {
    OFFSET 0.5 2 -0.25
    CHANNELS 3 zrotation YROTATION Xrotation
    End Site
    {
      OFFSET 0 3 0
    }
  }
  JOINT Leg
  {
    OFFSET 1 -4 0
    CHANNELS 1 Xrotation
    End Site
    {
      OFFSET 0 -4 0
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.05
1 2 3 0 0 0 0 0 0 0
4 5 6 10 20 30 40 50 60 -90
"""


def write(tmp_path: Path, text: str, name: str = "clip.bvh") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def test_reader_gives_the_file_exactly(tmp_path):
    clip = read_bvh(write(tmp_path, TINY))
    assert clip.names == ("Hips", "Chest", "Leg")
    np.testing.assert_array_equal(clip.parents, [-1, 0, 0])
    np.testing.assert_array_equal(clip.offsets, [[0, 1, 0], [0.5, 2, -0.25], [1, -4, 0]])
    assert clip.channels == (("Xposition", "Yposition", "Zposition", "Zrotation", "Xrotation", "Yrotation"),
                             ("Zrotation", "Yrotation", "Xrotation"), ("Xrotation",))
    assert clip.frame_time == 0.05 and clip.n_frames == 2 and clip.duration == pytest.approx(0.05)
    np.testing.assert_array_equal(clip.motion, [[1, 2, 3, 0, 0, 0, 0, 0, 0, 0], [4, 5, 6, 10, 20, 30, 40, 50, 60, -90]])
    assert set(clip.end_sites) == {"Chest", "Leg"}
    np.testing.assert_array_equal(clip.end_sites["Leg"], [0, -4, 0])


def rot(axis: str, degrees: float) -> np.ndarray:
    """The rotation matrix about one coordinate axis."""
    c, s = np.cos(np.radians(degrees)), np.sin(np.radians(degrees))
    i, j = {"x": (1, 2), "y": (2, 0), "z": (0, 1)}[axis]
    out = np.eye(3)
    out[i, i], out[i, j], out[j, i], out[j, j] = c, -s, s, c
    return out


def test_forward_kinematics_follows_the_channels(tmp_path):
    clip = read_bvh(write(tmp_path, TINY))
    positions, rotations = forward_kinematics(clip)
    np.testing.assert_allclose(positions[0], [[1, 2, 3], [1.5, 4, 2.75], [2, -2, 3]])  # position channels replace
    # frame 1: the root turns Rz(10) Rx(20) Ry(30) (its listed order); the chest Rz(40) Ry(50) Rx(60) in it
    root = rot("z", 10) @ rot("x", 20) @ rot("y", 30)
    np.testing.assert_allclose(rotations[1, 0], root, atol=1e-12)
    np.testing.assert_allclose(rotations[1, 1], root @ rot("z", 40) @ rot("y", 50) @ rot("x", 60), atol=1e-12)
    np.testing.assert_allclose(rotations[1, 2], root @ rot("x", -90), atol=1e-12)
    np.testing.assert_allclose(positions[1, 2], [4, 5, 6] + root @ [1, -4, 0], atol=1e-12)
    # halfway between the frames: positions linear, rotations halfway along the shortest arc
    mid_pos, mid_rot = forward_kinematics(clip, np.array([0.025]))
    np.testing.assert_allclose(mid_pos[0, 0], [2.5, 3.5, 4.5])
    np.testing.assert_allclose(mid_rot[0, 0] @ mid_rot[0, 0], root, atol=1e-12)
    assert np.trace(mid_rot[0, 0]) > np.trace(root)  # the half turn, not the half turn plus 180 degrees
    with pytest.raises(silenv.OptionError, match="times"):
        forward_kinematics(clip, np.array([0.06]))


MALFORMED = [  # (old text, new text, what the message must say)
    ("HIERARCHY\n", "HIERARCHIE\n", "line 1: expected 'HIERARCHY'"),
    ("OFFSET 0.5 2 -0.25", "OFFSET 0.5 2 x", "line 8: the OFFSET of joint 'Chest' must be 3 numbers, found 'x'"),
    ("CHANNELS 1 Xrotation", "CHANNELS 1 Qrotation", "line 18: unknown channel 'Qrotation'"),
    ("CHANNELS 1 Xrotation", "CHANNELS 2 Xrotation", "unknown channel 'End'"),
    ("CHANNELS 1 Xrotation", "CHANNELS one Xrotation", "whole number"),
    ("JOINT Leg", "JOINT Chest", "a second joint is named 'Chest'"),
    ("MOTION\n", "", "no MOTION line"),
    ("    }\n  }\n  JOINT Leg", "    }\n  JOINT Leg", "a '}' is missing"),
    ("Frames: 2", "Frames: 3", "'Frames: 3' (line 26) but 2 lines"),
    ("Frames: 2", "Frames 2", "line 26: expected 'Frames: N'"),
    ("Frame Time: 0.05", "Frame Time: 0", "line 27: expected 'Frame Time: T'"),
    ("4 5 6 10 20 30 40 50 60 -90", "4 5 6 10 20 30 40 50 60", "line 29: 9 values, but the HIERARCHY declares 10"),
    ("4 5 6 10 20 30", "4 5 six 10 20 30", "line 29: 'six' is not a number"),
    ("4 5 6 10 20 30", "4 5 nan 10 20 30", "line 29: NaN or infinite"),
]


@pytest.mark.parametrize(("old", "new", "message"), MALFORMED, ids=[m[2][:30] for m in MALFORMED])
def test_malformed_files_say_where_and_what(tmp_path, old, new, message):
    assert old in TINY
    path = write(tmp_path, TINY.replace(old, new, 1), "broken.bvh")
    with pytest.raises(silenv.InputError) as caught:
        read_bvh(path)
    assert str(path) in str(caught.value)
    assert message in str(caught.value)


def test_missing_file_and_surplus_frames(tmp_path):
    with pytest.raises(silenv.InputError, match="cannot read the BVH file .*nothing.bvh"):
        read_bvh(tmp_path / "nothing.bvh")
    path = write(tmp_path, TINY.replace("Frames: 2", "Frames: 1"))
    with pytest.warns(UserWarning, match="reading the first 1 and ignoring the rest, from line 29"):
        clip = read_bvh(path)
    assert clip.n_frames == 1 and clip.duration == 0


# --- synthetic clips with known angles ----------------------------------------------------------------------
VARIANTS = {  # role -> joint name, per skeleton variant silenv knows
    "motionbuilder": dict(spine="LowerBack", chest="Spine1", neck="Neck", head="Head", arm="Arm", forearm="ForeArm",
                          hand="Hand", thigh="UpLeg", shank="Leg", foot="Foot"),
    "3dsmax": dict(spine="lowerback", chest="Chest2", neck="lowerneck", head="Head", arm="Shoulder",
                   forearm="Elbow", hand="Wrist", thigh="Hip", shank="Knee", foot="Ankle"),
    "21-joint": dict(spine="Ab", chest="Chest", neck="Neck", head="Head", arm="Shoulder", forearm="Elbow",
                     hand="Wrist", thigh="Hip", shank="Knee", foot="Ankle"),
}
ROTATION_CHANNELS = "CHANNELS 3 Zrotation Xrotation Yrotation"


def synthetic_bvh(variant: str, frames: list[dict[str, tuple[float, ...]]], t_pose: bool = False,
                  frame_time: float = 0.1) -> str:
    """A standing skeleton (Y up, facing +Z, left at +X; arms hanging, or sideways with ``t_pose``) with the
    variant's joint names. ``frames``: per frame, joint -> (z, x, y) degrees; "Hips" may also carry a
    position first (x, y, z, z, x, y)."""
    n = VARIANTS[variant]
    joints: list[tuple[str, int, tuple[float, float, float], tuple[float, float, float] | None]] = []

    def add(name, depth, offset, end=None):
        joints.append((name, depth, offset, end))

    add("Hips", 0, (0, 0, 0))
    for side, sx in (("Left", 1), ("Right", -1)):
        add(side + n["thigh"], 1, (9 * sx, -6, 0))
        add(side + n["shank"], 2, (0, -43, 0))
        add(side + n["foot"], 3, (0, -42, 0), (0, -4, 12))
    add(n["spine"], 1, (0, 6, 0))
    add(n["chest"], 2, (0, 28, 0))
    add(n["neck"], 3, (0, 16, 0))
    add(n["head"], 4, (0, 8, 0), (0, 18, 0))
    for side, sx in (("Left", 1), ("Right", -1)):
        add(side + n["arm"], 3, (18 * sx, 14, 0))
        add(side + n["forearm"], 4, (29 * sx, 0, 0) if t_pose else (0, -29, 0))
        add(side + n["hand"], 5, (25 * sx, 0, 0) if t_pose else (0, -25, 0), (8 * sx, 0, 0) if t_pose else (0, -8, 0))
    lines = ["HIERARCHY"]
    open_depths: list[int] = []
    for name, depth, offset, end in joints:
        while open_depths and open_depths[-1] >= depth:
            lines.append("  " * open_depths.pop() + "}")
        pad = "  " * depth
        lines += [f"{pad}{'ROOT' if depth == 0 else 'JOINT'} {name}", pad + "{",
                  f"{pad}  OFFSET {' '.join(map(str, offset))}"]
        lines.append(pad + ("  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation" if depth == 0
                            else "  " + ROTATION_CHANNELS))
        if end:
            lines += [pad + "  End Site", pad + "  {", f"{pad}    OFFSET {' '.join(map(str, end))}", pad + "  }"]
        open_depths.append(depth)
    while open_depths:
        lines.append("  " * open_depths.pop() + "}")
    lines += ["MOTION", f"Frames: {len(frames)}", f"Frame Time: {frame_time}"]
    for frame in frames:
        values: list[float] = []
        for name, depth, _, _ in joints:
            given = frame.get(name, ())
            if depth == 0:
                values += list(given) if len(given) == 6 else [0, 0, 0, *(given or (0, 0, 0))]
            else:
                values += list(given or (0, 0, 0))
        lines.append(" ".join(f"{v:g}" for v in values))
    return "\n".join(lines) + "\n"


def retarget(tmp_path, scene, variant, frames, **kwargs) -> MotionTrajectory:
    return trajectory(scene, write(tmp_path, synthetic_bvh(variant, frames, **kwargs)), fps=10.0)


def assert_pose(scene, pose: np.ndarray, expected_deg: dict[str, float], tol_deg: float = 1.0) -> None:
    """Every rotation DOF at its expected value (degrees; 0 where not named), translations at the default."""
    space = scene.pose_space
    for i, name in enumerate(space.names):
        if space.is_rotation[i]:
            assert np.degrees(pose[i]) == pytest.approx(expected_deg.get(name, 0.0), abs=tol_deg), name
        else:
            assert pose[i] == pytest.approx(space.default[i], abs=1e-9), name


def oblique_bend(bend_deg: float, azimuth_deg: float) -> tuple[float, float, float]:
    """(z, x, y) degrees turning a hanging bone by ``bend_deg``, towards ``azimuth_deg`` from forward (+Z) to
    the left (+X): the bend of a forearm joint whose plane is not the model elbow's."""
    b, a = np.radians(bend_deg), np.radians(azimuth_deg)
    d = np.array([np.sin(a) * np.sin(b), -np.cos(b), np.cos(a) * np.sin(b)])  # Rz(z) Rx(x) (0, -1, 0)
    return float(np.degrees(np.arctan2(d[0], -d[1]))), float(np.degrees(-np.arcsin(d[2]))), 0.0


OBLIQUE_BEND = oblique_bend(60, 45)  # the model bends the elbow forward only: shoulder_rot takes the 45


@pytest.mark.parametrize("variant", list(VARIANTS))
def test_known_joint_rotations_give_known_dofs(tmp_path, body, variant):
    n = VARIANTS[variant]
    cases = [  # (joint -> (z, x, y) degrees, expected DOFs in degrees)
        ({}, {}),
        ({"Left" + n["forearm"]: (0, -90, 0)}, {"left_elbow": 90}),  # forearm forward
        ({"Right" + n["arm"]: (0, -90, 0)}, {"right_shoulder_flex": 90}),  # arm raised forward
        ({"Left" + n["arm"]: (30, 0, 0)}, {"left_shoulder_abd": 30}),  # the left arm out to the left (+x)
        ({"Right" + n["arm"]: (-30, 0, 0), "Right" + n["forearm"]: (0, -60, 0)},
         {"right_shoulder_abd": 30, "right_elbow": 60}),
        ({"Left" + n["arm"]: (0, 0, 30), "Left" + n["forearm"]: (0, -90, 0)},  # forearm swung out to +x
         {"left_shoulder_rot": 30, "left_elbow": 90}),
        ({"Left" + n["forearm"]: OBLIQUE_BEND}, {"left_shoulder_rot": 45, "left_elbow": 60}),  # twist refitted
        ({"Left" + n["shank"]: (0, 45, 0)}, {"left_knee": 45}),  # shank backward
        ({"Right" + n["thigh"]: (0, -50, 0), "Right" + n["shank"]: (0, 70, 0)},
         {"right_hip_flex": 50, "right_knee": 70}),
        ({"Left" + n["thigh"]: (0, 0, 20)}, {"left_hip_rot": 20}),  # toes out (to +x)
        ({n["chest"]: (0, 30, 0)}, {"trunk_flex": 30}),  # bending forward
        ({n["chest"]: (0, 0, 25), n["head"]: (-15, 0, 0)}, {"trunk_rot": 25, "head_lat": 15}),  # turn, tilt left
        ({"Hips": (0, 0, 90)}, {}),  # the first frame's heading is removed
        ({"Hips": (0, 10, 0)}, {"root_rx": 10}),  # the pelvis tips forward about the left (+x) axis
        ({"Hips": (10, 0, 0)}, {"root_ry": -10}),  # about the forward axis, which is -y in the model
    ]
    for joints, expected in cases:
        traj = retarget(tmp_path, body, variant, [joints])
        assert traj.poses.shape == (1, body.pose_space.n_dof)
        assert_pose(body, traj.poses[0], expected)
        np.testing.assert_array_equal(traj.clipped, 0)


def test_global_motion_is_relative_to_the_first_frame(tmp_path, body):
    space = body.pose_space
    frames = [{"Hips": (1, 2, 3, 0, 0, 90)}, {"Hips": (1, 2 + 5, 3 + 10, 0, 0, 120)}]  # up 5, +Z 10, yaw +30
    traj = retarget(tmp_path, body, "motionbuilder", frames)
    # the first frame faced +X (yaw 90): +Z is then to the body's right, -x in the model
    expected = np.where(space.is_rotation, 0.0, space.default)
    expected[space.index("root_tx")] = -10 * CMU_UNIT
    expected[space.index("root_tz")] += 5 * CMU_UNIT
    expected[space.index("root_rz")] = np.radians(30)
    np.testing.assert_allclose(traj.poses[1], expected, atol=1e-9)
    assert_pose(body, traj.poses[0], {})


def test_t_pose_rest_and_clipping_is_reported(tmp_path, body):
    traj = retarget(tmp_path, body, "21-joint", [{}, {"LeftElbow": (0, 0, -90)}], t_pose=True)
    assert_pose(body, traj.poses[0], {"left_shoulder_abd": 90, "right_shoulder_abd": 90})
    assert_pose(body, traj.poses[1], {"left_shoulder_abd": 90, "right_shoulder_abd": 90, "left_elbow": 90})
    space = body.pose_space
    with pytest.warns(UserWarning, match=r"trunk_flex 50\.0%"):
        traj = bvh_trajectory(body, write(tmp_path, synthetic_bvh("motionbuilder", [{}, {"Spine1": (0, 120, 0)}])),
                              fps=10.0)
    assert deg(body, traj, "trunk_flex")[1] == pytest.approx(90)  # its upper bound
    assert traj.clipped[space.index("trunk_flex")] == 0.5
    assert np.count_nonzero(traj.clipped) == 1
    assert np.all((traj.poses >= space.lower) & (traj.poses <= space.upper))


def test_resampling(tmp_path, body):
    frames = [{"LeftKnee": (0, 10 * k, 0)} for k in range(11)]  # 0 to 100 degrees over 1 s at 10 fps
    path = write(tmp_path, synthetic_bvh("3dsmax", frames))
    knee = deg(body, trajectory(body, path, fps=20), "left_knee")
    np.testing.assert_allclose(knee, 5 * np.arange(21), atol=1e-6)
    knee = deg(body, trajectory(body, path, fps=10, start=0.25, frames=3), "left_knee")
    np.testing.assert_allclose(knee, [25, 35, 45], atol=1e-6)
    traj = trajectory(body, path, fps=10, speed=2)
    assert traj.fps == 10 and traj.source == str(path)
    np.testing.assert_allclose(deg(body, traj, "left_knee"), 20 * np.arange(6), atol=1e-6)
    assert trajectory(body, path, fps=10, start=1.0).poses.shape[0] == 1
    for kwargs, name in [({"start": 1.5}, "start"), ({"start": -1}, "start"), ({"frames": 30, "fps": 20}, "frames"),
                         ({"frames": 0}, "frames"), ({"fps": 0}, "fps"), ({"speed": -1}, "speed"),
                         ({"fps": float("nan")}, "fps")]:
        with pytest.raises(silenv.OptionError, match=rf"^{name}"):
            bvh_trajectory(body, path, **kwargs)


def test_refuses_other_scenes_and_skeletons(tmp_path, body):
    path = write(tmp_path, synthetic_bvh("21-joint", [{}]))
    with pytest.raises(silenv.SceneError, match="not a body"):
        bvh_trajectory(silenv.load_scene("hand"), path)
    with pytest.raises(silenv.InputError, match="none of those silenv retargets.*lacks joints"):
        bvh_trajectory(body, write(tmp_path, TINY, "tiny.bvh"))


# --- real recordings -------------------------------------------------------------------------------------------
def bvh_limb_joints(clip) -> dict[str, tuple[str, str, str]]:
    """This test's own reading of the files' joint names: limb -> (root joint, middle joint, end joint)."""
    if "LeftUpLeg" in clip.names:
        arm, leg = ("Arm", "ForeArm", "Hand"), ("UpLeg", "Leg", "Foot")
    else:
        arm, leg = ("Shoulder", "Elbow", "Wrist"), ("Hip", "Knee", "Ankle")
    return {f"{side.lower()}_{limb}": tuple(side + j for j in joints)
            for side in ("Left", "Right") for limb, joints in (("arm", arm), ("leg", leg))}


MODEL_LIMBS = {f"{side}_{limb}": names for side in ("left", "right") for limb, names in (
    ("arm", (f"{side}_upper_arm", f"{side}_forearm", f"{side}_wrist")),
    ("leg", (f"{side}_thigh", f"{side}_shank", f"{side}_ankle")))}


def unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def heading_aligned(points: dict[str, np.ndarray], left: np.ndarray, right: np.ndarray) -> dict[str, np.ndarray]:
    """``points`` (T, 3) turned about z so that the first frame's hip line (right -> left) points along +x."""
    line = left[0] - right[0]
    angle = -np.arctan2(line[1], line[0])
    c, s = np.cos(angle), np.sin(angle)
    turn = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    return {k: v @ turn.T for k, v in points.items()}


def bone_direction_errors(scene, path: Path, fps: float = 4.0) -> np.ndarray:
    """Degrees between each model bone (upper arm, forearm, thigh, shank) and the recording's, (T, 8)."""
    traj = trajectory(scene, path, fps=fps)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # boxing_toes.bvh holds one frame line more than it says
        clip = read_bvh(path)
    times = np.arange(len(traj.poses)) / fps
    bvh_pos = forward_kinematics(clip, times)[0] @ np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]]).T  # to z up
    names = scene.keypoint_names
    model_pos = scene.keypoints(traj.poses)
    limbs = bvh_limb_joints(clip)
    model = {n: model_pos[:, names.index(n)] for chain in MODEL_LIMBS.values() for n in chain}
    bvh = {n: bvh_pos[:, clip.index(n)] for chain in limbs.values() for n in chain}
    model = heading_aligned(model, model["left_thigh"], model["right_thigh"])
    bvh = heading_aligned(bvh, bvh[limbs["left_leg"][0]], bvh[limbs["right_leg"][0]])
    errors = []
    for limb, (m0, m1, m2) in MODEL_LIMBS.items():
        b0, b1, b2 = limbs[limb]
        for (ma, mb), (ba, bb) in (((m0, m1), (b0, b1)), ((m1, m2), (b1, b2))):
            cos = np.sum(unit(model[mb] - model[ma]) * unit(bvh[bb] - bvh[ba]), axis=1)
            errors.append(np.degrees(np.arccos(np.clip(cos, -1, 1))))
    return np.stack(errors, axis=1)


@pytest.mark.parametrize("name", list(REAL_FILES))
def test_real_recordings_read(name):
    path = real(name)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # boxing_toes.bvh holds one frame line more than it says
        clip = read_bvh(path)
    joints, frames, fps = REAL_FILES[name]
    assert (len(clip.names), clip.n_frames) == (joints, frames)
    assert 1 / clip.frame_time == pytest.approx(fps, rel=1e-4)
    assert clip.motion.shape == (frames, sum(len(c) for c in clip.channels))


@pytest.mark.parametrize("name", list(REAL_FILES))
def test_real_recordings_retarget(body, name):
    path = real(name)
    space = body.pose_space
    traj = trajectory(body, path, fps=25, start=1.0, frames=40)
    assert traj.poses.shape == (40, space.n_dof) and traj.poses.dtype == np.float64
    assert np.all(np.isfinite(traj.poses))
    assert np.all((traj.poses >= space.lower) & (traj.poses <= space.upper))
    assert traj.clipped.shape == (space.n_dof,) and np.all((traj.clipped >= 0) & (traj.clipped <= 1))
    joints, frames, fps = REAL_FILES[name]
    duration = (frames - 1) / fps
    every = trajectory(body, path, fps=10, start=2.0, speed=1.5)
    assert len(every.poses) == int(np.floor((duration - 2.0) * 10 / 1.5 + 1e-9)) + 1
    renderer = silenv.make_renderer(silenv.load_scene("body", cameras=1), "fast", (80, 60))
    for pose in traj.poses[::13]:
        image = renderer.render(pose)
        assert image.shape == (1, 60, 80) and image.dtype == bool and image.sum() > 50


# Bone directions (model keypoints against the recording's joints, each turned by its own first heading):
# the retargeting turns every model segment as the recording's, so a bone can point elsewhere only where
# a DOF was clipped (boxing_toes.bvh's knees beyond 140 degrees: up to 22 degrees off) or where an elbow or
# knee bent by less than 20 degrees leaves the model's hinge plane (a few degrees). Joint placement and bone
# lengths differ between the skeletons but do not turn bones. Measured: median 0.00 degrees in all four
# files, 95th percentile at most 0.7; the bounds leave room for recordings that clip more.
@pytest.mark.parametrize("name", list(REAL_FILES))
def test_real_recordings_keep_bone_directions(body, name):
    errors = bone_direction_errors(body, real(name))
    assert errors.shape[1] == 8 and len(errors) > 30
    assert np.median(errors) < 2.0
    assert np.percentile(errors, 95) < 10.0


def test_walk_goes_forward_on_alternating_knees(body):
    traj = trajectory(body, real("cmu_131_01_start_walk_stop.bvh"), fps=25)
    ty = traj.poses[:, body.pose_space.index("root_ty")]
    assert ty[0] == 0 and ty.min() < -1.4  # forward is -y; the 1.5 m bound stops the walk
    walking = slice(int(np.argmax(ty < -0.1)), int(np.argmax(ty < -1.4)))
    left, right = deg(body, traj, "left_knee")[walking], deg(body, traj, "right_knee")[walking]
    assert left.max() > 40 and right.max() > 40
    leading = np.sign(left - right)
    assert np.count_nonzero(np.diff(leading[leading != 0])) >= 3  # the bent knee changes sides, step by step
