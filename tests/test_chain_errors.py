"""Errors by kinematic chain (issue 18's partitioned scoring): the fused kernel splits each pose's differing
pixels between the chains exactly (model pixels outside the target to the chain covering them, uncovered target
pixels to the nearest chain), the objective counts them against the budget like any render, the optimiser
interface carries them to a search that asks, and the staged search's "limbs" stage uses them."""

import mujoco
import numpy as np
import pytest
from scipy import ndimage
from silenv.optimizers import ByChain, OptionError, Problem, SequentialOptimizer

import silenv
from silenv.core.exceptions import InputError, UsageError
from silenv.model.cameras import Camera, CameraRig
from silenv.model.pose_space import PoseSpace
from silenv.rendering.counts import Target
from silenv.tracking.loop import FrameSearch
from silenv.tracking.objective import Anchor, Objective

RES = (80, 60)
# a root ball with two arms on hinges about y, seen from the front: chains root, left arm, right arm
TWO_ARMS = """<mujoco><worldbody><body name="root"><freejoint name="root"/><geom type="sphere" size="0.1"/>
<body name="left" pos="-0.25 0 0"><joint name="left" axis="0 1 0"/><geom type="capsule" fromto="0 0 0 -0.25 0 0"
 size="0.04"/></body>
<body name="right" pos="0.25 0 0"><joint name="right" axis="0 1 0"/><geom type="capsule" fromto="0 0 0 0.25 0 0"
 size="0.04"/></body></body></worldbody></mujoco>"""


@pytest.fixture(scope="module")
def two_arms(tmp_path_factory):
    path = tmp_path_factory.mktemp("scene") / "two_arms.xml"
    path.write_text(TWO_ARMS)
    cam = Camera.look_at("front", (0.0, -2.0, 0.0), (0.0, 0.0, 0.0), *RES, fovy_deg=40)
    return silenv.load_scene(path, cameras=CameraRig([cam]))


@pytest.fixture(scope="module")
def body_fast(body3):
    return silenv.make_renderer(body3, "fast", RES)


def test_chains_know_their_parents_and_parts(hand3, body3):
    hand, body = hand3.pose_space, body3.pose_space
    assert hand.chain_parent.tolist() == [-1, 0, 0, 0, 0, 0] and hand.leaf_chains == [1, 2, 3, 4, 5]
    assert body.chain_parent.tolist() == [-1, 0, 1, 1, 1, 0, 0] and body.leaf_chains == [2, 3, 4, 5, 6]
    part = dict(zip(body3.part_names, body3.part_chain.tolist(), strict=True))
    assert part == {"pelvis": 0, "torso": 1, "head": 2, "left_upper_arm": 3, "left_forearm": 3, "right_upper_arm": 4,
                    "right_forearm": 4, "left_thigh": 5, "left_shank": 5, "right_thigh": 6, "right_shank": 6}
    assert dict(zip(hand3.part_names, hand3.part_chain.tolist(), strict=True))["index3"] == 2


def test_a_rigid_body_between_joints_belongs_to_the_chain_that_moves_it():
    xml = """<mujoco><worldbody><body name="r"><freejoint/><geom size=".1"/>
    <body name="a" pos="0 0 .3"><joint name="a"/><geom size=".05"/><body name="rigid" pos="0 0 .2"><geom size=".05"/>
    <body name="c1" pos="0 .1 .2"><joint name="c1"/><geom size=".05"/></body>
    <body name="c2" pos="0 -.1 .2"><joint name="c2"/><geom size=".05"/></body></body></body></body>
    </worldbody></mujoco>"""
    model = mujoco.MjModel.from_xml_string(xml)
    space = PoseSpace(model)
    assert space.body_chain[[model.body(n).id for n in ("r", "a", "rigid", "c1", "c2")]].tolist() == [0, 0, 0, 1, 2]
    assert space.body_chain[0] == -1 and space.chain_parent.tolist() == [-1, 0, 0]


def test_the_split_sums_to_the_xor_and_leaves_the_counts_as_they_are(body3, body_fast):
    rng = np.random.default_rng(3)
    space = body3.pose_space
    target = Target.of(body_fast.render(space.sample(rng, 1))[0])
    poses = np.concatenate([space.sample(rng, 40), space.clip(space.default + rng.normal(0, 2, (24, space.n_dof))
                                                              * space.steps)])
    counts, split = body_fast.count_groups_valid(poses, target, body3.part_chain, len(space.chains))
    plain, _ = body_fast.count_valid(poses, target)
    assert split.shape == (64, 8) and split.dtype == np.int64 and split.min() >= 0
    np.testing.assert_array_equal(counts.area, plain.area)
    np.testing.assert_array_equal(counts.inter, plain.inter)
    np.testing.assert_array_equal(split.sum(axis=1), plain.xor)
    np.testing.assert_array_equal(split[:, :7].sum(axis=1) > 0, plain.xor > 0)


