"""Plots and a report from a sweep's table (``silenv plot results.csv``).

From ``results.csv`` (see :mod:`silenv.experiments.sweep`): accuracy against each swept setting that varies (the
budget, the number of cameras, motion speed, noise, frame rate, start offset), one line per method
(optimiser, preset and options, with any other varied setting), one panel per motion (scene and
sequence); the mean over seeds is drawn with the spread (lowest to highest seed) as error bars. Per
motion, the true and estimated angles of the moving DOFs, from each method's first seed at its largest
budget (the eight that move most). ``report.md`` embeds the figures beside a table of mean, standard
deviation and seed count per method and motion; ``report.html`` is the same page with the figures inside
(it opens offline).
"""

from __future__ import annotations

import json
from html import escape
from pathlib import Path
from typing import Any

import matplotlib
import numpy as np
import pandas as pd

from silenv.core.exceptions import InputError, OutputError
from silenv.experiments.sweep import TABLE_METRICS, short_label
from silenv.output.files import atomic_path, write_text_atomic
from silenv.output.report_html import png_uri

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

__all__ = ["plot_sweep", "summary_table", "load_table", "markdown_table"]

# settings a plot may put on its x axis, with the axis title
X_SETTINGS = {"renders_per_frame": "budget (renders per frame)", "cameras": "cameras", "speed": "motion speed",
              "noise": "segmentation noise", "fps": "frame rate (Hz)", "init_noise": "start offset (steps)",
              "realtime_hz": "real-time rate (Hz)"}
_CASE = ("scene", "sequence")
_METHOD = ("optimizer", "preset", "optimizer_options")
# accuracy figures plotted and tabled, with their titles; lower is better except IoU
METRICS = {"mean_moving_dof_error_deg": "DOF error, moving DOFs (deg)", "mean_joint_error_mm": "joint error (mm)",
           "mean_iou": "IoU", "tracking_loss_rate": "frames lost (share)", "mean_renders_used": "renders used"}
_IGNORED = {"seed", "frames"}


def _short(value: Any) -> str:
    return short_label(str(value))


def load_table(table: str | Path) -> pd.DataFrame:
    """The finished runs of a sweep table (a results.csv or its folder), with their motion as ``case``."""
    path = Path(table)
    if path.is_dir():
        path = path / "results.csv"
    try:
        frame = pd.read_csv(path, dtype={c: str for c in ("config.cameras", "config.noise", "config.preset")})
    except FileNotFoundError:
        raise InputError(f"no sweep table at {path}; give a results.csv written by silenv compare") from None
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
        raise InputError(f"{path} is not a sweep table (CSV): {exc}") from None
    needed = {"run_id", "status", "config.scene", "config.sequence", "config.optimizer", "config.seed"}
    if not needed <= set(frame.columns):
        raise InputError(f"{path} is not a sweep table of silenv compare: it lacks the column(s) "
                         f"{sorted(needed - set(frame.columns))}")
    for column in [c for c in (*TABLE_METRICS, "seconds") if c in frame.columns]:
        numbers = pd.to_numeric(frame[column], errors="coerce")
        text = frame[column].notna() & numbers.isna()
        if text.any():
            row = int(text.to_numpy().nonzero()[0][0])
            raise InputError(f"{path}: column {column!r} holds text where a number belongs (row {row + 2}: "
                             f"{frame[column].iloc[row]!r}); was the table edited? Write it again with silenv compare")
        frame[column] = numbers
    failed = int((frame["status"] != "done").sum())
    frame = frame[frame["status"] == "done"].copy()
    frame.attrs["failed"] = failed
    frame["case"] = frame["config.scene"].astype(str) + " / " + frame["config.sequence"].map(_short)
    # a setting varies when it takes several values for one motion; one that only changes with the motion
    # (each motion's own cameras, say) describes the motion and is neither a line nor an x axis
    config = [c[len("config."):] for c in frame.columns if c.startswith("config.")]
    varying = [c for c in config if c not in _IGNORED and c not in ("scene", "sequence")
               and (frame.groupby("case")[f"config.{c}"].nunique(dropna=False) > 1).any()]
    frame.attrs["varying"] = varying
    frame.attrs["folder"] = path.parent
    return frame


def _method(row: pd.Series, fields: list[str]) -> str:
    parts = [_short(row["config.optimizer"])]
    preset = row.get("config.preset")
    if isinstance(preset, str) and preset not in ("", "null", "nan"):
        parts.append(f"({preset})")
    options = row.get("config.optimizer_options")
    if "optimizer_options" in fields and isinstance(options, str) and options not in ("{}", ""):
        parts.append(options)
    parts += [f"{f}={_short(row[f'config.{f}'])}" for f in fields if f not in _METHOD]
    return " ".join(parts)


def _series(frame: pd.DataFrame, exclude: set[str]) -> pd.Series:
    fields = [f for f in frame.attrs["varying"] if f not in _CASE and f not in exclude]
    return frame.apply(lambda r: _method(r, fields), axis=1)


