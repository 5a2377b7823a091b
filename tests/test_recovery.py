"""Loss detection and recovery on an injected failure; the global fit behind it."""

import numpy as np
import pytest

from silenv.core.exceptions import OptionError
from silenv.input.sequences import SyntheticSequence
from silenv.model.cameras import Camera, CameraRig
from silenv.tracking.build import build, build_model, build_world
from silenv.tracking.config import RunConfig
from silenv.tracking.recovery import LossRecovery, silhouette_centre
from silenv.tracking.session import FrameRecord
from silenv.tracking.tracker import Tracker


def _jumping_hand(frames: int = 30, jump_at: int = 10):
    """A still hand that turns 70 deg and moves 4 cm between two frames: the greedy search loses it."""
    config = RunConfig(sequence="static", cameras=2)
    world, _ = build_world(config)
    space = world.scene.pose_space
    trajectory = np.repeat(space.default[None], frames, axis=0)
    trajectory[jump_at:] = space.offset({"root_rz": 70, "root_rx": -25, "root_tx": 0.04, "root_tz": 0.02})
    return world, build_model(config), SyntheticSequence(world, trajectory, name="jump")


def test_recovery_finds_a_track_the_greedy_search_loses():
    world, model, sequence = _jumping_hand()
    plain = Tracker(model, renders_per_frame=150).run(sequence)
    hook = LossRecovery(model.scene, model.rig, extra_renders=150)
    recovered = Tracker(model, renders_per_frame=150, hooks=[hook]).run(sequence)
    assert plain.ious[-5:].max() < 0.8  # lost for good without recovery
    assert recovered.ious[-5:].min() > 0.85  # found again with it
    assert hook.events and hook.events[0].detected in (10, 11, 12) and hook.events[0].recovered is not None
    assert recovered.renders.max() > 150  # the recovery frames spent their extra renders
    summary = recovered.summary()
    assert summary["recovery_attempts"] >= 1 and summary["recovery_successes"] >= 1
    assert summary["hooks"] == ["LossRecovery"]


def test_recovery_does_nothing_on_a_track_that_is_not_lost():
    run = build(RunConfig(sequence="abduction", frames=40, recovery=True))
    result = run.track()
    assert result.summary()["recovery_attempts"] == 0
    assert result.renders.max() <= 150


def _record(frame: int, iou: float, cameras=(1.0, 1.0)) -> FrameRecord:
    return FrameRecord(frame, np.zeros(21), 0.0, 0, iou, 10, 10, 0.0, None, camera_iou=np.array(cameras))


def test_a_loss_is_a_drop_below_its_recent_level_in_all_cameras_or_one():
    _, model, _ = _jumping_hand()
    hook = LossRecovery(model.scene, model.rig, patience=2)
    for f in range(5):
        hook.frame_done(_record(f, 0.9, (0.9, 0.9)))
    hook.frame_done(_record(5, 0.85, (0.9, 0.5)))  # one camera collapsed: bad, but one frame is not a loss
    assert not hook.recovering
    hook.frame_done(_record(6, 0.86, (0.9, 0.5)))
    assert hook.recovering and hook.events[0].detected == 6
    hook.frame_done(_record(7, 0.9, (0.9, 0.9)))
    assert not hook.recovering and hook.events[0].recovered == 7


def test_a_sudden_fall_from_the_recent_level_is_a_loss_once_there_is_a_level():
    _, model, _ = _jumping_hand()
    hook = LossRecovery(model.scene, model.rig, patience=2, drop=0.8, sudden=0.9)
    hook.frame_done(_record(0, 0.95))
    hook.frame_done(_record(1, 0.84))  # one good frame is no level to fall from: not bad
    hook.frame_done(_record(2, 0.84))
    assert not hook.recovering and not hook.events
    for f in range(3, 8):
        hook.frame_done(_record(f, 0.95))
    hook.frame_done(_record(8, 0.83))  # above 0.8 of 0.95 (0.76), below 0.9 of it (0.855): bad by the fall alone
    hook.frame_done(_record(9, 0.83))
    assert hook.recovering and hook.events[0].detected == 9


