"""``silenv report RUN [RUN ...] --out DIR``: one page that overlays several runs of the same sequence.

``DIR/report.html`` holds, one trace or column per run: the error, IoU and joint-error charts, each
moving DOF's true and tracked values, the headline figures and the mean error per DOF (the best of each
row marked), the runs' videos side by side under one frame slider, and the settings that differ between
the runs. The runs' videos are copied into ``DIR`` (``video-1.mp4``, ...), so the folder opens offline
and can be copied on its own; only the links to the runs' own pages point back to where the runs are.

Runs are comparable when they track the same frames of the same motion: the same scene and sequence, at
the same frame rate, speed and start, with the same frame numbers. Everything else (optimiser, budget,
cameras, noise, seed) may differ, and is what the page is for.
"""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Callable, Sequence
from html import escape
from pathlib import Path
from string import Template
from typing import Any
from urllib.parse import quote

import numpy as np

from silenv.core.exceptions import InputError, OutputError
from silenv.output.files import atomic_path, check_output_file, write_text_atomic
from silenv.output.interactive import (
    RUN_COLOURS,
    Dof,
    RunSeries,
    chart_divs,
    dof_charts,
    frame_bar,
    html_page,
    html_value,
    page_scripts,
    time_charts,
    written_at,
)

__all__ = ["compare_runs", "load_runs", "comparison_page", "overlay_page"]

# the settings (in summary.json's config) that, with the scene and sequence, make two runs' targets the same
_SEQUENCE_SETTINGS = ("fps", "speed", "start_s")
# the settings as they ran, beside the config as given
_RAN = ("backend", "preset", "cameras", "resolution", "threads", "hooks", "silenv_version")
# headline figures: summary key, label, format, which way is better (None: neither)
_HEADLINE: tuple[tuple[str, str, str, Callable[[float], float] | None], ...] = (
    ("mean_dof_error_deg", "mean DOF error (deg)", "{:.2f}", lambda v: -v),
    ("mean_moving_dof_error_deg", "mean error of the moving DOFs (deg)", "{:.2f}", lambda v: -v),
    ("mean_joint_error_mm", "mean 3D joint error (mm)", "{:.1f}", lambda v: -v),
    ("max_joint_error_mm", "largest 3D joint error (mm)", "{:.1f}", lambda v: -v),
    ("mean_iou", "mean IoU", "{:.3f}", lambda v: v),
    ("min_iou", "lowest IoU", "{:.3f}", lambda v: v),
    ("lost_frames", "lost frames", "{:.0f}", lambda v: -v),
    ("mean_pixel_error", "mean pixels differing", "{:.1f}", lambda v: -v),
    ("renders_per_frame", "render budget per frame", "{:.0f}", None),
    ("mean_renders_used", "renders used per frame", "{:.1f}", None),
    ("frames_per_second", "frames per second", "{:.1f}", lambda v: v),
)

_BODY = Template("""<h2>The runs</h2>
$runs
<h2>Settings that differ</h2>
$settings
<h2 id="player">Videos</h2>
$bar
$videos
<h2>Error over time</h2>
$charts
<h2>True and tracked DOFs</h2>
$dof_charts
<h2>Error per DOF</h2>
$per_dof""")


def load_runs(folders: Sequence[str | Path]) -> list[RunSeries]:
    """The runs in ``folders``, checked to be at least two finished runs of the same frames of one sequence;
    InputError otherwise."""
    if len(folders) < 2:
        raise InputError(f"give at least 2 run folders to compare (got {len(folders)})")
    seen: dict[Path, str | Path] = {}
    for folder in folders:
        key = Path(folder).resolve()
        if key in seen:
            raise InputError(f"the run folder {folder} is given twice; give each run once")
        seen[key] = folder
    runs = [RunSeries.read(f) for f in folders]
    first = runs[0]

    def described(run: RunSeries, what: Callable[[RunSeries], Any]) -> str:
        return f"{run.folder}: {what(run)}"

    checks: list[tuple[str, Callable[[RunSeries], Any]]] = [
        ("sequences", lambda r: f"{r.summary.get('scene')} / {r.summary.get('sequence')}"),
        *((f"sequences ({name} differs)", _config_getter(name)) for name in _SEQUENCE_SETTINGS),
        ("frame counts", lambda r: f"{len(r.frames)} frames"),
    ]
    for what, value in checks:
        other = next((r for r in runs[1:] if value(r) != value(first)), None)
        if other is not None:
            raise InputError(f"the runs are of different {what}: {described(first, value)}; "
                             f"{described(other, value)}; compare runs of the same frames of one sequence")
    if not first.frames:
        raise InputError(f"{first.folder} holds no tracked frame: nothing to compare")
    other = next((r for r in runs[1:] if r.frames != first.frames), None)
    if other is not None:
        raise InputError(f"the runs hold different frames: {first.folder} frames {first.frames[0]} to "
                         f"{first.frames[-1]}, {other.folder} frames {other.frames[0]} to {other.frames[-1]} (or "
                         "others between); compare runs of the same frames of one sequence")
    _check_same_motion(runs)
    return runs


