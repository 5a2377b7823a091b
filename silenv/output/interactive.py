"""The interactive parts of silenv's pages: per-frame series read from run folders, plotly charts, a frame
slider tied to the videos.

Both the run page (:mod:`silenv.output.report_html`) and the comparison page
(:mod:`silenv.output.compare_runs`) are built from what a run folder holds (``metrics.csv`` and
``summary.json``, read by :class:`RunSeries`), so the two pages show the same numbers.

The page stays one file that opens offline: plotly.js (from the ``plotly`` package,
:func:`plotly.offline.get_plotlyjs`) is inlined once (pages written together, a sweep's overlays, share
one copy beside them instead), the chart data is a JSON ``<script>`` block, and
:data:`PLAYER_JS` ties them together. A frame's place in a video is its index in the run's records over
the video's frame rate (``write_video`` writes one picture per record at the sequence's rate), seeked to
the middle of the frame's display interval so that rounding never lands on the previous picture. Only
the first video (the leader) drives the cursor; the others follow it.
"""

from __future__ import annotations

import csv
import datetime
import functools
import json
from collections.abc import Sequence
from dataclasses import dataclass
from html import escape
from pathlib import Path
from string import Template
from typing import Any

import numpy as np

from silenv.core.exceptions import InputError
from silenv.output.files import to_json, write_text_atomic
from silenv.tracking.metrics import LOSS_IOU, STILL_RANGE

__all__ = ["RunSeries", "Dof", "time_charts", "dof_charts", "worst_frames", "chart_divs", "page_scripts",
           "frame_bar", "html_value", "html_page", "written_at", "write_plotly_js", "RUN_COLOURS", "PAGE_STYLE",
           "PLAYER_JS", "PLOTLY_FILE"]

RUN_COLOURS = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#e377c2", "#17becf",
               "#bcbd22", "#7f7f7f")
_TRUE_COLOUR = "#555555"
_TRACKED_COLOUR = "#d62728"
_CAMERA_DASHES = ("dot", "dash", "dashdot", "longdash", "longdashdot")
_CAMERA_COLOURS = tuple(c for c in RUN_COLOURS if c != _TRACKED_COLOUR)  # one run: cameras unlike its red
_REQUIRED = ("frame", "pixel_error", "iou")

PAGE_STYLE = """
body { font-family: system-ui, -apple-system, "Segoe UI", Roboto, sans-serif; margin: 0; color: #1d2330;
       background: #f4f5f7; line-height: 1.45; }
main { max-width: 1180px; margin: 0 auto; padding: 1.2em 1.5em 3em; }
h1 { font-size: 1.5em; margin: 0.2em 0; } h2 { font-size: 1.15em; margin: 1.6em 0 0.5em; }
.sub { color: #535b6b; margin: 0 0 1em; }
.banner { padding: 0.6em 0.9em; border-radius: 6px; margin: 0.8em 0; }
.ok { background: #e3f3e6; } .warn { background: #fdecc8; }
.cards { display: grid; grid-template-columns: repeat(auto-fill, minmax(150px, 1fr)); gap: 0.6em; }
.card { background: #fff; border-radius: 6px; padding: 0.55em 0.8em; box-shadow: 0 1px 2px #0002; }
.card .v { font-size: 1.25em; font-weight: 600; } .card .k { font-size: 0.8em; color: #535b6b; }
figure { background: #fff; margin: 0 0 1em; padding: 0.7em; border-radius: 6px; box-shadow: 0 1px 2px #0002; }
figure img, figure video { max-width: 100%; height: auto; display: block; margin: 0 auto; }
figcaption { font-size: 0.85em; color: #535b6b; margin-top: 0.4em; }
table { border-collapse: collapse; background: #fff; font-size: 0.85em; width: 100%; }
td, th { border-bottom: 1px solid #e2e4e8; padding: 0.3em 0.6em; text-align: left; vertical-align: top; }
th { background: #eceef2; } code { font-size: 0.95em; }
td.best { font-weight: 700; background: #e3f3e6; } td.differs { background: #fdecc8; }
.swatch { display: inline-block; width: 0.9em; height: 0.9em; border: 1px solid #888; vertical-align: -0.1em; }
details { margin: 0.5em 0; } summary { cursor: pointer; font-weight: 600; }
footer { color: #535b6b; font-size: 0.8em; margin-top: 2em; }
.frame-bar { position: sticky; top: 0; z-index: 10; display: flex; gap: 0.8em; align-items: center;
             background: #f4f5f7; padding: 0.45em 0; }
.frame-bar input[type=range] { flex: 1; } .frame-bar output { min-width: 11em; font-variant-numeric: tabular-nums; }
.chart { background: #fff; border-radius: 6px; box-shadow: 0 1px 2px #0002; margin: 0 0 0.8em; }
.charts-small { display: grid; grid-template-columns: repeat(auto-fill, minmax(270px, 1fr)); gap: 0.6em; }
.charts-small .chart { margin: 0; }
.videos { display: grid; grid-template-columns: repeat(auto-fit, minmax(320px, 1fr)); gap: 0.8em; }
ol.worst li { margin: 0.15em 0; }
"""