def test_each_chain_gets_its_own_pixels_on_a_known_case(two_arms):
    """The left arm lifted by 40 degrees in the target: the model's own left arm pixels outside the target and
    the target's uncovered pixels of the lifted arm (nearest to the model's left arm) go to the left arm alone,
    exactly as a Euclidean nearest-pixel rule computed here gives them."""
    fast = silenv.make_renderer(two_arms, "fast", RES)
    space = two_arms.pose_space
    true = space.default.copy()
    true[space.index("left")] = np.radians(40)
    target_image = fast.render(true)[0]
    model_pose = space.default
    parts = fast.render_parts(model_pose)[0]
    chain_of_pixel = np.where(parts >= 0, two_arms.part_chain[np.maximum(parts, 0)], -1)
    model, target = parts >= 0, target_image.astype(bool)
    expected = np.zeros(4, dtype=np.int64)
    for c in range(3):
        expected[c] += int((model & ~target & (chain_of_pixel == c)).sum())
    _, (rows, cols) = ndimage.distance_transform_edt(~model, return_indices=True)
    nearest = chain_of_pixel[rows, cols]
    for c in range(3):
        expected[c] += int((target & ~model & (nearest == c)).sum())
    counts, split = fast.count_groups_valid(model_pose[None], Target.of(target_image[None]), two_arms.part_chain, 3)
    np.testing.assert_array_equal(split[0], expected)
    assert expected[1] > 50 and expected[0] == expected[2] == expected[3] == 0
    assert split[0].sum() == counts.xor[0]


def test_a_camera_that_sees_no_part_leaves_its_target_to_the_last_column(two_arms):
    fast = silenv.make_renderer(two_arms, "fast", RES)
    space = two_arms.pose_space
    target = Target.of(fast.render(space.default))
    away = space.default.copy()
    away[space.index("root_tz")] = space.upper[space.index("root_tz")]  # out of the camera's view
    assert not fast.render(away).any()  # out of the camera's view
    _, split = fast.count_groups_valid(away[None], target, two_arms.part_chain, 3)
    assert split[0].tolist() == [0, 0, 0, int(target.area.sum())]


def test_bad_groupings_and_backends_are_refused(hand3):
    fast = silenv.make_renderer(hand3, "fast", RES)
    target = Target.of(fast.render(hand3.pose_space.default))
    poses = hand3.pose_space.default[None]
    with pytest.raises(InputError, match="one whole number per part"):
        fast.count_groups_valid(poses, target, hand3.part_chain[:3], 6)
    with pytest.raises(InputError, match="from 0 to n_groups - 1"):
        fast.count_groups_valid(poses, target, hand3.part_chain, 2)
    raycast = silenv.make_renderer(hand3, "raycast", RES)
    with pytest.raises(UsageError, match="does not count pixels by group"):
        raycast.count_groups_valid(poses, target, hand3.part_chain, 6)
    empty_counts, empty = fast.count_groups_valid(poses[:0], target, hand3.part_chain, 6)
    assert empty.shape == (0, 7) and empty_counts.area.shape == (0, 3)


def test_the_objective_charges_split_renders_like_any_other(body3, body_fast):
    rng = np.random.default_rng(5)
    space = body3.pose_space
    truth = space.sample(rng, 1)[0]
    target = body_fast.render(truth)
    poses = space.clip(truth + rng.normal(0, 2, (10, space.n_dof)) * space.steps)
    obj = Objective(body_fast, "xor", 12)
    obj.set_target(target)
    obj.evaluate(poses[:3])
    errors, split = obj.evaluate_affordable_by_chain(poses)  # 3 seen before, 7 new: 10 - 3 = 7 renders
    assert obj.renders_used == 10 and errors.shape == (10,) and split.shape == (10, 8)
    np.testing.assert_array_equal(split.sum(axis=1), errors)
    errors2, split2 = obj.evaluate_affordable_by_chain(np.concatenate([poses, space.sample(rng, 5)]))
    assert obj.renders_used == 12 and len(errors2) == len(split2) == 12  # two new poses were affordable
    np.testing.assert_array_equal(errors2[:10], obj.evaluate(poses))
    raycast = Objective(silenv.make_renderer(body3, "raycast", RES), "xor", None)
    raycast.set_target(target)
    errors3, none = raycast.evaluate_affordable_by_chain(poses)
    assert none is None and np.array_equal(errors3, raycast.evaluate(poses))


class _Asker(SequentialOptimizer):
    """Yields one batch by chain and records what it receives."""

    name = "asker"

    def _search(self, x, fx):
        self.received = yield ByChain(np.repeat(x[None], 2, axis=0))
        self.plain = yield x


