"""Write a tracking run to a folder: what people read (a web page, plots, a video) and what programs read.

- ``metrics.csv``: one row per frame (columns in :data:`silenv.output.glossary.METRICS_COLUMNS`);
- ``summary.json``: :meth:`TrackingResult.summary` (keys in :data:`silenv.output.glossary.SUMMARY_KEYS`),
  written last: a folder without it holds an incomplete run;
- ``error.png``: the pixel error, the IoU and (with ground truth) the 3D joint error over time;
- ``angles.png``: true and tracked values of the DOFs that move; those that stay still are listed in
  the report instead of drawn as flat lines;
- ``video.mp4``: H.264, per frame and camera the input, the model and their overlay, labelled
  (:class:`~silenv.output.visualize.ComparisonView`);
- ``report.html``: one self-contained page of all the above, its charts interactive and tied to the video
  (:mod:`silenv.output.report_html`).
"""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Any

import matplotlib
import numpy as np
from tqdm.auto import tqdm

from silenv.output.files import atomic_path, to_json, write_text_atomic
from silenv.output.report_html import NO_VIDEO_FLAG, RunFigures, report_page
from silenv.output.video import h264_writer
from silenv.output.visualize import ComparisonView
from silenv.rendering import Renderer
from silenv.tracking.metrics import LOSS_IOU, STILL_RANGE, dof_errors, joint_errors_mm, moving_in_truth
from silenv.tracking.tracker import TrackingResult

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.ticker import MaxNLocator  # noqa: E402

__all__ = ["write_report", "write_metrics_csv", "plot_errors", "plot_angles", "moving_dofs", "write_video"]

_RENDER_CHUNK = 64  # poses rendered at once for the video


def _units(result: TrackingResult) -> tuple[np.ndarray, list[str]]:
    space = result.scene.pose_space
    scale = np.where(space.is_rotation, 180.0 / np.pi, 1000.0)
    unit = ["deg" if r else "mm" for r in space.is_rotation]
    return scale, unit


