"""The motion prior: on a fast steady motion it cuts the error at equal budget."""

import numpy as np

from silenv.input.sequences import SyntheticSequence
from silenv.tracking.build import build_model, build_world
from silenv.tracking.config import RunConfig
from silenv.tracking.loop import ConstantVelocity
from silenv.tracking.tracker import Tracker


def test_the_motion_prior_helps_on_a_fast_sequence_at_equal_budget():
    world, _ = build_world(RunConfig(sequence="static"))
    space = world.scene.pose_space
    t = np.linspace(0.0, 1.0, 16)[:, None]  # 8 deg of turn, 4 mm and 4 deg of flexion per frame
    end = space.offset({"root_rz": 120, "root_tx": 0.06, "index_flex1": 60, "middle_flex1": 60})
    sequence = SyntheticSequence(world, space.clip(space.default + t * (end - space.default)), name="steady")
    errors = {}
    for damping in (None, 0.8, 1.0):
        hooks = [] if damping is None else [ConstantVelocity(damping)]
        result = Tracker(build_model(RunConfig()), renders_per_frame=50, hooks=hooks).run(sequence)
        errors[damping] = result.summary()["mean_joint_error_mm"]
        assert result.renders.max() <= 50  # equal budget: the prediction is one of the frame's renders
    assert errors[0.8] < 0.8 * errors[None]
    assert errors[1.0] < 0.2 * errors[None]  # a steady motion is predicted exactly
