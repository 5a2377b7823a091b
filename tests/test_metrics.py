"""The accuracy figures on hand-made cases: exact values a user can check by hand."""

import numpy as np
import pytest

from silenv.tracking.metrics import frame_dof_errors_deg, joint_errors_mm, loss_runs, moving_in_truth, summarize


def test_loss_runs_find_each_loss_its_length_and_whether_it_was_recovered():
    ious = [0.9, 0.4, 0.3, 0.8, 0.9, 0.2, 0.9, 0.1, 0.1]
    assert loss_runs(ious) == [(1, 2, True), (5, 1, True), (7, 2, False)]
    assert loss_runs([0.9, 0.8]) == []
    assert loss_runs([0.6, 0.6], loss_iou=0.7) == [(0, 2, False)]


def test_summary_counts_losses_and_the_frames_to_reacquire(hand3):
    ious = np.array([0.9, 0.4, 0.3, 0.8, 0.9, 0.2, 0.9, 0.1, 0.1])
    poses = np.zeros((ious.size, hand3.pose_space.n_dof))
    out = summarize(hand3, poses, None, ious, camera_ious={"front": ious, "side": np.ones(ious.size)})
    assert out["lost_frames"] == 5 and out["losses"] == 3 and out["recovered_losses"] == 2
    assert out["mean_frames_to_reacquire"] == pytest.approx(1.5)
    assert out["mean_iou_front"] == pytest.approx(ious.mean()) and out["mean_iou_side"] == 1.0
    assert "mean_dof_error_deg" not in out  # no ground truth, no ground-truth figures


def test_still_dofs_do_not_flatter_the_moving_dof_error(hand3):
    space = hand3.pose_space
    i = space.names.index("index_flex1")
    truths = np.zeros((4, space.n_dof))
    truths[:, i] = np.radians([0, 10, 20, 30])
    estimates = truths.copy()
    estimates[:, i] += np.radians([2, 4, 6, 8])  # 5 deg on average, on the one DOF that moves
    assert list(np.flatnonzero(moving_in_truth(space, truths))) == [i]
    np.testing.assert_allclose(frame_dof_errors_deg(hand3, estimates, truths), [2, 4, 6, 8])
    out = summarize(hand3, estimates, truths, np.ones(4))
    assert out["moving_dofs"] == ["index_flex1"]
    assert out["mean_moving_dof_error_deg"] == pytest.approx(5.0)
    assert out["mean_dof_error_deg"] == pytest.approx(5.0 / sum(space.is_rotation))  # the flattering figure
    assert out["frames_under_5deg"] == 0.5 and out["frames_under_10deg"] == 1.0


def test_joint_error_thresholds_count_frames_by_their_mean_keypoint_distance(hand3):
    space = hand3.pose_space
    truths = np.zeros((3, space.n_dof))
    estimates = truths.copy()
    estimates[:, space.names.index("root_tx")] = [0.0, 0.03, 0.06]  # every keypoint moves 0, 30, 60 mm
    np.testing.assert_allclose(joint_errors_mm(hand3, estimates, truths), [0, 30, 60], atol=1e-9)
    out = summarize(hand3, estimates, truths, np.ones(3))
    assert out["frames_under_20mm"] == pytest.approx(1 / 3) and out["frames_under_50mm"] == pytest.approx(2 / 3)
    assert out["mean_translation_error_mm"] == pytest.approx(30.0 / 3)  # root_tx off, root_ty and root_tz exact
    assert out["mean_moving_dof_error_deg"] != out["mean_moving_dof_error_deg"]  # NaN: no rotational DOF moves