DIFFERENT_MOTIONS = "the runs track different motions"  # how load_runs' refusal of such runs starts
_SAME_TRUTH = {"deg": 1e-3, "mm": 1e-3}  # true values further apart than this (metrics.csv's units) differ


def _check_same_motion(runs: Sequence[RunSeries]) -> None:
    """InputError where two runs with ground truth hold different true poses: the settings alike, the
    motion is still another (a random motion's seed draws it; a recording edited in between)."""
    known = [r for r in runs if r.has_truth]
    for other in known[1:]:
        for dof in known[0].dofs:
            a, b = known[0].true(dof), other.true(dof)
            if a is None or b is None:
                continue
            differ = np.flatnonzero(np.abs(a - b) > _SAME_TRUTH[dof.unit])
            if differ.size:
                i = int(differ[0])
                raise InputError(
                    f"{DIFFERENT_MOTIONS}: the true {dof.name} at frame {known[0].frames[i]} is "
                    f"{a[i]:.6g} {dof.unit} in {known[0].folder} and {b[i]:.6g} {dof.unit} in {other.folder} "
                    f"(seeds {_seed(known[0])} and {_seed(other)}; a random motion's seed draws the motion); "
                    "compare runs of the same frames of one sequence")


def _seed(run: RunSeries) -> Any:
    return (run.summary.get("config") or {}).get("seed")


def _config_getter(name: str) -> Callable[[RunSeries], Any]:
    return lambda run: f"{name} {(run.summary.get('config') or {}).get(name)}"


def _labels(runs: Sequence[RunSeries]) -> list[str]:
    """Each run's name on the page: its folder's name, with as many parent folders as make it unique."""
    parts = [r.folder.resolve().parts for r in runs]
    for depth in range(1, max(len(p) for p in parts) + 1):
        labels = ["/".join(p[-depth:]) for p in parts]
        if len(set(labels)) == len(labels):
            return labels
    return [str(r.folder) for r in runs]


def _video_fps(path: Path) -> float | None:
    """The frame rate an H.264 file says it has, or None when it cannot be read."""
    import imageio_ffmpeg

    try:
        reader = imageio_ffmpeg.read_frames(str(path))
        try:
            meta = next(reader)
        finally:
            reader.close()
        fps = float(meta["fps"])
    except (OSError, RuntimeError, StopIteration, KeyError, ValueError, TypeError):
        return None
    return fps if fps > 0 else None


def _readable_videos(runs: Sequence[RunSeries]) -> list[tuple[Path, float] | None]:
    """Per run, its ``video.mp4`` and the frame rate the file says it has, or None without a readable one."""
    out: list[tuple[Path, float] | None] = []
    for run in runs:
        source = run.folder / "video.mp4"
        fps = _video_fps(source) if source.is_file() else None
        out.append(None if fps is None else (source, fps))
    return out


def _copy_videos(runs: Sequence[RunSeries], out: Path) -> list[tuple[str, float] | None]:
    """Copy each run's video into ``out``; per run, ``(file name, frame rate)``, or None without one."""
    copies: list[tuple[str, float] | None] = []
    for k, video in enumerate(_readable_videos(runs), 1):
        if video is None:
            copies.append(None)
            continue
        source, fps = video
        name = f"video-{k}.mp4"
        try:
            with atomic_path(out / name) as temp:
                shutil.copyfile(source, temp)
        except OSError as exc:
            raise OutputError(f"cannot copy {source} into {out}: {exc.strerror or exc}") from None
        copies.append((name, fps))
    return copies


def _linked_videos(runs: Sequence[RunSeries], page_folder: Path) -> list[tuple[str, float] | None]:
    """Per run, the address of its own video relative to ``page_folder`` and its frame rate, or None
    without one: for pages written beside the runs, which need no copies."""
    return [None if video is None else
            (quote(Path(os.path.relpath(video[0].resolve(), page_folder.resolve())).as_posix()), video[1])
            for video in _readable_videos(runs)]


def _swatch(k: int) -> str:
    return f'<span class="swatch" style="background: {RUN_COLOURS[k % len(RUN_COLOURS)]}"></span>'


def _marked_row(label: str, values: Sequence[float | None], fmt: str,
                better: Callable[[float], float] | None) -> str:
    """A table row of one figure per run, the best (per ``better``; ties too) marked."""
    known = [v for v in values if v is not None and v == v]
    best = max((better(v) for v in known), default=None) if better is not None else None
    cells = []
    for v in values:
        if v is None or v != v:
            cells.append("<td>n/a</td>")
        elif best is not None and better is not None and better(v) == best and len(known) > 1:
            cells.append(f'<td class="best" title="best">{escape(fmt.format(v))} &#9733;</td>')
        else:
            cells.append(f"<td>{escape(fmt.format(v))}</td>")
    return f"<tr><td>{label}</td>{''.join(cells)}</tr>"


