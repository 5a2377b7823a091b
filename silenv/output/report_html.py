"""``report.html``: one page that shows a run to a person, in any browser, with no network.

Everything but the video is inside the file: the styles, plotly.js and the chart data
(:mod:`silenv.output.interactive`), and the worst frame as an embedded PNG (``data:`` URI). The charts
(pixel error, IoU overall and per camera, joint error, each moving DOF's true and tracked value) zoom
and hover; a frame slider, a click on a chart or a worst-frame link seeks the video, and the video's
frame shows as a cursor on every chart. The video and the data files are linked by their names in the
run folder, so the page is read where the run was written (or the folder copied whole). Runs written
without plots (sweeps) carry no plotly.js, which keeps their pages small.
"""

from __future__ import annotations

import base64
import re
from dataclasses import dataclass
from html import escape
from pathlib import Path
from string import Template
from typing import Any

import cv2
import numpy as np

from silenv.output import glossary
from silenv.output.interactive import (
    Dof,
    RunSeries,
    chart_divs,
    dof_charts,
    frame_bar,
    html_page,
    html_value,
    page_scripts,
    time_charts,
    worst_frames,
    written_at,
)
from silenv.output.visualize import LEGEND
from silenv.tracking.tracker import TrackingResult

__all__ = ["report_page", "png_uri", "RunFigures", "NO_VIDEO_FLAG"]

# why a run has no video, when nobody said otherwise: ``silenv track --no-video``
NO_VIDEO_FLAG = "it was turned off (--no-video); run again without it to get one"


@dataclass
class RunFigures:
    """What the report page shows besides the files: which DOFs move, a picture of the worst frame, and
    whether the page draws charts (``plots``: off for runs written without plots)."""

    moving: list[int]
    still: list[int]
    worst_frame: int | None
    worst_picture: np.ndarray | None
    plots: bool = True

# headline figures, in the order shown: summary key, label, format
_HEADLINE = (
    ("mean_dof_error_deg", "mean DOF error", "{:.2f} deg"),
    ("median_dof_error_deg", "median DOF error", "{:.2f} deg"),
    ("max_dof_error_deg", "largest DOF error", "{:.1f} deg"),
    ("mean_translation_error_mm", "mean translation error", "{:.1f} mm"),
    ("mean_joint_error_mm", "mean 3D joint error", "{:.1f} mm"),
    ("max_joint_error_mm", "largest 3D joint error", "{:.1f} mm"),
    ("mean_iou", "mean IoU", "{:.3f}"),
    ("min_iou", "lowest IoU", "{:.3f}"),
    ("lost_frames", "lost frames", "{}"),
    ("mean_pixel_error", "mean pixels differing", "{:.1f}"),
    ("mean_renders_used", "renders used per frame", "{:.1f}"),
    ("frames_per_second", "frames per second", "{:.1f}"),
    ("skipped_frames", "skipped frames", "{}"),
    ("frames_with_empty_target", "frames with an empty camera", "{}"),
)

_BODY = Template("""$status
<h2>Summary</h2>
<div class="cards">$cards</div>
<h2 id="player">Frame by frame</h2>
$player
<h2>Error over time</h2>
$errors
<h2>True and tracked DOFs</h2>
$angles
<h2>The worst frame</h2>
$worst
<h2>Error per DOF</h2>
$per_dof
<h2>Settings</h2>
$settings
<h2>Files</h2>
$files
<h2>Glossary</h2>
$glossary""")


def png_uri(data: bytes) -> str:
    """PNG bytes as a data: URI, for pages that must open offline."""
    return "data:image/png;base64," + base64.b64encode(data).decode("ascii")