def write_metrics_csv(result: TrackingResult, path: Path) -> None:
    """One row per frame; ground-truth columns only for sequences that have ground truth."""
    space = result.scene.pose_space
    truths = result.truths
    scale, unit = _units(result)
    header = ["frame", "error", "pixel_error", "iou", "renders", "evaluations", "seconds", "skipped",
              "empty_cameras"]
    rows: list[list[Any]] = [[r.frame, r.error, r.pixel_error, r.iou, r.renders, r.evaluations, r.seconds,
                              int(r.skipped), r.empty_cameras] for r in result.records]
    cameras = result.camera_ious
    header += [f"iou_{name}" for name in cameras]
    rows = [row + [values[i] for values in cameras.values()] for i, row in enumerate(rows)]
    header += [f"pose_{u}_{n}" for u, n in zip(unit, space.names, strict=True)]
    poses = result.poses * scale
    rows = [row + list(p) for row, p in zip(rows, poses, strict=True)]
    if truths is not None:
        header += ["joint_error_mm"] + [f"err_{u}_{n}" for u, n in zip(unit, space.names, strict=True)]
        header += [f"true_{u}_{n}" for u, n in zip(unit, space.names, strict=True)]
        errs = dof_errors(result.scene, result.poses, truths) * scale
        joints = joint_errors_mm(result.scene, result.poses, truths, result.sequence.world_scene)
        rows = [row + [j, *e, *t] for row, j, e, t in zip(rows, joints, errs, truths * scale, strict=True)]
    with path.open("w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(header)
        for row in rows:
            writer.writerow([f"{v:.6g}" if isinstance(v, (float, np.floating)) else v for v in row])


def moving_dofs(result: TrackingResult) -> tuple[list[int], list[int]]:
    """Indices of the DOFs whose true or tracked value moves (:func:`silenv.tracking.metrics.moving_in_truth`), and the
    rest (for plots)."""
    space = result.scene.pose_space
    mask = moving_in_truth(space, result.poses)
    if result.truths is not None:
        mask |= moving_in_truth(space, result.truths)
    return [int(i) for i in np.flatnonzero(mask)], [int(i) for i in np.flatnonzero(~mask)]


def _frames(result: TrackingResult) -> np.ndarray:
    return np.array([r.frame for r in result.records])


def _title(result: TrackingResult) -> str:
    s = result.settings
    return (f"{s.get('scene')} / {s.get('sequence')}: {s.get('optimizer')}, {s.get('renders_per_frame')} renders "
            "per frame")


def plot_errors(result: TrackingResult, path: Path) -> None:
    """Pixel error, IoU (lost frames shaded) and, with ground truth, joint error, frame by frame."""
    frames = _frames(result)
    truths = result.truths
    panels = 3 if truths is not None else 2
    fig, axes = plt.subplots(panels, 1, figsize=(9.0, 2.1 * panels + 0.6), sharex=True, squeeze=False)
    ax = axes[0, 0]
    ax.plot(frames, [r.pixel_error for r in result.records], color="tab:red", lw=1.2)
    ax.set_ylabel("pixels differing\n(XOR, all cameras)", fontsize=8)
    ax.set_ylim(bottom=0)
    ax = axes[1, 0]
    ax.plot(frames, result.ious, color="tab:blue", lw=1.2)
    ax.axhline(LOSS_IOU, color="0.4", ls="--", lw=0.8)
    ax.text(frames[0], LOSS_IOU, " lost below", va="bottom", fontsize=7, color="0.3")
    lost = result.ious < LOSS_IOU
    if lost.any():
        ax.fill_between(frames, 0, 1, where=lost, color="tab:red", alpha=0.15, step="mid", label="lost")
        ax.legend(fontsize=7, loc="lower left")
    ax.set_ylim(0, 1.02)
    ax.set_ylabel("IoU", fontsize=8)
    if truths is not None:
        ax = axes[2, 0]
        joints = joint_errors_mm(result.scene, result.poses, truths, result.sequence.world_scene)
        ax.plot(frames, joints, color="tab:purple", lw=1.2)
        ax.set_ylim(bottom=0)
        ax.set_ylabel("3D joint error\n(mm, mean)", fontsize=8)
    skipped = frames[[r.skipped for r in result.records]]
    for row in axes[:, 0]:
        row.xaxis.set_major_locator(MaxNLocator(integer=True))
        row.tick_params(labelsize=7)
        row.grid(alpha=0.3)
        for f in skipped:
            row.axvline(f, color="0.6", lw=0.5, alpha=0.6)
    axes[-1, 0].set_xlabel("frame", fontsize=8)
    fig.suptitle(_title(result) + (" (grey lines: skipped frames)" if len(skipped) else ""), fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def plot_angles(result: TrackingResult, path: Path, dofs: list[int]) -> None:
    """True and tracked value of each of ``dofs`` (indices) over time, one small panel each."""
    space = result.scene.pose_space
    scale, unit = _units(result)
    poses = result.poses * scale
    truths = None if result.truths is None else result.truths * scale
    frames = _frames(result)
    cols = min(4, len(dofs))
    rows = math.ceil(len(dofs) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.3 * cols, 2.0 * rows + 0.7), sharex=True, squeeze=False)
    for k, ax in enumerate(axes.flat):
        if k >= len(dofs):
            ax.axis("off")
            continue
        i = dofs[k]
        if truths is not None:
            ax.plot(frames, truths[:, i], color="0.35", lw=1.8, label="true")
        ax.plot(frames, poses[:, i], color="tab:red", lw=1.0, label="tracked")
        low, high = ax.get_ylim()
        floor = 4 * STILL_RANGE[unit[i]]  # no magnified noise: at least this span on the axis
        if high - low < floor:
            mid = (high + low) / 2
            ax.set_ylim(mid - floor / 2, mid + floor / 2)
        ax.set_title(f"{space.names[i]} [{unit[i]}]", fontsize=8)
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.3)
    handles, labels = axes.flat[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="upper right", fontsize=8, ncols=2)
    fig.suptitle(_title(result), fontsize=9, x=0.02, ha="left")
    fig.supxlabel("frame", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def video_scale(width: int) -> int:
    """Magnification that makes a camera image at least 200 pixels wide in the video."""
    return max(1, math.ceil(200 / width))


def _caption(result: TrackingResult, index: int, joint_mm: float | None) -> str:
    rec = result.records[index]
    measure = str(result.settings.get("error", "xor"))
    parts = [f"frame {rec.frame} ({rec.frame / result.sequence.fps:.2f} s)", f"{rec.pixel_error} px differ",
             f"IoU {rec.iou:.3f}"]
    if measure != "xor":
        parts.append(f"{measure} {rec.error:.4g}")
    if joint_mm is not None:
        parts.append(f"joints {joint_mm:.1f} mm")
    if rec.skipped:
        parts.append("SKIPPED")
    return "   ".join(parts)


def write_video(result: TrackingResult, renderer: Renderer, path: Path, progress: bool = False) -> Path:
    """The labelled side-by-side video (H.264) at the sequence's frame rate, written whole or not at all."""
    view = ComparisonView(renderer.rig.names, (renderer.height, renderer.width), video_scale(renderer.width))
    truths = result.truths
    joints = None if truths is None else joint_errors_mm(result.scene, result.poses, truths,
                                                         result.sequence.world_scene)
    poses = result.poses
    bar = tqdm(total=len(poses), desc="writing video", unit="frame", disable=not progress)
    with bar, h264_writer(path, view.shape, float(result.sequence.fps)) as send:
        for start in range(0, len(poses), _RENDER_CHUNK):
            models = renderer.render(poses[start:start + _RENDER_CHUNK])
            for offset, model in enumerate(models):
                i = start + offset
                caption = _caption(result, i, None if joints is None else float(joints[i]))
                send(view.draw(result.sequence.target(result.records[i].frame), model, caption))
                bar.update()
    return path


def _worst_frame(result: TrackingResult, renderer: Renderer) -> tuple[int | None, np.ndarray | None]:
    if not result.records:
        return None, None
    i = int(np.argmin(result.ious))
    view = ComparisonView(renderer.rig.names, (renderer.height, renderer.width), video_scale(renderer.width))
    truths = result.truths
    joints = None if truths is None else joint_errors_mm(result.scene, result.poses[i:i + 1], truths[i:i + 1],
                                                         result.sequence.world_scene)
    caption = _caption(result, i, None if joints is None else float(joints[0]))
    rec = result.records[i]
    return rec.frame, view.draw(result.sequence.target(rec.frame), renderer.render(rec.pose), caption)


def write_report(result: TrackingResult, renderer: Renderer, out: str | Path, video: bool = True,
                 plot: bool = True, progress: bool = False, no_video_reason: str = NO_VIDEO_FLAG) -> dict[str, Path]:
    """Write the run's files into ``out`` (created); returns what was written, by kind.

    Each file is written under a temporary name and renamed into place, and ``summary.json`` comes last:
    a folder without it holds an incomplete run. Check ``out`` before the work with
    :func:`silenv.output.files.prepare_run_folder`. ``plot=False`` leaves out the plots (the PNGs and the
    page's charts, and with them the page's copy of plotly.js), ``video=False`` the video; the page is
    written in any case and says what is missing (for the video: ``no_video_reason``).
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    written = {"metrics": out / "metrics.csv"}
    with atomic_path(written["metrics"]) as temp:
        write_metrics_csv(result, temp)
    moving, still = moving_dofs(result)
    if plot and result.records:
        written["errors"] = out / "error.png"
        with atomic_path(written["errors"]) as temp:
            plot_errors(result, temp)
        if moving:
            written["angles"] = out / "angles.png"
            with atomic_path(written["angles"]) as temp:
                plot_angles(result, temp, moving)
    if video and result.records:
        written["video"] = write_video(result, renderer, out / "video.mp4", progress)
    figures = RunFigures(moving, still, *_worst_frame(result, renderer), plots=plot)
    summary = result.summary()
    written["report"] = write_text_atomic(out / "report.html",
                                          report_page(result, summary, written, figures, no_video_reason))
    written["summary"] = write_text_atomic(out / "summary.json",
                                           to_json(summary) + "\n")
    return written