def _header(labels: Sequence[str], first: str) -> str:
    return f"<tr><th>{first}</th>" + "".join(f"<th>{_swatch(k)} {escape(n)}</th>" for k, n in enumerate(labels)) \
        + "</tr>"


def _runs_table(runs: Sequence[RunSeries], labels: Sequence[str], out: Path) -> str:
    links = []
    for run in runs:
        page = run.folder / "report.html"
        links.append(f'<a href="{escape(Path(os.path.relpath(page.resolve(), out.resolve())).as_posix())}">its page</a>'
                     if page.is_file() else "no page")
    rows = "".join(f"<tr><td>{_swatch(k)} {escape(labels[k])}</td><td><code>{escape(str(run.folder))}</code></td>"
                   f"<td>{escape(str(run.summary.get('optimizer')))}</td><td>{links[k]}</td></tr>"
                   for k, run in enumerate(runs))
    figures = "".join(_marked_row(f"{escape(text)} <code>{key}</code>", [_number(r.summary.get(key)) for r in runs],
                                  fmt, better)
                      for key, text, fmt, better in _HEADLINE if any(key in r.summary for r in runs))
    return (f"<table><tr><th>run</th><th>folder</th><th>optimiser</th><th>page</th></tr>{rows}</table>"
            "<p>Headline figures (summary.json; &#9733; marks the best of each row):</p>"
            f"<table>{_header(labels, 'figure')}{figures}</table>")


def _number(value: Any) -> float | None:
    return float(value) if isinstance(value, (int, float)) and not isinstance(value, bool) else None


def _settings_of(summary: dict[str, Any]) -> dict[str, Any]:
    """The run's settings as given (summary.json ``config``), and those that only show as it ran."""
    out = dict(summary.get("config") or {})
    out.update({f"{k} (as it ran)": summary[k] for k in _RAN if k in summary})
    return out


def _settings(runs: Sequence[RunSeries], labels: Sequence[str]) -> str:
    settings = [_settings_of(r.summary) for r in runs]
    keys = list(dict.fromkeys(k for s in settings for k in s))

    def shown(setting: dict[str, Any], key: str) -> str:
        return json.dumps(setting[key], sort_keys=True, default=str) if key in setting else "(absent)"

    def row(key: str, marked: bool) -> str:
        cls = ' class="differs"' if marked else ""
        cells = "".join(f'<td{cls}>{html_value(s[key]) if key in s else "(absent)"}</td>' for s in settings)
        return f"<tr><td><code>{escape(key)}</code></td>{cells}</tr>"

    differ = [k for k in keys if len({shown(s, k) for s in settings}) > 1]
    shared = [k for k in keys if k not in differ]
    table = (f"<table>{_header(labels, 'setting')}{''.join(row(k, True) for k in differ)}</table>" if differ
             else "<p>None: the runs were made with the same settings.</p>")
    return (table + f"<details><summary>The {len(shared)} settings the runs share</summary>"
            f"<table>{_header(labels, 'setting')}{''.join(row(k, False) for k in shared)}</table></details>")


def _videos(runs: Sequence[RunSeries], labels: Sequence[str], copies: Sequence[tuple[str, float] | None]) -> str:
    if all(c is None for c in copies):  # one banner, not one per run (a sweep's runs have none)
        example = escape(str(runs[0].folder / "summary.json"))
        return (f'<p class="banner warn">No video: none of these {len(runs)} runs has a readable video.mp4 (written '
                "with --no-video, or by a sweep); <code>silenv track --config RUN/summary.json --out DIR</code> "
                f"repeats a run with one, e.g. <code>silenv track --config {example} --out DIR</code>.</p>"
                "<p>The slider and a click on a chart move the black line on every chart.</p>")
    figures = []
    for k, (run, copy) in enumerate(zip(runs, copies, strict=True)):
        caption = f"<figcaption>{_swatch(k)} {escape(labels[k])}</figcaption>"
        if copy is None:
            figures.append(f'<figure><p class="banner warn">No video: {escape(str(run.folder))} has no readable '
                           "video.mp4 (written with --no-video, or by a sweep); <code>silenv track --config "
                           f"{escape(str(run.folder / 'summary.json'))} --out DIR</code> repeats the run with one."
                           f"</p>{caption}</figure>")
        else:
            name, fps = copy
            figures.append(f'<figure><video id="video-{k + 1}" data-fps="{fps:.10g}" muted loop playsinline '
                           f'preload="auto" src="{escape(name)}"></video>{caption}</figure>')
    return (f'<div class="videos">{"".join(figures)}</div><p>The slider, a click on a chart or the play button '
            "moves all videos together; the black line on every chart is their frame.</p>")