def test_a_loss_back_above_the_drop_level_at_its_end_holds_at_a_new_level():
    _, model, _ = _jumping_hand()
    hook = LossRecovery(model.scene, model.rig, patience=2, frames=2)
    for f in range(6):
        hook.frame_done(_record(f, 0.95))
    for f in range(6, 8):
        hook.frame_done(_record(f, 0.6))  # a loss
    assert hook.recovering
    for f in range(8, 10):  # its recovery frames end at 0.84: not the recent level, but above the drop level
        hook.propose(f, np.zeros(21), 0.0)
        hook.frame_done(_record(f, 0.84))
    assert hook.events[0].recovered == 9 and hook.events[0].given_up is None
    for f in range(10, 20):  # the new level is the reference now: no loss again at it
        hook.frame_done(_record(f, 0.84))
    assert len(hook.events) == 1 and not hook.recovering


def test_silhouette_centre_triangulates_the_object():
    rig = CameraRig([Camera.look_at("a", (0, -1, 0), (0, 0, 0), 80, 60, fovy_deg=40),
                     Camera.look_at("b", (1, 0, 0), (0, 0, 0), 80, 60, fovy_deg=40)])
    point = np.array([0.05, -0.03, 0.02])
    target = np.zeros((2, 60, 80), dtype=bool)
    for c, camera in enumerate(rig):
        u, v = np.round(camera.project(point[None])[0]).astype(int)
        target[c, v - 1:v + 2, u - 1:u + 2] = True
    centre = silhouette_centre(rig, target, prior=np.zeros(3))
    np.testing.assert_allclose(centre, point, atol=0.01)  # within the pixel rounding of 1 m away
    assert silhouette_centre(rig, np.zeros_like(target), np.zeros(3)) is None


def test_recovery_options_are_checked():
    _, model, _ = _jumping_hand()
    space, rig = model.scene, model.rig
    with pytest.raises(OptionError, match="drop must be a number from 0 to 1"):
        LossRecovery(space, rig, drop=1.5)
    with pytest.raises(OptionError, match="patience must be a whole number of at least 1"):
        LossRecovery(space, rig, patience=0)
    with pytest.raises(OptionError, match="grid_deg must be a non-empty list"):
        LossRecovery(space, rig, grid_deg=())
    with pytest.raises(OptionError, match="run setting 'recovery' must be true or false"):
        RunConfig(recovery="yes")


def test_a_loss_not_found_within_its_recovery_frames_is_given_up_not_counted_found():
    _, model, _ = _jumping_hand()
    hook = LossRecovery(model.scene, model.rig, patience=2, frames=3)
    for f in range(5):
        hook.frame_done(_record(f, 0.9))
    for f in range(5, 30):  # the IoU falls for good: the search proposes, finds nothing
        if hook.recovering:
            hook.propose(f, np.zeros(21), 0.0)
        hook.frame_done(_record(f, 0.3))
    assert hook.events[0].recovered is None and hook.events[0].given_up is not None
    assert hook.summary() == {"recovery_attempts": 1, "recovery_successes": 0}
    assert not hook.recovering  # the new level is the reference: no extra renders spent on every frame


def test_recovery_and_frame_differences_together_still_find_the_track():
    from silenv.tracking.frame_differences import FrameDifferences

    _, model, sequence = _jumping_hand()
    alone = Tracker(model, hooks=[LossRecovery(model.scene, model.rig)]).run(sequence)
    both = Tracker(model, hooks=[LossRecovery(model.scene, model.rig),
                                 FrameDifferences(model.scene, model.rig)]).run(sequence)
    assert both.ious[-5:].min() > 0.85 and both.ious[-5:].min() >= alone.ious[-5:].min() - 0.02


