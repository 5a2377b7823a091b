"""Frame differences: DOFs whose parts lie where the input did not change cost no budget."""

import numpy as np
import pytest

from silenv.core.exceptions import OptionError
from silenv.input.sequences import SyntheticSequence
from silenv.tracking.build import build, build_model, build_world
from silenv.tracking.config import RunConfig
from silenv.tracking.frame_differences import FrameDifferences
from silenv.tracking.tracker import Tracker


def _hand():
    config = RunConfig(sequence="static")
    world, _ = build_world(config)
    return world, build_model(config)


def test_a_still_input_freezes_every_dof_and_spends_no_render_after_the_first_frame():
    world, model = _hand()
    space = world.scene.pose_space
    sequence = SyntheticSequence(world, np.repeat(space.offset({"index_flex1": 20})[None], 6, axis=0))
    hook = FrameDifferences(model.scene, model.rig)
    result = Tracker(model, hooks=[hook]).run(sequence, start=space.offset({"index_flex1": 20}))
    assert result.renders[1:].sum() == 0
    assert hook.frozen_share == pytest.approx(5 / 6)  # every DOF of every frame after the first
    assert result.summary()["frozen_share"] == pytest.approx(5 / 6)


def test_only_the_dofs_of_the_moving_finger_and_the_root_stay_free():
    world, model = _hand()
    space = world.scene.pose_space
    poses = np.stack([space.offset({"index_flex1": 10 * k, "index_flex2": 10 * k}) for k in range(3)])
    sequence = SyntheticSequence(world, poses)
    hook = FrameDifferences(model.scene, model.rig)
    hook.reset(None, np.random.default_rng(0))
    for frame in range(2):
        hook.observe(frame, sequence.target(frame))
        hook.propose(frame, poses[max(frame - 1, 0)], 0.0)
    frozen = hook.frozen(1)
    free = {space.names[i] for i in np.flatnonzero(~frozen)}
    assert {"index_abd", "index_flex1", "index_flex2"} <= free
    assert {n for n in space.names if n.startswith("root_")} <= free  # the root moves every part
    # the thumb lies apart from the index in both views; the other fingers touch it in one at 80x60
    assert all(frozen[space.index(n)] for n in ("thumb_abd", "thumb_flex1", "thumb_flex2"))


def test_single_pixel_flicker_is_not_motion():
    world, model = _hand()
    space = world.scene.pose_space
    target = SyntheticSequence(world, space.default[None]).target(0)
    flicker = target.copy()
    flicker[0, 5, 5] ^= True
    flicker[1, 40, 70] ^= True
    hook = FrameDifferences(model.scene, model.rig, margin_px=2)
    hook.observe(0, target)
    hook.propose(0, space.default, 0.0)
    hook.observe(1, flicker)
    hook.propose(1, space.default, 0.0)
    assert hook.frozen(1) is not None and hook.frozen(1).all()


def test_frame_differences_save_budget_and_keep_accuracy_on_a_partial_motion():
    plain = build(RunConfig(sequence="abduction", frames=40)).track().summary()
    held = build(RunConfig(sequence="abduction", frames=40, frame_differences=True)).track().summary()
    assert held["mean_renders_used"] < 0.8 * plain["mean_renders_used"]
    assert held["mean_joint_error_mm"] < plain["mean_joint_error_mm"] + 3.0
    assert held["frozen_share"] > 0.2 and held["hooks"] == ["FrameDifferences"]


def test_margin_is_checked():
    _, model = _hand()
    with pytest.raises(OptionError, match="margin_px must be a whole number from 0 to 50"):
        FrameDifferences(model.scene, model.rig, margin_px=-1)