def _per_dof(runs: Sequence[RunSeries], labels: Sequence[str], dofs: Sequence[Dof]) -> str:
    if not any(r.has_truth for r in runs):
        return "<p>No ground truth: these runs' true poses are unknown, so no DOF error can be measured.</p>"
    rows = "".join(_marked_row(f"<code>{escape(d.name)}</code> ({d.unit})", [r.mean_error(d) for r in runs],
                               "{:.2f}", lambda v: -v) for d in dofs)
    return ("<p>Mean absolute error of each DOF that moves, over the frames (&#9733;: the lowest of the row):</p>"
            f"<table>{_header(labels, 'DOF')}{rows}</table>")


def _moving(runs: Sequence[RunSeries]) -> list[Dof]:
    """The DOFs that move in any run, in the first run's order."""
    moving = {d for r in runs for d in r.moving()}
    order = list(dict.fromkeys(d for r in runs for d in r.dofs))
    return [d for d in order if d in moving]


def comparison_page(runs: Sequence[RunSeries], labels: Sequence[str], copies: Sequence[tuple[str, float] | None],
                    out: Path, plotly_src: str | None = None, by: str = "silenv report") -> str:
    """The HTML of the comparison of ``runs`` (named ``labels``; their videos' addresses relative to ``out``
    and frame rates ``copies``) in the folder ``out``; ``plotly_src`` as in :func:`page_scripts`; ``by``: the
    command the footer says wrote it."""
    first = runs[0].summary
    labelled = list(zip(labels, runs, strict=True))
    moving = _moving(runs)
    over_time, per_dof = time_charts(labelled), dof_charts(labelled, moving)
    fps = next((c[1] for c in copies if c is not None), None) or _number((first.get("config") or {}).get("fps"))
    title = f"silenv comparison: {first.get('scene')} / {first.get('sequence')}, {len(runs)} runs"
    body = _BODY.substitute(
        runs=_runs_table(runs, labels, out), settings=_settings(runs, labels),
        bar=frame_bar(len(runs[0].frames), play_button=any(c is not None for c in copies)),
        videos=_videos(runs, labels, copies), charts=chart_divs(over_time),
        dof_charts=("<p>Grey: the true value; one colour per run, as in the tables above.</p>"
                    + chart_divs(per_dof, small=True)) if per_dof else "<p>No DOF moves in these runs.</p>",
        per_dof=_per_dof(runs, labels, moving))
    footer = (f"Written by <code>{escape(by)}</code> on {written_at()} from {len(runs)} run folders. Drag on a "
              "chart to zoom, double-click to zoom out, click to see that frame.")
    return html_page(title, escape(f"{len(runs[0].frames)} frames; one colour per run on every chart and table"),
                     body, footer, page_scripts(runs[0].frames, fps, [*over_time, *per_dof], plotly_src))


def compare_runs(folders: Sequence[str | Path], out: str | Path) -> Path:
    """Write ``out/report.html`` overlaying the runs in ``folders`` (and copy their videos beside it);
    returns the page's path.

    Refuses (InputError) fewer than 2 runs, a folder that is not a finished run, and runs of different
    sequences or frames; refuses (OutputError) an ``out`` that cannot be written or that holds a run,
    whose own report.html the comparison would replace. Nothing is written before every check has passed.
    """
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise OutputError(f"--out {out} is a file; give a folder for the comparison's report.html and videos")
    page = check_output_file(out / "report.html", "--out")
    if (out / "summary.json").exists():
        raise OutputError(f"--out {out} holds a run (summary.json): the comparison would replace its report.html; "
                          "give another folder")
    runs = load_runs(folders)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"--out {out}: cannot create this folder ({exc.strerror or exc})") from None
    copies = _copy_videos(runs, out)
    return write_text_atomic(page, comparison_page(runs, _labels(runs), copies, out))


def overlay_page(folders: Sequence[str | Path], page: Path, plotly_src: str | None = None,
                 by: str = "silenv report") -> Path:
    """Write the comparison of the runs in ``folders`` as the file ``page``, linking the runs' own videos
    where they are instead of copying them (for pages kept beside the runs, such as a sweep's overlays);
    ``plotly_src``: the address of plotly.js relative to ``page`` (:func:`write_plotly_js`), inlined when
    None; ``by`` as in :func:`comparison_page`. Refuses (InputError) what :func:`load_runs` refuses;
    returns ``page``."""
    runs = load_runs(folders)
    return write_text_atomic(page, comparison_page(runs, _labels(runs), _linked_videos(runs, page.parent),
                                                   page.parent, plotly_src, by))