def _picture_uri(rgb: np.ndarray) -> str:
    ok, data = cv2.imencode(".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    if not ok:
        raise RuntimeError("OpenCV could not encode a PNG")
    return png_uri(data.tobytes())


def _figure(src: str, alt: str, caption: str) -> str:
    return f'<figure><img src="{src}" alt="{escape(alt)}"><figcaption>{caption}</figcaption></figure>'


def _missing(what: str, why: str) -> str:
    """A banner saying what is missing and why; `backquoted` text in ``why`` shows as code."""
    why = re.sub(r"`([^`]+)`", r"<code>\1</code>", escape(why))
    return f'<p class="banner warn">No {escape(what)}: {why}</p>'


def _headline(summary: dict[str, Any]) -> list[tuple[str, str, str]]:
    """:data:`_HEADLINE`, with each camera's mean IoU after the overall one."""
    cameras = [(f"mean_iou_{c}", f"mean IoU, camera {c}", "{:.3f}") for c in summary.get("cameras") or []]
    out: list[tuple[str, str, str]] = []
    for entry in _HEADLINE:
        out += [entry, *cameras] if entry[0] == "mean_iou" else [entry]
    return out


def _cards(summary: dict[str, Any]) -> str:
    cards = []
    for key, label, fmt in _headline(summary):
        if key not in summary:
            continue
        value = summary[key]
        shown = fmt.format(value) if isinstance(value, (int, float)) and value == value else "n/a"
        if key == "lost_frames":
            shown += f" of {summary['frames']}"
        elif key == "mean_renders_used":
            shown += f" of {summary.get('renders_per_frame')}"
        entry = glossary.describe("summary.json", key)
        tip = escape(entry.meaning) if entry else ""
        cards.append(f'<div class="card" title="{tip}"><div class="v">{escape(shown)}</div>'
                     f'<div class="k">{escape(label)} <code>{escape(key)}</code></div></div>')
    return "".join(cards)


def _subtitle(summary: dict[str, Any]) -> str:
    cams = summary.get("cameras") or []
    res = summary.get("resolution") or ["?", "?"]
    preset = summary.get("preset")
    optimizer = f"{summary.get('optimizer')}" + (f" ({preset} preset)" if preset else " (custom options)")
    clock = (f"frames advance at {summary['realtime_hz']:g} Hz on the wall clock" if summary.get("realtime_hz")
             else f"{summary.get('renders_per_frame')} renders per frame")
    return escape(f"{summary.get('scene')} / {summary.get('sequence')} · {len(cams)} camera(s) "
                  f"({', '.join(cams)}) at {res[0]}x{res[1]} · {optimizer} · {clock} · backend "
                  f"{summary.get('backend')} · error {summary.get('error')}")


def _status(summary: dict[str, Any]) -> str:
    if summary.get("interrupted"):
        return (f'<p class="banner warn">Interrupted: {summary["frames"]} of {summary["frames_in_sequence"]} '
                "frames were tracked before the run was stopped; the figures below cover those.</p>")
    return f'<p class="banner ok">Complete: {summary["frames"]} frames tracked.</p>'


def _angles(result: TrackingResult, figures: RunFigures, charts: str) -> str:
    """The DOF charts (``charts``, empty when there are none) or why there are none, then the still DOFs."""
    names = result.scene.pose_space.names
    space = result.scene.pose_space
    if charts:
        truth = "grey: true value, red: tracked" if result.truths is not None else "tracked value (no ground truth)"
        block = (f"<p>{len(figures.moving)} DOFs that move ({truth}); a static copy: "
                 f'<a href="angles.png">angles.png</a>.</p>{charts}')
    elif not figures.moving:
        block = _missing("DOF plot", "no DOF moves in this run")
    else:
        block = _missing("DOF plot", "plots were turned off" if result.records else "no frame was tracked")
    if figures.still and result.records:
        first = result.poses[0]
        values = [f"<code>{escape(names[i])}</code> "
                  f"({np.degrees(first[i]) if space.is_rotation[i] else 1000 * first[i]:.1f} "
                  f"{'deg' if space.is_rotation[i] else 'mm'})" for i in figures.still]
        block += (f"<p>Still (not drawn; true and tracked values stay within 0.5 deg or 1 mm): "
                  f"{', '.join(values)}.</p>")
    return block


def _video(written: dict[str, Path], fps: float, no_video_reason: str) -> str:
    if "video" not in written:
        return _missing("video", no_video_reason)
    legend = " ".join(f'<span class="swatch" style="background: rgb{colour}"></span> {escape(label)}'
                      for label, colour in LEGEND)
    name = escape(written["video"].name)
    return (f'<figure><video id="video" data-fps="{fps:.10g}" controls muted loop playsinline preload="auto" '
            f'src="{name}">Your browser cannot play this video: <a href="{name}">download it</a>.</video>'
            f"<figcaption>Per camera: the input silhouette, the model's, and their overlay ({legend}); "
            f"frame number, pixels that differ and IoU on top. H.264, <a href=\"{name}\">{name}</a>. "
            "The slider above, a click on a chart or a worst-frame link seeks it; its frame is the black "
            "line on every chart.</figcaption></figure>")


def _worst_list(series: RunSeries, fps: float) -> str:
    """The frames of lowest IoU, each a link that seeks the video (and the charts' cursor) to it."""
    items = []
    for i in worst_frames(series):
        cameras = ", ".join(f"{escape(c)} {series.columns[f'iou_{c}'][i]:.3f}" for c in series.cameras)
        joints = f", joints {series.columns['joint_error_mm'][i]:.1f} mm" if series.has_truth else ""
        items.append(f'<li><a href="#player" data-index="{i}">frame {series.frames[i]}</a> ({i / fps:.2f} s): '
                     f"IoU {series.columns['iou'][i]:.3f}{f' ({cameras})' if cameras else ''}, "
                     f"{series.columns['pixel_error'][i]:.0f} px differ{joints}</li>")
    return ('<p>The worst frames, lowest IoU first (the first is pictured under "The worst frame"):</p>'
            f'<ol class="worst" id="worst-frames">{"".join(items)}</ol>')


def _player(written: dict[str, Path], series: RunSeries | None, fps: float, no_video_reason: str) -> str:
    if series is None or not series.frames:
        return _missing("video", "no frame was tracked")
    return frame_bar(len(series.frames)) + _video(written, fps, no_video_reason) + _worst_list(series, fps)


def _per_dof(result: TrackingResult) -> str:
    truths = result.truths
    if truths is None or not result.records:
        return "<p>No ground truth: this input's true pose is unknown.</p>"
    space = result.scene.pose_space
    err = np.abs(space.difference(result.poses, truths))
    scale = np.where(space.is_rotation, 180.0 / np.pi, 1000.0)
    err = err * scale
    order = np.argsort(-err.mean(axis=0), kind="stable")
    rows = "".join(f"<tr><td><code>{escape(space.names[i])}</code></td><td>{err[:, i].mean():.2f}</td>"
                   f"<td>{err[:, i].max():.2f}</td><td>{'deg' if space.is_rotation[i] else 'mm'}</td></tr>"
                   for i in order)
    return ("<details open><summary>Mean and largest absolute error of each DOF, largest first</summary>"
            f"<table><tr><th>DOF</th><th>mean</th><th>largest</th><th>unit</th></tr>{rows}</table></details>")


def _settings(summary: dict[str, Any]) -> str:
    config = summary.get("config") or {}
    rows = "".join(f"<tr><td><code>{escape(k)}</code></td><td>{html_value(v)}</td><td>"
                   f"{escape(e.meaning) if (e := glossary.describe('summary.json', 'config.' + k)) else ''}</td></tr>"
                   for k, v in config.items())
    ran = ("backend", "preset", "optimizer_options", "cameras", "resolution", "hooks", "seed")
    ran_rows = "".join(f"<tr><td><code>{k}</code></td><td>{html_value(summary.get(k))}</td></tr>"
                       for k in ran if k in summary)
    given = (f"<table><tr><th>setting</th><th>value</th><th>meaning</th></tr>{rows}</table>" if config
             else "<p>This run was not made from a RunConfig.</p>")
    return (f"<p>As given (<code>summary.json</code> <code>config</code>):</p>{given}"
            f"<p>As it ran:</p><table><tr><th>key</th><th>value</th></tr>{ran_rows}</table>")


def _files(written: dict[str, Path]) -> str:
    what = {"metrics": "one row per frame", "summary": "the summary figures and settings",
            "video": "the side-by-side video (H.264)", "errors": "the error plot", "angles": "the DOF plot"}
    items = [f'<li><a href="{escape(p.name)}">{escape(p.name)}</a>: {what[k]}</li>'
             for k, p in sorted(written.items()) if k in what]
    if "summary" not in written:
        items.append('<li><a href="summary.json">summary.json</a>: the summary figures and settings</li>')
    return "<ul>" + "".join(items) + "</ul>"


def _glossary() -> str:
    def table(entries: tuple[glossary.Entry, ...], what: str) -> str:
        rows = "".join(f"<tr><td><code>{escape(e.name)}</code></td><td>{escape(e.unit)}</td>"
                       f"<td>{escape(e.meaning)}</td><td>{escape(e.when)}</td></tr>" for e in entries)
        return f"<table><tr><th>{what}</th><th>unit</th><th>meaning</th><th>present</th></tr>{rows}</table>"

    return (f"<details><summary>metrics.csv columns</summary>{table(glossary.METRICS_COLUMNS, 'column')}</details>"
            f"<details><summary>summary.json keys</summary>{table(glossary.SUMMARY_KEYS, 'key')}</details>")


def report_page(result: TrackingResult, summary: dict[str, Any], written: dict[str, Path],
                figures: RunFigures, no_video_reason: str = NO_VIDEO_FLAG) -> str:
    """The page's HTML for a run whose files ``written`` (by kind) are already in the run folder, its
    ``metrics.csv`` among them (the charts are drawn from it). ``no_video_reason`` is shown when
    ``written`` holds no video."""
    title = f"silenv run: {summary.get('scene')} / {summary.get('sequence')}, {summary.get('optimizer')}"
    series = RunSeries.from_files(written["metrics"], summary) if result.records else None
    fps = float(result.sequence.fps)
    if series is not None and figures.plots:
        names = result.scene.pose_space.names
        units = ["deg" if r else "mm" for r in result.scene.pose_space.is_rotation]
        over_time = time_charts([("run", series)])
        per_dof = dof_charts([("run", series)], [Dof(names[i], units[i]) for i in figures.moving])
    else:
        over_time, per_dof = [], []
    if over_time:
        static = ", ".join(f'<a href="{n}">{n}</a>' for n in ("error.png",) if "errors" in written)
        errors = (chart_divs(over_time) + "<p>Drag to zoom, double-click to zoom out, click to see that frame. "
                  f"{f'A static copy: {static}.' if static else ''}</p>"
                  "<noscript><p>The charts need JavaScript; error.png and angles.png are static copies.</p></noscript>")
    else:
        errors = _missing("error plot", "plots were turned off" if result.records else "no frame was tracked")
    if figures.worst_picture is not None:
        worst = _figure(_picture_uri(figures.worst_picture), "the frame with the lowest IoU",
                        f"Frame {figures.worst_frame}, the one with the lowest IoU: input, model and overlay per "
                        "camera.")
    else:
        worst = _missing("frame", "no frame was tracked")
    body = _BODY.substitute(
        status=_status(summary), cards=_cards(summary), player=_player(written, series, fps, no_video_reason),
        errors=errors, angles=_angles(result, figures, chart_divs(per_dof, small=True) if per_dof else ""),
        worst=worst, per_dof=_per_dof(result), settings=_settings(summary), files=_files(written),
        glossary=_glossary())
    footer = (f"Written by silenv {escape(str(summary.get('silenv_version')))} on {written_at()}. Repeat this run: "
              "<code>silenv track --config summary.json --out OTHER_FOLDER</code> (in this folder).")
    return html_page(title, _subtitle(summary), body, footer,
                     page_scripts(series.frames if series else [], fps, [*over_time, *per_dof]))