def _x_values(column: pd.Series) -> tuple[np.ndarray, list[str]]:
    """Positions and tick labels: numbers where the values are numbers, else evenly spaced categories."""
    numbers = pd.to_numeric(column, errors="coerce")
    if numbers.notna().all():
        return numbers.to_numpy(dtype=float), []
    order = list(dict.fromkeys(column.astype(str)))
    return column.astype(str).map(order.index).to_numpy(dtype=float), order


def _plot_against(frame: pd.DataFrame, x: str, path: Path) -> None:
    metrics = [m for m in METRICS if m in frame and frame[m].notna().any() and m != "mean_renders_used"][:2]
    cases = list(dict.fromkeys(frame["case"]))
    fig, axes = plt.subplots(len(metrics), len(cases), figsize=(max(6.0, 4.2 * len(cases)), 3.0 * len(metrics)),
                             squeeze=False)
    frame = frame.assign(series=_series(frame, {x}))
    positions, ticks = _x_values(frame[f"config.{x}"])
    frame = frame.assign(xpos=positions)
    for j, case in enumerate(cases):
        part = frame[frame["case"] == case]
        for i, metric in enumerate(metrics):
            ax = axes[i, j]
            for name, line in part.groupby("series", sort=False):
                stats = line.groupby("xpos")[metric].agg(["mean", "min", "max", "count"]).sort_index()
                spread = [stats["mean"] - stats["min"], stats["max"] - stats["mean"]]
                ax.errorbar(stats.index, stats["mean"], yerr=spread, marker="o", ms=4, capsize=3, lw=1.2, label=name)
            ax.set_xlabel(X_SETTINGS[x], fontsize=8)
            ax.set_ylabel(METRICS[metric], fontsize=8)
            if ticks:
                ax.set_xticks(range(len(ticks)), ticks, fontsize=7)
            ax.tick_params(labelsize=7)
            ax.grid(alpha=0.3)
            if i == 0:
                ax.set_title(case, fontsize=9)
    seeds = frame.groupby(["case", "series", "xpos"]).size()
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=min(4, len(labels)), fontsize=7, frameon=False)
    count = f"{seeds.min()}" if seeds.min() == seeds.max() else f"{seeds.min()}-{seeds.max()}"
    fig.suptitle(f"accuracy vs {X_SETTINGS[x]}\nmean over {count} seed(s); bars from the lowest to the highest seed",
                 fontsize=9)
    fig.tight_layout(rect=(0, 0.06 + 0.02 * (len(labels) // 4), 1, 0.93))
    with atomic_path(path) as temp:
        fig.savefig(temp, dpi=110)
    plt.close(fig)


def _plot_angles(frame: pd.DataFrame, case: str, path: Path) -> bool:
    """True and estimated angles of the moving DOFs of one motion; False when no run's frames are on disk."""
    part = frame[frame["case"] == case]
    part = part.assign(series=_series(part, {"renders_per_frame"}))  # a line per setting, at the largest budget
    part = part.sort_values(["config.seed", "config.renders_per_frame"], ascending=[True, False])
    runs = part.drop_duplicates("series")
    folder: Path = frame.attrs["folder"]
    tracks = {}
    for _, row in runs.iterrows():
        csv_path = folder / "runs" / str(row["run_id"]) / "metrics.csv"
        if csv_path.exists():
            tracks[row["series"]] = pd.read_csv(csv_path)
    moving = [d for d in str(runs.iloc[0].get("moving_dofs", "")).split(";") if d] if len(runs) else []
    if not tracks or not moving:
        return False
    first = next(iter(tracks.values()))
    # the DOFs that move most, in the scene's order
    ranges = {d: np.ptp(first[f"true_deg_{d}"]) for d in moving if f"true_deg_{d}" in first}
    most = sorted(ranges, key=ranges.__getitem__, reverse=True)[:8]
    shown = [d for d in moving if d in most]
    if not shown:
        return False
    cols = min(4, len(shown))
    rows = -(-len(shown) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.4 * cols, 2.4 * rows + 0.6), squeeze=False)
    for k, dof in enumerate(shown):
        ax = axes.flat[k]
        ax.plot(first["frame"], first[f"true_deg_{dof}"], color="black", lw=2.2, alpha=0.6, label="true")
        for name, track in tracks.items():
            ax.plot(track["frame"], track[f"pose_deg_{dof}"], lw=1.0, label=name)
        ax.set_title(f"{dof} [deg]", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.3)
    for ax in axes.flat[len(shown):]:
        ax.axis("off")
    handles, labels = axes.flat[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=min(4, len(labels)), fontsize=7, frameon=False)
    fig.suptitle(f"{case}: true and estimated angles (first seed, largest budget)", fontsize=9)
    fig.tight_layout(rect=(0, 0.08 + 0.02 * (len(labels) // 4), 1, 0.94))
    with atomic_path(path) as temp:
        fig.savefig(temp, dpi=110)
    plt.close(fig)
    return True


def summary_table(frame: pd.DataFrame) -> pd.DataFrame:
    """Mean, standard deviation and seed count of each metric per motion and method (every varied setting)."""
    frame = frame.assign(method=_series(frame, set()))
    metrics = [m for m in METRICS if m in frame and frame[m].notna().any()]
    grouped = frame.groupby(["case", "method"], sort=False)[metrics]
    def text(value: float) -> str:  # one seed has no spread: n/a
        return "n/a" if pd.isna(value) else f"{value:g}"

    out = grouped.mean().round(3).map(text) + " ± " + grouped.std(ddof=1).round(3).map(text)
    out.columns = [METRICS[m] for m in metrics]
    out["seeds"] = grouped.size()
    out = out.reset_index()
    order = {case: i for i, case in enumerate(dict.fromkeys(frame["case"]))}
    return out.sort_values("case", key=lambda c: c.map(order), kind="stable").reset_index(drop=True)


def markdown_table(table: pd.DataFrame) -> str:
    """A table as Markdown, one row per row, its columns as the header."""
    header = "| " + " | ".join(map(str, table.columns)) + " |"
    lines = [header, "|" + " --- |" * len(table.columns)]
    lines += ["| " + " | ".join(str(v) for v in row) + " |" for row in table.itertuples(index=False)]
    return "\n".join(lines)


def plot_sweep(table: str | Path, out: str | Path | None = None, title: str | None = None) -> dict[str, Path]:
    """Write the sweep's plots, ``report.md`` and ``report.html`` into ``out`` (default: the table's folder)."""
    frame = load_table(table)
    if frame.empty:
        raise InputError(f"{table} holds no finished run to plot ({frame.attrs['failed']} failed: their messages "
                         "are in its message column)")
    folder = Path(out) if out else frame.attrs["folder"]
    try:
        folder.mkdir(parents=True, exist_ok=True)
        probe = folder / ".silenv-write-test"
        probe.write_text("")
        probe.unlink()
    except OSError as exc:
        raise OutputError(f"cannot write the plots and report into {folder}: {exc.strerror or exc}; give another "
                          "--out") from None
    if title is None:
        sweep_json = frame.attrs["folder"] / "sweep.json"
        title = json.loads(sweep_json.read_text()).get("name", "sweep") if sweep_json.exists() else "sweep"
    for stale in [*folder.glob("accuracy_vs_*.png"), *folder.glob("angles_*.png")]:
        stale.unlink()  # figures of an earlier table that this one may not have
    written: dict[str, Path] = {}
    for x in X_SETTINGS:
        if x in frame.attrs["varying"]:
            written[f"vs_{x}"] = folder / f"accuracy_vs_{x}.png"
            _plot_against(frame, x, written[f"vs_{x}"])
    for n, case in enumerate(dict.fromkeys(frame["case"])):
        path = folder / f"angles_{n}.png"
        if _plot_angles(frame, case, path):
            written[f"angles_{n}"] = path
    table_md = markdown_table(summary_table(frame))
    seeds = frame.groupby(["case", _series(frame, set())]).size()
    count = f"{seeds.min()}" if seeds.min() == seeds.max() else f"{seeds.min()} to {seeds.max()}"
    failed = frame.attrs.get("failed", 0)
    intro = (f"{len(frame)} finished run{'s' * (len(frame) != 1)}"
             + (f" ({failed} failed: see results.csv)" if failed else "")
             + f"; {count} seed{'s' * bool(seeds.max() != 1)} per method and motion; each cell is the mean ± the "
             "sample standard deviation over seeds.")
    figures = [p for k, p in written.items()]
    md = [f"# {title}", "", intro, "", table_md, ""] + [f"![{p.stem}]({p.name})\n" for p in figures]
    written["markdown"] = write_text_atomic(folder / "report.md", "\n".join(md))
    images = "".join(f'<figure><img src="{png_uri(p.read_bytes())}" alt="{escape(p.stem)}"></figure>'
                     for p in figures)
    html_table = summary_table(frame).to_html(index=False, border=0, classes="table")
    page = (f"<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'><title>{escape(title)}</title><style>"
            "body{font-family:system-ui,sans-serif;margin:2em;max-width:1400px}img{max-width:100%}"
            "table{border-collapse:collapse;font-size:13px}td,th{padding:3px 8px;border-bottom:1px solid #ddd;"
            "text-align:left}</style></head><body>"
            f"<h1>{escape(title)}</h1><p>{escape(intro)}</p>{html_table}{images}"
            "<p><a href='results.csv'>results.csv</a> · one folder per run under <code>runs/</code></p></body></html>")
    written["html"] = write_text_atomic(folder / "report.html", page)
    return written
