import os

import gymnasium
import mujoco
import numpy as np
import pytest

import silenv
from silenv.model.pose_space import PoseError, PoseSpace

FINGERS = ["thumb", "index", "middle", "ring", "little"]
ROOT = ["root_tx", "root_ty", "root_tz", "root_rx", "root_ry", "root_rz"]


def test_hand_has_the_papers_21_dofs(hand3):
    space = hand3.pose_space
    expected = ROOT + [f"{f}_{j}" for f in FINGERS for j in ("abd", "flex1", "flex2")]
    assert space.n_dof == 21
    assert space.names == expected
    assert space.kinds[:3] == ["translation"] * 3
    assert set(space.kinds[3:]) == {"rotation"}


def test_hand_levels_follow_the_parameter_tree(hand3):
    assert hand3.pose_space.level_names() == [
        ROOT,
        [f"{f}_{j}" for f in FINGERS for j in ("abd", "flex1")],
        [f"{f}_flex2" for f in FINGERS],
    ]


def test_body_has_the_papers_28_dofs_and_levels(body3):
    space = body3.pose_space
    assert space.n_dof == 28
    arm = lambda s: [f"{s}_shoulder_flex", f"{s}_shoulder_abd", f"{s}_shoulder_rot"]  # noqa: E731
    leg = lambda s: [f"{s}_hip_flex", f"{s}_hip_abd", f"{s}_hip_rot"]  # noqa: E731
    assert space.level_names() == [
        ROOT,
        ["trunk_flex", "trunk_lat", "trunk_rot"],
        ["head_flex", "head_lat", "head_rot", *arm("left"), *arm("right"), *leg("left"), *leg("right")],
        ["left_elbow", "right_elbow", "left_knee", "right_knee"],
    ]


def test_third_phalanx_is_two_thirds_of_the_second(hand3, rng):
    space, model = hand3.pose_space, hand3.model
    pose = space.sample(rng)
    qpos = space.to_qpos(pose)
    for f in FINGERS:
        q2 = qpos[model.joint(f"{f}_flex2").qposadr[0]]
        q3 = qpos[model.joint(f"{f}_flex3").qposadr[0]]
        assert q2 == pose[space.index(f"{f}_flex2")]
        assert q3 == pytest.approx(0.6666667 * q2, abs=1e-12)


def test_pose_qpos_round_trip(hand3, body3, rng):
    for scene in (hand3, body3):
        space = scene.pose_space
        poses = rng.uniform(space.lower, space.upper, (50, space.n_dof))
        back = space.from_qpos(space.to_qpos(poses))
        np.testing.assert_allclose(space.difference(back, poses), 0.0, atol=1e-9)
        qpos = space.to_qpos(poses)
        np.testing.assert_allclose(space.to_qpos(space.from_qpos(qpos)), qpos, atol=1e-9)


def test_offsets_are_in_degrees_and_metres(hand3):
    space = hand3.pose_space
    pose = space.offset({"index_flex*": 10, "root_tz": 0.01})
    np.testing.assert_allclose(pose[space.match("index_flex*")], np.radians(10))
    assert pose[space.index("root_tz")] == 0.01 and np.count_nonzero(pose) == 3


def test_bounds_are_refused_and_clip_is_explicit(hand3):
    space = hand3.pose_space
    pose = space.default.copy()
    i = space.index("index_flex1")
    pose[i] = space.upper[i] + 0.1
    with pytest.raises(PoseError, match="index_flex1.*outside its bounds"):
        space.to_qpos(pose)
    clipped = space.clip(pose)
    assert clipped[i] == space.upper[i]
    space.to_qpos(clipped)


@pytest.mark.parametrize(
    "bad, message",
    [(np.zeros(20), r"expected shape \(21,\)"), (np.zeros((2, 3, 21)), "expected shape"),
     (np.full(21, np.nan), "NaN")],
)
def test_bad_poses_get_clear_errors(hand3, bad, message):
    with pytest.raises(PoseError, match=message):
        hand3.pose_space.to_qpos(bad)