def test_the_interface_carries_errors_by_chain_to_a_search_that_asks():
    problem = Problem(np.zeros(3), np.ones(3), np.full(3, 0.1), chains=([0], [1], [2]), chain_parents=(-1, 0, 0))
    assert problem.leaf_chains == [1, 2]
    opt = _Asker()
    opt.setup(problem)
    opt.start(np.full(3, 0.5), 1.0, np.random.default_rng(0))
    X = opt.ask()
    assert opt.wants_chain_errors
    with pytest.raises(Exception, match=r"chain_errors must have one row per candidate .*\(2, 4\)"):
        opt.tell(X, np.zeros(2), np.zeros((2, 3)))
    opt.tell(X, np.array([1.0, 2.0]), np.arange(8).reshape(2, 4))
    f, E = opt.received
    assert f.tolist() == [1.0, 2.0] and E.tolist() == [[0, 1, 2, 3], [4, 5, 6, 7]]
    opt.ask()
    assert not opt.wants_chain_errors
    other = _Asker()  # a driver that gives no split: the search gets None
    other.setup(problem)
    other.start(np.full(3, 0.5), 1.0, np.random.default_rng(0))
    other.tell(other.ask(), np.zeros(2))
    assert other.received[1] is None
    with pytest.raises(OptionError, match="chain_parents"):
        Problem(np.zeros(3), np.ones(3), np.full(3, 0.1), chains=([0], [1], [2]), chain_parents=(-1, 2, 0))


LIMBS = [["blocks", 0.2, {"layers": 2, "rounds": 1, "batch": 32, "skip_leaves": True}], ["limbs", 0.8, {}]]


def _displaced_limbs(body_fast):
    """A body frame whose arms and legs are 3 steps off per DOF (Gaussian, seeded) and the rest true."""
    space = body_fast.scene.pose_space
    truth = space.default.copy()
    truth[space.match("*elbow")] = np.radians(40)
    start = truth.copy()
    leaves = np.concatenate([space.chains[c] for c in space.leaf_chains if c != 2])
    start[leaves] += np.random.default_rng(11).normal(0, 3, leaves.size) * space.steps[leaves]
    return truth, space.clip(start)


def _search_frame(body_fast, truth, start, budget, split=True, optimizer=None, anchor=None):
    """One frame of a limbs-stage search (or ``optimizer``) through the tracker's door (FrameSearch.run_frame);
    ``split=False`` stands for a door that gives no errors by chain."""
    obj = Objective(body_fast, "xor", budget)
    obj.set_target(body_fast.render(truth), anchor=anchor)
    session = type("Session", (), {})()  # what FrameSearch.run_frame reads of a TrackingSession
    session.frame, session.pose, session.error, session.objective = 0, start, obj.evaluate(start), obj
    session.frame_over = False
    session.grant = lambda renders: None
    session.evaluate_affordable = obj.evaluate_affordable
    session.evaluate_affordable_by_chain = (obj.evaluate_affordable_by_chain if split
                                            else lambda poses: (obj.evaluate_affordable(poses), None))
    optimizer = optimizer or silenv.optimizers.make("staged-search", stages=LIMBS, velocity=0.0)
    FrameSearch(optimizer, body_fast.scene.pose_space, budget, seed=2).run_frame(session)
    return obj


def test_the_limbs_stage_uses_the_split_and_stays_within_budget(body_fast):
    """From four displaced limbs, 600 renders of the limbs stage with the split land closer to the true pose
    than the same stage blind to it (the tracker's door gives the split; env.step's does not)."""
    truth, start = _displaced_limbs(body_fast)
    space = body_fast.scene.pose_space
    results = {}
    for split in (True, False):
        obj = _search_frame(body_fast, truth, start, 600, split)
        assert obj.renders_used <= 600
        results[split] = (obj.best_error, np.abs(space.difference(obj.best_pose, truth)).mean())
    assert results[True][0] < results[False][0] and results[True][1] < results[False][1], results
    assert _search_frame(body_fast, truth, start, 600).best_error == results[True][0]  # deterministic


def test_limbs_stage_options_are_checked():
    with pytest.raises(OptionError, match="'batch' must be a whole number of at least 2"):
        silenv.optimizers.make("staged-search", stages=[["limbs", 1.0, {"batch": 1}]])
    with pytest.raises(OptionError, match="'spread' must be a positive"):
        silenv.optimizers.make("staged-search", stages=[["limbs", 1.0, {"spread": -1}]])


def test_the_greedy_search_probing_the_limbs_at_once_does_more_with_a_frames_renders(body_fast):
    """From four displaced limbs, 60 renders (about one sweep of the body's 28 DOFs one at a time) of the greedy
    search's ``chains`` preset land closer to the true pose than its paper preset, anchored or not, and blind to
    the split it is the paper's search again."""
    truth, start = _displaced_limbs(body_fast)
    space = body_fast.scene.pose_space
    anchor = Anchor(truth, np.where(np.arange(space.n_dof) < 9, space.steps, np.inf), 3.0, 4.0)
    for frame_anchor in (None, anchor):
        found = {}
        for preset, split in (("paper", True), ("chains", True), ("chains", False)):
            obj = _search_frame(body_fast, truth, start, 60, split, silenv.optimizers.make("hierarchical-greedy",
                                                                                           preset), frame_anchor)
            assert obj.renders_used <= 60
            found[preset, split] = obj.best_error, np.abs(space.difference(obj.best_pose, truth)).mean()
        assert found["chains", True][0] < found["paper", True][0] and found["chains", True][1] < found["paper", True][1]
        assert found["chains", False] == found["paper", True], found