# Reads the #chart-data block, draws its charts with plotly (when the page has them), and keeps one
# frame index in step across the slider, the videos, the plots' cursors and the worst-frame links.
PLAYER_JS = """
(() => {
  const data = JSON.parse(document.getElementById("chart-data").textContent);
  const frames = data.frames, last = frames.length - 1;
  if (last < 0) return;
  const slider = document.getElementById("frame-slider");
  const label = document.getElementById("frame-label");
  const videos = Array.from(document.querySelectorAll("video[data-fps]"));
  const leader = videos[0];
  const plots = [];
  const clamp = (i) => Math.max(0, Math.min(last, i));
  const nearest = (x) => {
    let best = 0;
    for (let i = 1; i <= last; i++) if (Math.abs(frames[i] - x) < Math.abs(frames[best] - x)) best = i;
    return best;
  };
  let shown = -1;
  const show = (index) => {
    if (index === shown) return;
    shown = index;
    const x = frames[index];
    for (const div of plots) Plotly.relayout(div, {"shapes[0].x0": x, "shapes[0].x1": x});
    if (slider) slider.value = String(index);
    if (label) label.textContent = "frame " + x + (data.fps ? " \\u00b7 " + (index / data.fps).toFixed(2) + " s" : "");
  };
  const seek = (index) => {
    index = clamp(index);
    for (const v of videos) v.currentTime = (index + 0.5) / Number(v.dataset.fps);
    show(index);
  };
  const indexAt = (v) => clamp(Math.floor(v.currentTime * Number(v.dataset.fps)));
  if (window.Plotly) {
    for (const chart of data.charts) {
      const div = document.getElementById(chart.id);
      if (!div) continue;
      Plotly.newPlot(div, chart.traces, chart.layout,
                     Object.assign({responsive: true, displaylogo: false}, chart.config || {}));
      div.on("plotly_click", (event) => { if (event.points.length) seek(nearest(event.points[0].x)); });
      plots.push(div);
    }
  }
  if (slider) slider.addEventListener("input", () => seek(Number(slider.value)));
  for (const link of document.querySelectorAll("a[data-index]")) {
    link.addEventListener("click", () => seek(Number(link.dataset.index)));
  }
  if (leader) {
    const follow = () => {
      show(indexAt(leader));
      for (const v of videos.slice(1)) {
        const drift = Math.abs(v.currentTime - leader.currentTime);
        if (drift > 1 / Number(v.dataset.fps)) v.currentTime = leader.currentTime;
      }
    };
    leader.addEventListener("timeupdate", follow);
    leader.addEventListener("seeked", follow);
    leader.addEventListener("play", () => { for (const v of videos.slice(1)) v.play(); });
    leader.addEventListener("pause", () => { for (const v of videos.slice(1)) v.pause(); });
    const play = document.getElementById("play-all");
    if (play) play.addEventListener("click", () => { if (leader.paused) leader.play(); else leader.pause(); });
  }
  show(0);
})();
"""


@dataclass(frozen=True)
class Dof:
    """A DOF as metrics.csv names its columns: ``pose_<unit>_<name>``, ``true_<unit>_<name>``, ``err_...``."""

    name: str
    unit: str  # deg or mm


