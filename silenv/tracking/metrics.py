"""Accuracy against ground truth: per-DOF error, 3D joint error in millimetres, IoU, tracking loss.

The one definition of every accuracy figure a run reports (their names and units are listed in
:mod:`silenv.output.glossary`):

- per-DOF errors are absolute differences, rotations wrapped to [0, pi] (reported in degrees) and
  translations in metres (reported in millimetres);
- a DOF *moves* in a sequence when its true value spans more than :data:`STILL_RANGE` (0.5 deg, 1 mm);
  ``mean_moving_dof_error_deg`` averages over those only, so DOFs that never move (and are therefore
  found exactly) do not flatter the figure;
- the 3D joint error of a frame is the mean distance between true and tracked keypoints (joint centres
  and sites such as fingertips, see ``Scene.keypoints``), as HumanEva reports it;
- the share of frames under a threshold: frames whose mean error over the moving rotational DOFs is
  under 5 and 10 deg (:data:`DEG_THRESHOLDS`), and frames whose joint error is under 20 and 50 mm
  (:data:`MM_THRESHOLDS`);
- a frame is *lost* when its IoU (all cameras) falls below ``loss_iou`` (default :data:`LOSS_IOU`); a
  *loss* is a run of consecutive lost frames, *recovered* when a frame at or above ``loss_iou`` follows
  it, and its length is the frames it took to re-acquire.
"""

from __future__ import annotations

from collections.abc import Sequence as Seq

import numpy as np

from silenv.model.pose_space import PoseSpace
from silenv.model.scene import Scene

__all__ = ["dof_errors", "joint_errors_mm", "moving_in_truth", "frame_dof_errors_deg", "loss_runs", "summarize",
           "LOSS_IOU", "STILL_RANGE", "DEG_THRESHOLDS", "MM_THRESHOLDS"]

LOSS_IOU = 0.5
STILL_RANGE = {"deg": 0.5, "mm": 1.0}
DEG_THRESHOLDS = (5, 10)
MM_THRESHOLDS = (20, 50)


def dof_errors(scene: Scene, estimates: np.ndarray, truths: np.ndarray) -> np.ndarray:
    """Absolute per-DOF errors ``(N, n_dof)`` in DOF units (rad, m), rotations wrapped."""
    return np.abs(scene.pose_space.difference(estimates, truths))


def moving_in_truth(space: PoseSpace, truths: np.ndarray) -> np.ndarray:
    """Which DOFs move in a true trajectory ``(N, n_dof)``: a bool mask ``(n_dof,)``."""
    truths = np.atleast_2d(truths)
    spread = np.ptp(truths, axis=0) if len(truths) else np.zeros(space.n_dof)
    limit = np.where(space.is_rotation, np.radians(STILL_RANGE["deg"]), STILL_RANGE["mm"] / 1000.0)
    return spread > limit


def frame_dof_errors_deg(scene: Scene, estimates: np.ndarray, truths: np.ndarray) -> np.ndarray:
    """Per frame ``(N,)``: the mean error in degrees over the rotational DOFs that move in ``truths``
    (over all rotational DOFs when none moves)."""
    space = scene.pose_space
    rot = space.is_rotation
    chosen = rot & moving_in_truth(space, truths)
    if not chosen.any():
        chosen = rot
    return np.degrees(dof_errors(scene, estimates, truths)[:, chosen].mean(axis=1))


def joint_errors_mm(scene: Scene, estimates: np.ndarray, truths: np.ndarray,
                    truth_scene: Scene | None = None) -> np.ndarray:
    """Mean keypoint distance per frame ``(N,)`` in millimetres.

    The estimates are posed on ``scene`` (the model), the truths on ``truth_scene`` (the world that made
    the targets; default: the model), so a model of the wrong size shows in the joint error.
    """
    est = scene.keypoints(np.atleast_2d(estimates))
    tru = (truth_scene or scene).keypoints(np.atleast_2d(truths))
    return 1000.0 * np.linalg.norm(est - tru, axis=2).mean(axis=1)


def loss_runs(ious: Seq[float] | np.ndarray, loss_iou: float = LOSS_IOU) -> list[tuple[int, int, bool]]:
    """The losses of a sequence: ``(first frame, length, recovered)`` for each run of frames under ``loss_iou``."""
    lost = np.asarray(ious, dtype=np.float64) < loss_iou
    edges = np.flatnonzero(np.diff(np.concatenate([[0], lost.astype(np.int8), [0]])))
    return [(int(a), int(b - a), bool(b < lost.size)) for a, b in zip(edges[::2], edges[1::2], strict=True)]


def summarize(scene: Scene, estimates: np.ndarray, truths: np.ndarray | None, ious: Seq[float] | np.ndarray,
              loss_iou: float = LOSS_IOU, truth_scene: Scene | None = None,
              camera_ious: dict[str, np.ndarray] | None = None) -> dict[str, float | int | list[str]]:
    """Headline figures of a tracked sequence (ground-truth ones only when ``truths`` is given).

    ``camera_ious`` maps camera names to their IoU per frame, for ``mean_iou_<camera>``.
    """
    iou = np.asarray(ious, dtype=np.float64)
    runs = loss_runs(iou, loss_iou)
    recovered = [length for _, length, back in runs if back]
    out: dict[str, float | int | list[str]] = {
        "mean_iou": float(iou.mean()), "min_iou": float(iou.min()), "loss_iou": loss_iou,
        "lost_frames": int(np.sum(iou < loss_iou)), "tracking_loss_rate": float(np.mean(iou < loss_iou)),
        "losses": len(runs), "recovered_losses": len(recovered),
        "mean_frames_to_reacquire": float(np.mean(recovered)) if recovered else float("nan"),
    }
    for name, values in (camera_ious or {}).items():
        out[f"mean_iou_{name}"] = float(np.mean(values))
    if truths is None:
        return out
    space = scene.pose_space
    err = dof_errors(scene, estimates, truths)
    rot = space.is_rotation
    moving = moving_in_truth(space, truths)
    out["moving_dofs"] = [n for n, m in zip(space.names, moving, strict=True) if m]
    if rot.any():
        deg = np.degrees(err[:, rot])
        out.update(mean_dof_error_deg=float(deg.mean()), median_dof_error_deg=float(np.median(deg)),
                   max_dof_error_deg=float(deg.max()))
        moving_rot = moving & rot
        out["mean_moving_dof_error_deg"] = float(np.degrees(err[:, moving_rot]).mean()) if moving_rot.any() \
            else float("nan")
        per_frame = frame_dof_errors_deg(scene, estimates, truths)
        for limit in DEG_THRESHOLDS:
            out[f"frames_under_{limit}deg"] = float(np.mean(per_frame < limit))
    if (~rot).any():
        out["mean_translation_error_mm"] = float(1000.0 * err[:, ~rot].mean())
    joints = joint_errors_mm(scene, estimates, truths, truth_scene)
    out.update(mean_joint_error_mm=float(joints.mean()), max_joint_error_mm=float(joints.max()))
    for limit in MM_THRESHOLDS:
        out[f"frames_under_{limit}mm"] = float(np.mean(joints < limit))
    return out
