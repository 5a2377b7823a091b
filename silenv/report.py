"""Write a tracking run to a folder: metrics.csv, summary.json, angles.png, video.mp4.

- ``metrics.csv``: one row per frame: error, IoU, renders, evaluations, seconds, mean 3D joint error in
  mm, and per DOF the absolute error (``err_deg_<dof>`` for rotations, ``err_mm_<dof>`` for translations);
  ground-truth columns are left out for sequences without ground truth;
- ``summary.json``: :meth:`TrackingResult.summary` (accuracy, budget, speed, settings);
- ``angles.png``: true and tracked values of every DOF over time (matplotlib);
- ``video.mp4``: per frame and camera the input, the model and their overlay, as the paper's figures.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import cv2
import matplotlib
import numpy as np

from silenv.exceptions import OutputError
from silenv.metrics import dof_errors, joint_errors_mm
from silenv.output import atomic_path, write_text_atomic
from silenv.rendering import Renderer
from silenv.tracker import TrackingResult
from silenv.visualize import comparison_panel

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

__all__ = ["write_report"]


def _units(result: TrackingResult) -> tuple[np.ndarray, list[str]]:
    space = result.scene.pose_space
    scale = np.where(space.is_rotation, 180.0 / np.pi, 1000.0)
    unit = ["deg" if r else "mm" for r in space.is_rotation]
    return scale, unit


def write_metrics_csv(result: TrackingResult, path: Path) -> None:
    space = result.scene.pose_space
    truths = result.truths
    scale, unit = _units(result)
    header = ["frame", "error", "iou", "renders", "evaluations", "seconds", "skipped", "empty_cameras"]
    rows = [[r.frame, r.error, r.iou, r.renders, r.evaluations, r.seconds, int(r.skipped), r.empty_cameras]
            for r in result.records]
    if truths is not None:
        header += ["joint_error_mm"] + [f"err_{u}_{n}" for u, n in zip(unit, space.names, strict=True)]
        errs = dof_errors(result.scene, result.poses, truths) * scale
        joints = joint_errors_mm(result.scene, result.poses, truths, result.sequence.world_scene)
        rows = [row + [j, *e] for row, j, e in zip(rows, joints, errs, strict=True)]
    with path.open("w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(header)
        for row in rows:
            writer.writerow([f"{v:.6g}" if isinstance(v, float) else v for v in row])


def plot_angles(result: TrackingResult, path: Path) -> None:
    space = result.scene.pose_space
    scale, unit = _units(result)
    poses = result.poses * scale
    truths = None if result.truths is None else result.truths * scale
    frames = [r.frame for r in result.records]
    cols = 6
    rows = int(np.ceil(space.n_dof / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(3.0 * cols, 2.0 * rows), sharex=True, squeeze=False)
    for i, ax in enumerate(axes.flat):
        if i >= space.n_dof:
            ax.axis("off")
            continue
        if truths is not None:
            ax.plot(frames, truths[:, i], color="0.3", lw=1.5, label="true")
        ax.plot(frames, poses[:, i], color="tab:red", lw=1.0, label="tracked")
        ax.set_title(f"{space.names[i]} [{unit[i]}]", fontsize=8)
        ax.tick_params(labelsize=7)
    axes.flat[0].legend(fontsize=7)
    fig.suptitle(f"{result.settings.get('scene')} / {result.settings.get('sequence')}: "
                 f"{result.settings.get('optimizer')}, {result.settings.get('renders_per_frame')} renders per frame")
    fig.supxlabel("frame")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_video(result: TrackingResult, renderer: Renderer, path: Path, scale: int = 3) -> Path:
    """Side-by-side video; MPEG-4 (mp4v), falling back to Motion-JPEG .avi where mp4v is missing.

    Written to a temporary name and renamed into place, so a video file is always complete.
    """
    fps = float(result.sequence.fps)
    if not (np.isfinite(fps) and fps > 0):
        raise OutputError(f"cannot write a video at {fps} frames per second; the sequence's fps must be finite "
                          "and positive")
    models = renderer.render(result.poses)
    first = comparison_panel(result.sequence.target(result.records[0].frame), models[0], scale)
    size = (first.shape[1], first.shape[0])
    for suffix, fourcc in ((".mp4", "mp4v"), (".avi", "MJPG")):  # the first codec this OpenCV has
        target = path.with_suffix(suffix)
        with atomic_path(target) as temp:
            writer = cv2.VideoWriter(str(temp), cv2.VideoWriter.fourcc(*fourcc), fps, size)
            if not writer.isOpened():
                writer.release()
                continue  # nothing written: atomic_path leaves no file
            try:
                for rec, model in zip(result.records, models, strict=True):
                    panel = comparison_panel(result.sequence.target(rec.frame), model, scale)
                    cv2.putText(panel, f"{rec.frame}", (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 0), 1)
                    writer.write(cv2.cvtColor(panel, cv2.COLOR_RGB2BGR))
            finally:
                writer.release()
        return target
    raise OutputError(f"OpenCV cannot write a video at {path} (neither mp4v nor MJPG is available)")


def write_report(result: TrackingResult, renderer: Renderer, out: str | Path, video: bool = True,
                 plot: bool = True) -> dict[str, Path]:
    """Write the run's files into ``out`` (created); returns what was written, by kind.

    Each file is written under a temporary name and renamed into place, and ``summary.json`` comes last:
    a folder without it holds an incomplete run. Check ``out`` before the work with
    :func:`silenv.output.prepare_run_folder`.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    written = {"metrics": out / "metrics.csv"}
    with atomic_path(written["metrics"]) as temp:
        write_metrics_csv(result, temp)
    if plot and result.records:
        written["plot"] = out / "angles.png"
        with atomic_path(written["plot"]) as temp:
            plot_angles(result, temp)
    if video and result.records:
        written["video"] = write_video(result, renderer, out / "video.mp4")
    written["summary"] = write_text_atomic(out / "summary.json",
                                           json.dumps(result.summary(), indent=2, default=_json_default) + "\n")
    return written


def _json_default(value):
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"cannot write {type(value).__name__} to JSON")