@dataclass(frozen=True)
class RunSeries:
    """One run's per-frame figures, as its ``metrics.csv`` holds them, and its ``summary.json``.

    Values are those of the CSV (six significant figures), not the tracker's full precision.
    """

    folder: Path
    summary: dict[str, Any]
    columns: dict[str, np.ndarray]

    @classmethod
    def read(cls, folder: str | Path) -> RunSeries:
        """The run in ``folder``; InputError when it is not a finished run folder written by silenv."""
        folder = Path(folder)
        if not folder.is_dir():
            raise InputError(f"{folder} is not a folder; give run folders written by silenv track")
        for name in ("summary.json", "metrics.csv"):
            if not (folder / name).is_file():
                raise InputError(f"{folder} has no {name}: not a finished run folder (silenv track writes "
                                 "summary.json last)")
        try:
            summary = json.loads((folder / "summary.json").read_text())
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise InputError(f"{folder / 'summary.json'} is not JSON ({exc}); was it edited?") from None
        except OSError as exc:
            raise InputError(f"cannot read {folder / 'summary.json'}: {exc.strerror or exc}") from None
        if not isinstance(summary, dict):
            raise InputError(f"{folder / 'summary.json'} does not hold a JSON object; was it edited?")
        return cls.from_files(folder / "metrics.csv", summary)

    @classmethod
    def from_files(cls, metrics: Path, summary: dict[str, Any]) -> RunSeries:
        """The run whose ``metrics.csv`` is at ``metrics`` and whose summary is ``summary``."""
        try:
            with metrics.open(newline="") as fh:
                rows = list(csv.reader(fh))
        except (OSError, UnicodeDecodeError) as exc:
            raise InputError(f"cannot read {metrics}: {getattr(exc, 'strerror', None) or exc}") from None
        header, body = (rows[0], rows[1:]) if rows else ([], [])
        missing = [c for c in _REQUIRED if c not in header]
        if missing:
            raise InputError(f"{metrics} lacks the column(s) {', '.join(missing)}: not a metrics.csv written by "
                             "silenv track")
        try:
            values = np.array(body, dtype=np.float64).reshape(len(body), len(header))
        except ValueError:
            raise InputError(f"{metrics} holds a row that is not all numbers, or rows of different lengths; "
                             "was it edited?") from None
        return cls(metrics.parent, summary, {name: values[:, i] for i, name in enumerate(header)})

    @property
    def frames(self) -> list[int]:
        return [int(f) for f in self.columns["frame"]]

    @property
    def cameras(self) -> list[str]:
        """The cameras whose IoU per frame metrics.csv holds (``iou_<camera>``), in summary.json's order."""
        return [c for c in self.summary.get("cameras") or [] if f"iou_{c}" in self.columns]

    @property
    def dofs(self) -> list[Dof]:
        found = []
        for column in self.columns:
            for unit in STILL_RANGE:
                if column.startswith(f"pose_{unit}_"):
                    found.append(Dof(column[len(f"pose_{unit}_"):], unit))
        return found

    @property
    def has_truth(self) -> bool:
        return "joint_error_mm" in self.columns

    def tracked(self, dof: Dof) -> np.ndarray:
        return self.columns[f"pose_{dof.unit}_{dof.name}"]

    def true(self, dof: Dof) -> np.ndarray | None:
        return self.columns.get(f"true_{dof.unit}_{dof.name}")

    def mean_error(self, dof: Dof) -> float | None:
        """Mean absolute error of ``dof`` over the frames (deg or mm); None without ground truth."""
        err = self.columns.get(f"err_{dof.unit}_{dof.name}")
        return None if err is None or not len(err) else float(err.mean())

    def moving(self) -> list[Dof]:
        """The DOFs whose true or tracked value spans more than :data:`~silenv.tracking.metrics.STILL_RANGE`."""
        def spans(values: np.ndarray | None, unit: str) -> bool:
            return values is not None and len(values) > 0 and float(np.ptp(values)) > STILL_RANGE[unit]

        return [d for d in self.dofs if spans(self.tracked(d), d.unit) or spans(self.true(d), d.unit)]


def html_value(value: Any) -> str:
    """A setting's value for a table cell: lists and objects as JSON, None as null."""
    if isinstance(value, (dict, list)):
        return f"<code>{escape(json.dumps(value))}</code>"
    return escape("null" if value is None else str(value))


