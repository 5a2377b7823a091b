"""Accuracy against ground truth: per-DOF error, 3D joint error in millimetres, IoU, tracking loss.

Per-DOF errors are absolute differences, rotations wrapped to [0, pi] (reported in degrees) and
translations in metres (reported in millimetres). The 3D joint error is the mean distance between true
and tracked keypoints (joint centres and sites such as fingertips, see ``Scene.keypoints``). A frame
counts as lost when its IoU falls below ``loss_iou`` (default 0.5).
"""

from __future__ import annotations

from collections.abc import Sequence as Seq

import numpy as np

from silenv.scene import Scene

__all__ = ["dof_errors", "joint_errors_mm", "summarize", "LOSS_IOU"]

LOSS_IOU = 0.5


def dof_errors(scene: Scene, estimates: np.ndarray, truths: np.ndarray) -> np.ndarray:
    """Absolute per-DOF errors ``(N, n_dof)`` in DOF units (rad, m), rotations wrapped."""
    return np.abs(scene.pose_space.difference(estimates, truths))


def joint_errors_mm(scene: Scene, estimates: np.ndarray, truths: np.ndarray,
                    truth_scene: Scene | None = None) -> np.ndarray:
    """Mean keypoint distance per frame ``(N,)`` in millimetres.

    The estimates are posed on ``scene`` (the model), the truths on ``truth_scene`` (the world that made
    the targets; default: the model), so a model of the wrong size shows in the joint error.
    """
    est = scene.keypoints(np.atleast_2d(estimates))
    tru = (truth_scene or scene).keypoints(np.atleast_2d(truths))
    return 1000.0 * np.linalg.norm(est - tru, axis=2).mean(axis=1)


def summarize(scene: Scene, estimates: np.ndarray, truths: np.ndarray | None, ious: Seq[float] | np.ndarray,
              loss_iou: float = LOSS_IOU, truth_scene: Scene | None = None) -> dict[str, float]:
    """Headline figures of a tracked sequence (ground-truth ones only when ``truths`` is given)."""
    iou = np.asarray(ious, dtype=np.float64)
    out: dict[str, float] = {"mean_iou": float(iou.mean()), "min_iou": float(iou.min()), "loss_iou": loss_iou,
                             "lost_frames": int(np.sum(iou < loss_iou)),
                             "tracking_loss_rate": float(np.mean(iou < loss_iou))}
    if truths is None:
        return out
    err = dof_errors(scene, estimates, truths)
    rot = scene.pose_space.is_rotation
    if rot.any():
        deg = np.degrees(err[:, rot])
        out.update(mean_dof_error_deg=float(deg.mean()), median_dof_error_deg=float(np.median(deg)),
                   max_dof_error_deg=float(deg.max()))
    if (~rot).any():
        out["mean_translation_error_mm"] = float(1000.0 * err[:, ~rot].mean())
    joints = joint_errors_mm(scene, estimates, truths, truth_scene)
    out.update(mean_joint_error_mm=float(joints.mean()), max_joint_error_mm=float(joints.max()))
    return out