def test_granted_renders_last_one_frame():
    from silenv.tracking.objective import Objective

    _, model, sequence = _jumping_hand()
    objective = Objective(model, "xor", 10)
    objective.set_target(sequence.target(0))
    objective.grant(5)
    assert objective.frame_budget == 15 and objective.renders_left == 15
    objective.set_target(sequence.target(1))
    assert objective.frame_budget == 10
    with pytest.raises(OptionError, match="extra renders must be a whole number of at least 0"):
        objective.grant(-1)


def test_recovery_works_on_a_model_whose_root_does_not_turn(tmp_path):
    cart = tmp_path / "cart.xml"
    cart.write_text("""<mujoco><worldbody><geom type="plane" size="2 2 0.1"/>
      <body name="cart" pos="0 0 0.3"><joint name="slide" type="slide" axis="1 0 0" range="-0.5 0.5"/>
        <geom type="box" size="0.2 0.1 0.05"/>
        <body name="pole" pos="0 0 0.05"><joint name="hinge" axis="0 1 0" range="-90 90"/>
          <geom type="capsule" fromto="0 0 0 0 0 0.6" size="0.03"/></body></body></worldbody></mujoco>""")
    result = build(RunConfig(scene=str(cart), sequence="random", cameras=1, frames=6, recovery=True)).track()
    assert len(result.records) == 6 and result.ious.mean() > 0.8


class _OracleRoot:
    """A learned guess that knows the truth's root: it checks that it is handed the model's silhouettes at
    the pose it corrects, and moves that pose's root to the truth's."""

    def __init__(self, model, truth):
        self.model, self.truth, self.calls = model, truth, 0

    def __call__(self, target, silhouettes, pose):
        self.calls += 1
        np.testing.assert_array_equal(silhouettes, self.model.render(pose[None])[0])
        moved = pose.copy()
        moved[:6] = self.truth[:6]
        return moved


def test_a_learned_guess_refines_the_hypotheses_within_the_recovery_frames_budget():
    _, model, sequence = _jumping_hand(20, jump_at=8)
    truth = sequence.trajectory[-1]
    guess = _OracleRoot(model, truth)
    # a grid far from the jump (10 deg offsets about the start): only the guess can bring the root there
    hook = LossRecovery(model.scene, model.rig, extra_renders=150, grid_deg=(-10.0, 0.0, 10.0), samples=4,
                        guess=guess, draw=model.render, guess_rounds=2, guess_keep=3)
    result = Tracker(model, renders_per_frame=150, hooks=[hook]).run(sequence)
    plain_hook = LossRecovery(model.scene, model.rig, extra_renders=150, grid_deg=(-10.0, 0.0, 10.0), samples=4)
    plain = Tracker(model, renders_per_frame=150, hooks=[plain_hook]).run(sequence)
    assert guess.calls and guess.calls <= 2 * 3 * hook.frames  # guess_keep poses per round, rounds per frame
    assert hook.events[0].recovered is not None and result.ious[-5:].min() > 0.9
    assert plain.ious[-5:].min() < 0.8 and plain_hook.events[0].recovered is None


def test_a_learned_guess_needs_the_models_silhouettes_and_recovery_on():
    _, model, _ = _jumping_hand()
    with pytest.raises(OptionError, match="a learned guess needs draw"):
        LossRecovery(model.scene, model.rig, guess=lambda t, m, p: p)
    with pytest.raises(OptionError, match="guess_rounds must be a whole number of at least 1"):
        LossRecovery(model.scene, model.rig, guess=lambda t, m, p: p, draw=model.render, guess_rounds=0)
    with pytest.raises(OptionError, match="'recovery_guess' must be null unless recovery is true"):
        RunConfig(recovery_guess="learned:runs/x")
    with pytest.raises(OptionError, match=r"'recovery_guess' must be KIND:ARGUMENT of an installed first-guess "
                                          r"plug-in \(learned:FOLDER\)"):
        RunConfig(recovery=True, recovery_guess="runs/x")