def _layout(title: str, y_title: str, frames: list[int], height: int, y_range: list[float] | None = None,
            shapes: Sequence[dict[str, Any]] = ()) -> dict[str, Any]:
    cursor = {"type": "line", "xref": "x", "yref": "paper", "x0": frames[0] if frames else 0,
              "x1": frames[0] if frames else 0, "y0": 0, "y1": 1, "line": {"color": "#111", "width": 1.5}}
    yaxis: dict[str, Any] = {"title": {"text": y_title}, "zeroline": False}
    if y_range is not None:
        yaxis["range"] = y_range
    return {"title": {"text": title, "font": {"size": 13}, "x": 0.01}, "height": height,
            "margin": {"l": 56, "r": 12, "t": 34, "b": 36}, "hovermode": "x unified",
            "xaxis": {"title": {"text": "frame"}, "zeroline": False}, "yaxis": yaxis, "legend": {"font": {"size": 11}},
            "shapes": [cursor, *shapes], "paper_bgcolor": "#fff", "plot_bgcolor": "#fff"}


def _line(x: list[int], y: np.ndarray, name: str, colour: str, dash: str = "solid", width: float = 1.6,
          group: str | None = None, visible: bool | str = True) -> dict[str, Any]:
    trace: dict[str, Any] = {"type": "scatter", "mode": "lines", "x": x, "y": y, "name": name,
                             "line": {"color": colour, "dash": dash, "width": width}, "visible": visible}
    if group is not None:
        trace["legendgroup"] = group
    return trace


def _colour(k: int, runs: int) -> str:
    return _TRACKED_COLOUR if runs == 1 else RUN_COLOURS[k % len(RUN_COLOURS)]


def time_charts(runs: Sequence[tuple[str, RunSeries]]) -> list[dict[str, Any]]:
    """Charts over time, one trace per run: pixels differing, IoU (overall and, dotted, per camera) and, for
    the runs with ground truth, the 3D joint error. Each is ``{"id", "traces", "layout"}`` (and optionally
    ``"config"``) for plotly; ``layout.shapes[0]`` is the frame cursor that :data:`PLAYER_JS` moves.

    With one run the per-camera IoU lines are drawn; with several they start hidden (click the legend).
    """
    frames = runs[0][1].frames
    single = len(runs) == 1
    loss = float(runs[0][1].summary.get("loss_iou") or LOSS_IOU)
    error = [_line(frames, s.columns["pixel_error"], "pixels differing" if single else label, _colour(k, len(runs)))
             for k, (label, s) in enumerate(runs)]
    iou = []
    for k, (label, series) in enumerate(runs):
        colour = _colour(k, len(runs))
        iou.append(_line(frames, series.columns["iou"], "IoU, all cameras" if single else label, colour,
                         group=label))
        for c, camera in enumerate(series.cameras):
            iou.append(_line(frames, series.columns[f"iou_{camera}"],
                             f"IoU {camera}" if single else f"{label} \u00b7 {camera}",
                             _CAMERA_COLOURS[c % len(_CAMERA_COLOURS)] if single else colour,
                             dash=_CAMERA_DASHES[c % len(_CAMERA_DASHES)], width=1.1, group=label,
                             visible=True if single else "legendonly"))
    threshold = {"type": "line", "xref": "paper", "x0": 0, "x1": 1, "yref": "y", "y0": loss, "y1": loss,
                 "line": {"color": "#888", "dash": "dash", "width": 1}}
    charts = [
        {"id": "chart-error", "traces": error,
         "layout": _layout("Pixels that differ between input and model (XOR, all cameras)", "pixels", frames, 260)},
        {"id": "chart-iou", "traces": iou,
         "layout": _layout(f"IoU (dashed: {loss:g}, below which a frame counts as lost)", "IoU", frames, 300,
                           [0, 1.02], [threshold])},
    ]
    joints = [_line(frames, s.columns["joint_error_mm"], "3D joint error" if single else label,
                    _colour(k, len(runs))) for k, (label, s) in enumerate(runs) if s.has_truth]
    if joints:
        charts.append({"id": "chart-joints", "traces": joints,
                       "layout": _layout("3D joint error (mean over the joints)", "mm", frames, 260)})
    return charts