def test_chains_are_the_unbranched_runs_of_the_tree(hand3, body3):
    """The groups partitioned searches visit: the root, then each finger; the root, trunk, head, each limb."""
    chains = lambda space: [[space.names[i] for i in c] for c in space.chains]  # noqa: E731
    assert chains(hand3.pose_space) == [ROOT, *[[f"{f}_abd", f"{f}_flex1", f"{f}_flex2"] for f in FINGERS]]
    limb = lambda s, a, b: [f"{s}_{a}_flex", f"{s}_{a}_abd", f"{s}_{a}_rot", f"{s}_{b}"]  # noqa: E731
    assert chains(body3.pose_space) == [ROOT, ["trunk_flex", "trunk_lat", "trunk_rot"],
                                        ["head_flex", "head_lat", "head_rot"],
                                        *[limb(s, "shoulder", "elbow") for s in ("left", "right")],
                                        *[limb(s, "hip", "knee") for s in ("left", "right")]]


def test_a_chain_runs_through_bodies_without_dofs_and_stops_at_a_branch():
    xml = """<mujoco><worldbody><body name="r"><freejoint/><geom size=".1"/>
    <body name="a" pos="0 0 .3"><joint name="a"/><geom size=".05"/><body name="rigid" pos="0 0 .2"><geom size=".05"/>
    <body name="b" pos="0 0 .2"><joint name="b"/><geom size=".05"/>
    <body name="c1" pos="0 .1 .2"><joint name="c1"/><geom size=".05"/></body>
    <body name="c2" pos="0 -.1 .2"><joint name="c2"/><geom size=".05"/></body></body></body></body>
    </body></worldbody></mujoco>"""
    space = PoseSpace(mujoco.MjModel.from_xml_string(xml))
    names = [[space.names[i] for i in c] for c in space.chains]
    root = space.names[:6]  # the root's only child with DOFs continues its chain, past the rigid body
    assert names == [[*root, "a", "b"], ["c1"], ["c2"]]


def test_third_party_humanoid_gives_a_usable_pose_space():
    path = os.path.join(os.path.dirname(gymnasium.__file__), "envs", "mujoco", "assets", "humanoid.xml")
    scene = silenv.load_scene(path, cameras=2)
    space = scene.pose_space
    assert space.n_dof == scene.model.nv == 23  # free joint (6) + 17 hinges, no couplings
    assert space.level_names()[0] == ROOT
    assert len(space.levels) >= 3
    sils = silenv.make_renderer(scene, "raycast", (80, 60)).render(space.default)
    assert sils.shape == (2, 60, 80)
    fill = sils.mean(axis=(1, 2))
    assert np.all(fill > 0.005) and np.all(fill < 0.5)  # the person shows; the floor does not


BALL_XML = """<mujoco><worldbody><body name="a"><freejoint name="base"/><geom size="0.1"/>
<body name="b" pos="0 0 0.3"><joint name="neck" type="ball" range="0 60"/><geom type="capsule" fromto="0 0 0 0 0 .3"
size=".05"/><body pos="0 0 0.3"><joint name="s" type="slide" axis="1 0 0"/><geom size=".05"/></body></body></body>
</worldbody></mujoco>"""


def test_free_ball_and_slide_joints_map_to_6_3_and_1_dofs(rng):
    model = mujoco.MjModel.from_xml_string(BALL_XML)
    space = PoseSpace(model)
    assert space.names == ["base_tx", "base_ty", "base_tz", "base_rx", "base_ry", "base_rz", "neck_rx", "neck_ry",
                           "neck_rz", "s"]
    assert space.kinds[-1] == "translation"
    np.testing.assert_allclose(space.upper[6:9], np.radians(60))
    poses = rng.uniform(space.lower, space.upper, (20, space.n_dof))
    np.testing.assert_allclose(space.difference(space.from_qpos(space.to_qpos(poses)), poses), 0, atol=1e-9)
    assert space.level.tolist() == [0] * 6 + [1] * 3 + [2]


def test_level_overrides_must_cover_every_dof():
    model = mujoco.MjModel.from_xml_string(BALL_XML)
    with pytest.raises(ValueError, match="leave out"):
        PoseSpace(model, {"levels": [["base_*"], ["neck_*"]]})
    with pytest.raises(PoseError, match="no DOF matches 'nek_\\*'"):
        PoseSpace(model, {"levels": [["base_*"], ["nek_*"], ["s"]]})
