import numpy as np
import pytest

import silenv
from silenv.core.exceptions import OptionError, UsageError
from silenv.tracking.loop import ConstantVelocity, FrameHook, FrameSearch
from silenv.tracking.session import FrameRecord

SPACE = silenv.load_scene("hand").pose_space


class Recorder(FrameHook):
    """Proposes a fixed pose each frame and remembers what it was told."""

    def __init__(self, pose):
        self.pose, self.calls = pose, []

    def reset(self, problem, rng):
        self.calls.append("reset")

    def propose(self, frame, pose, error):
        self.calls.append(("propose", frame))
        return self.pose

    def frame_done(self, record):
        self.calls.append(("done", record.frame))


def _record(frame, pose):
    return FrameRecord(frame, pose, 0.0, 0, 1.0, 0, 0, 0.0, None)


def test_proposals_come_first_and_the_optimiser_starts_from_the_best():
    proposal = SPACE.default + 0.5 * SPACE.steps
    hook = Recorder(proposal)
    search = FrameSearch("hierarchical-greedy", SPACE, 150, hooks=[hook])
    search.reset()
    search.begin_frame(0, SPACE.default, 10.0)
    np.testing.assert_array_equal(search.ask(), proposal[None])
    search.tell(proposal[None], np.array([4.0]))  # better than the carried pose
    first = search.ask()[0]  # the optimiser's first probe: one step from the proposal, not from the default
    assert np.count_nonzero(first != proposal) == 1
    search.end_frame(_record(0, proposal))
    assert hook.calls == ["reset", ("propose", 0), ("done", 0)]


def test_a_worse_proposal_is_dropped_and_a_cut_off_one_ends_the_frame():
    search = FrameSearch("hierarchical-greedy", SPACE, 150, hooks=[Recorder(SPACE.upper)])
    search.reset()
    search.begin_frame(0, SPACE.default, 1.0)
    search.tell(search.ask(), np.array([7.0]))
    assert np.count_nonzero(search.ask()[0] != SPACE.default) == 1  # started from the carried pose
    search.begin_frame(1, SPACE.default, 1.0)
    search.tell(search.ask()[:0], np.array([]))  # the budget ran out before the proposal was drawn
    assert search.ask() is None  # the frame is over: nothing more to ask until the next one
    search.begin_frame(2, SPACE.default, 1.0)
    assert search.ask() is not None


class Rounds(FrameHook):
    """Proposes two poses, then refines its better one by a step on the first DOF, ``rounds`` times."""

    def __init__(self, rounds):
        self.rounds, self.told = rounds, []

    def propose(self, frame, pose, error):
        self.left = self.rounds
        return np.stack([pose + SPACE.steps, pose - SPACE.steps])

    def refine(self, frame, poses, errors):
        self.told.append((frame, poses.copy(), errors.copy()))
        if not self.left:
            return None
        self.left -= 1
        moved = poses[np.argmin(errors)].copy()
        moved[0] += SPACE.steps[0]
        return moved


def test_a_hook_refines_its_own_proposals_in_rounds_before_the_optimiser_starts():
    hook, other = Rounds(2), Recorder(SPACE.default + 2 * SPACE.steps)
    search = FrameSearch("hierarchical-greedy", SPACE, 150, hooks=[other, hook])
    search.reset()
    search.begin_frame(0, SPACE.default, 10.0)
    first = search.ask()
    assert first.shape == (3, SPACE.n_dof)  # both hooks' proposals, in the hooks' order
    search.tell(first, np.array([9.0, 8.0, 6.0]))
    # the hook hears its own two poses and their errors only
    np.testing.assert_array_equal(hook.told[0][1], first[1:])
    np.testing.assert_array_equal(hook.told[0][2], [8.0, 6.0])
    second = search.ask()
    np.testing.assert_allclose(second, [first[2] + np.eye(SPACE.n_dof)[0] * SPACE.steps])  # its better, moved
    search.tell(second, np.array([5.0]))
    third = search.ask()
    np.testing.assert_allclose(third[0, 0], second[0, 0] + SPACE.steps[0])
    search.tell(third, np.array([7.0]))  # worse: the best stays the second round's pose
    assert len(hook.told) == 3  # its last refine returned None: the optimiser starts
    probe = search.ask()[0]
    assert np.count_nonzero(probe != second[0]) == 1  # one step from the best pose of every round


def test_a_round_cut_off_by_the_budget_ends_the_frame_without_a_refine():
    hook = Rounds(3)
    search = FrameSearch("hierarchical-greedy", SPACE, 150, hooks=[hook])
    search.reset()
    search.begin_frame(0, SPACE.default, 10.0)
    poses = search.ask()
    search.tell(poses[:1], np.array([4.0]))
    assert hook.told == [] and search.ask() is None


def test_constant_velocity_extrapolates_the_last_motion():
    hook = ConstantVelocity(damping=0.5)
    search = FrameSearch("hierarchical-greedy", SPACE, 150, hooks=[hook])
    search.reset()
    a, b = SPACE.default.copy(), SPACE.default.copy()
    b[SPACE.index("index_flex1")] += 0.2
    for frame, pose in enumerate((a, b)):
        search.begin_frame(frame, pose, 1.0)
        search.end_frame(_record(frame, pose))
    assert hook.propose(2, b, 1.0)[0][SPACE.index("index_flex1")] == pytest.approx(b[SPACE.index("index_flex1")] + 0.1)
    search.reset()
    assert hook.propose(0, b, 1.0) is None  # nothing known after a reset
    with pytest.raises(OptionError, match=r"damping must be a number in \[0, 1\]"):
        ConstantVelocity(1.5)


def test_bad_hooks_and_calls_out_of_order_are_refused():
    with pytest.raises(OptionError, match="hooks must be FrameHook instances, got int"):
        FrameSearch("hierarchical-greedy", SPACE, 150, hooks=[3])
    with pytest.raises(UsageError, match=r"call begin_frame\(\) before ask\(\)"):
        FrameSearch("hierarchical-greedy", SPACE, 150).ask()
    with pytest.raises(OptionError, match="needs a budget of at least 42"):
        FrameSearch("hierarchical-greedy", SPACE, 30)


def test_the_tracker_tells_hooks_about_every_frame():
    renderer = silenv.make_renderer(silenv.load_scene("hand", cameras=2), "fast", (80, 60))
    hook = Recorder(None)
    seq = silenv.make_sequence("flexion", renderer, frames=4)
    result = silenv.Tracker(renderer, hooks=[hook, ConstantVelocity()]).run(seq)
    assert hook.calls == ["reset", *[c for f in range(4) for c in (("propose", f), ("done", f))]]
    assert result.settings["hooks"] == ["Recorder", "ConstantVelocity"]


def test_only_the_hooks_that_proposed_are_refined_and_an_empty_round_starts_the_optimiser():
    class Empty(Rounds):
        def refine(self, frame, poses, errors):
            self.told.append(frame)
            return np.empty((0, SPACE.n_dof))

    class Silent(Rounds):
        def propose(self, frame, pose, error):
            return None

    empty, silent = Empty(1), Silent(1)
    search = FrameSearch("hierarchical-greedy", SPACE, 150, hooks=[empty, silent])
    search.reset()
    search.begin_frame(0, SPACE.default, 10.0)
    poses = search.ask()
    search.tell(poses, np.array([3.0, 4.0]))
    assert empty.told == [0] and silent.told == []
    probe = search.ask()[0]  # nothing more proposed: the optimiser, from the best proposal
    assert np.count_nonzero(probe != poses[0]) == 1