def dof_charts(runs: Sequence[tuple[str, RunSeries]], dofs: Sequence[Dof]) -> list[dict[str, Any]]:
    """One small chart per DOF of ``dofs``: its true value (grey, from the first run with ground truth) and
    each run's tracked value (red, or with several runs each run's colour), without a legend: the page
    says which colour is what."""
    frames = runs[0][1].frames
    truth = next((s for _, s in runs if s.has_truth), None)
    charts = []
    for i, dof in enumerate(dofs):
        traces = []
        true = None if truth is None else truth.true(dof)
        if true is not None:
            traces.append(_line(frames, true, "true", _TRUE_COLOUR, width=2.4))
        for k, (label, series) in enumerate(runs):
            if f"pose_{dof.unit}_{dof.name}" in series.columns:
                traces.append(_line(frames, series.tracked(dof), "tracked" if len(runs) == 1 else label,
                                    _colour(k, len(runs))))
        layout = _layout(f"{dof.name} [{dof.unit}]", dof.unit, frames, 220)
        layout.update(showlegend=False, margin={"l": 48, "r": 8, "t": 30, "b": 32})
        # small: no button bar over the title (drag still zooms, a double-click zooms out)
        charts.append({"id": f"chart-dof-{i}", "traces": traces, "layout": layout,
                       "config": {"displayModeBar": False}})
    return charts


def worst_frames(series: RunSeries, count: int = 5) -> list[int]:
    """Indices (into the run's records) of the ``count`` frames of lowest IoU, lowest first (the earlier
    frame first among equals)."""
    return [int(i) for i in np.argsort(series.columns["iou"], kind="stable")[:count]]


def chart_divs(charts: Sequence[dict[str, Any]], small: bool = False) -> str:
    """The empty elements that :data:`PLAYER_JS` draws ``charts`` into."""
    divs = "".join(f'<div class="chart" id="{escape(c["id"])}"></div>' for c in charts)
    return f'<div class="charts-small">{divs}</div>' if small else divs


def frame_bar(frames: int, play_button: bool = False) -> str:
    """The sticky frame slider (``#frame-slider``) and its label; ``play_button`` adds one that plays and
    pauses all videos together."""
    button = '<button id="play-all" type="button">play / pause</button>' if play_button else ""
    return (f'<div class="frame-bar">{button}<label for="frame-slider">frame</label>'
            f'<input id="frame-slider" type="range" min="0" max="{max(frames - 1, 0)}" step="1" value="0">'
            '<output id="frame-label">frame 0</output></div>')


@functools.cache
def _plotly_js() -> str:
    from plotly.offline import get_plotlyjs

    js = get_plotlyjs()
    if "</script" in js.lower():  # would end the inline <script> early
        raise RuntimeError("this plotly.js cannot be inlined: it contains '</script'")
    return js


_DOCUMENT = Template("""<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>$title</title>
<style>$style</style>
</head>
<body>
<main>
<h1>$title</h1>
<p class="sub">$subtitle</p>
$body
<footer>$footer</footer>
</main>
$scripts
</body>
</html>
""")


def html_page(title: str, subtitle: str, body: str, footer: str, scripts: str) -> str:
    """The document both pages share: head with :data:`PAGE_STYLE`, the title and subtitle, ``body``, the
    footer and the scripts (see :func:`page_scripts`) at the end. ``title`` is text (escaped here); the
    others are HTML."""
    return _DOCUMENT.substitute(title=escape(title), style=PAGE_STYLE, subtitle=subtitle, body=body,
                                footer=footer, scripts=scripts)


def written_at() -> str:
    """The time a page is written, as its footer says it: UTC, to the minute."""
    return datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")


PLOTLY_FILE = "plotly.min.js"  # the name of plotly.js where pages share one copy (write_plotly_js)


def write_plotly_js(folder: Path) -> Path:
    """Write plotly.js into ``folder`` as :data:`PLOTLY_FILE`, for pages that load it from beside them
    (``page_scripts(..., plotly_src=PLOTLY_FILE)``) instead of each inlining its 4.6 MB."""
    return write_text_atomic(folder / PLOTLY_FILE, _plotly_js())


def page_scripts(frames: list[int], fps: float | None, charts: Sequence[dict[str, Any]],
                 plotly_src: str | None = None) -> str:
    """The page's scripts: the chart data, plotly.js (only when there are charts: inlined, or loaded from
    the relative address ``plotly_src`` where pages share one copy) and :data:`PLAYER_JS`. Put them at the
    end of ``<body>``, after the elements they use."""
    data = to_json({"frames": frames, "fps": fps, "charts": list(charts)}, indent=None).replace("</", "<\\/")
    if not charts:
        plotly = ""
    elif plotly_src is None:
        plotly = f"<script>{_plotly_js()}</script>\n"
    else:
        plotly = f'<script src="{escape(plotly_src)}"></script>\n'
    return (f'<script id="chart-data" type="application/json">{data}</script>\n{plotly}'
            f"<script>{PLAYER_JS}</script>")
