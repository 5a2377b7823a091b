"""Plots and a report from a sweep's table (``silenv plot results.csv``).

From ``results.csv`` (see :mod:`silenv.experiments.sweep`): accuracy against each swept setting that varies (the
budget, the number of cameras, motion speed, noise, frame rate, start offset), one line per method
(optimiser, preset and options, with any other varied setting), one panel per motion (scene and
sequence); the mean over seeds is drawn with the spread (lowest to highest seed) as error bars. Per
motion, the true and estimated angles of the moving DOFs, from each method's first seed at its largest
budget (the eight that move most). Where the table has the runs' speed (``frames_per_second``) and
several methods or budgets, ``accuracy_vs_speed.png`` draws the headline error (joint error, else the
moving DOFs' error, else IoU) against frames per second (log scale), one line per method through its
budgets, with the motion's real-time rate (``fps``) as a dashed line; the figure of accuracy against
the motion's speed factor (a swept ``speed``) is ``accuracy_vs_motion_speed.png``. ``report.md`` embeds
the figures beside the sweep's table (:func:`summary_table`: per motion, a row per method at each varied
setting, mean ± standard deviation over seeds to three significant figures, the best of each column
marked, best first) and "best at each speed" tables (:func:`pareto_table`: per motion, the methods at a
budget that no other is both faster and more accurate than); ``report.html`` is the same page with the
figures inside (it opens offline), each row linking to its runs' own pages (``runs/<run_dir>/report.html``,
by relative links) and, where they track one motion, to an overlay of them; overlays of every method on
one motion follow the table (:mod:`silenv.experiments.sweep_overlays`). What the report cannot show (a
figure whose data is not next to the table, the sweep's name without its ``sweep.json``) it says, and
:attr:`ReportFiles.notes` lists.
"""

from __future__ import annotations

import json
import math
import os
from html import escape
from pathlib import Path
from typing import Any
from urllib.parse import quote

import matplotlib
import numpy as np
import pandas as pd

from silenv.core.exceptions import InputError, OutputError
from silenv.experiments.sweep import NAMED_BY, TABLE_METRICS, short_label
from silenv.experiments.sweep_overlays import OVERLAYS, clear_overlays, write_overlays
from silenv.output.files import atomic_path, write_text_atomic
from silenv.output.report_html import png_uri

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.ticker import FuncFormatter  # noqa: E402

__all__ = ["plot_sweep", "remove_report", "summary_table", "pareto_table", "load_table", "markdown_table",
           "ReportFiles", "SIGNIFICANT"]

# settings a plot may put on its x axis, with the axis title
X_SETTINGS = {"renders_per_frame": "budget (renders per frame)", "cameras": "cameras", "speed": "motion speed",
              "noise": "segmentation noise", "fps": "frame rate (Hz)", "init_noise": "start offset (steps)",
              "realtime_hz": "real-time rate (Hz)"}
_CASE, _METHOD = NAMED_BY["motion"], NAMED_BY["method"]
_LABELS = tuple(f"label.{role}" for role in NAMED_BY)  # the names a sweep file gave methods and motions
# accuracy figures plotted and tabled, with their titles; lower is better except IoU
METRICS = {"mean_moving_dof_error_deg": "DOF error, moving DOFs (deg)", "mean_joint_error_mm": "joint error (mm)",
           "mean_iou": "IoU", "tracking_loss_rate": "frames lost (share)", "mean_renders_used": "renders used"}
_IGNORED = {"seed", "frames"}
# the file of the figure against a setting, where it is not accuracy_vs_<setting>.png: the motion's speed
# factor would take the name of the accuracy-against-frames-per-second figure
_FIGURE_NAMES = {"speed": "motion_speed"}
# the headline accuracy of the speed figure and the Pareto table, in order of preference: (metric, lower is better)
_HEADLINES = (("mean_joint_error_mm", True), ("mean_moving_dof_error_deg", True), ("mean_iou", False))
_SPEED = "frames_per_second"
SIGNIFICANT = 3  # significant figures of every metric's mean in the sweep table
_HIGHER_IS_BETTER = {"mean_iou"}
_UNRANKED = {"mean_renders_used"}  # neither more nor fewer is better: a budget spent, not a result
# the sweep table's column of a varied setting, where it is not the setting's name
_COLUMN_TITLES = {"renders_per_frame": "renders per frame", "optimizer_options": "options"}


class ReportFiles(dict[str, Path]):
    """The files :func:`plot_sweep` wrote, by kind, and in :attr:`notes` what the report could not show and
    why (the same sentences the report holds)."""

    def __init__(self) -> None:
        super().__init__()
        self.notes: list[str] = []


def _short(value: Any) -> str:
    """A setting as text (:func:`~silenv.experiments.sweep.short_label`); one left unset, an empty cell that
    pandas reads as NaN, as ``none``."""
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "none"
    return short_label(str(value))


def load_table(table: str | Path) -> pd.DataFrame:
    """The finished runs of a sweep table (a results.csv or its folder), with their motion as ``case``, their
    method as ``method`` and their folder under ``runs/`` as ``run_dir`` (an older table's ``run_id``).

    A motion is the label the sweep file gave it (``label.motion``), else ``scene / sequence``; a method its
    label (``label.method``), else its optimiser with its preset in brackets. A label that stands for rows of
    several motions, resp. methods (another axis varied what its group set) is followed by them in brackets."""
    path = Path(table)
    if path.is_dir():
        path = path / "results.csv"
    try:
        frame = pd.read_csv(path, dtype=dict.fromkeys(("config.cameras", "config.noise", "config.preset"), str))
        labels = [c for c in _LABELS if c in frame.columns]
        if labels:  # read as written: a label such as NA or None is a name, not a missing value
            frame[labels] = pd.read_csv(path, usecols=labels, dtype=str, keep_default_na=False)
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
    # the sweep file's own names for methods and motions (a table from before has none)
    by_settings = pd.Series([_settings_name(row) for _, row in frame.iterrows()], index=frame.index, dtype=object)
    frame["method"] = _named(frame.get("label.method"), by_settings)  # (text even where no run finished)
    frame["case"] = _named(frame.get("label.motion"), frame["case"])
    # a setting varies when it takes several values for one motion; one that only changes with the motion
    # (each motion's own cameras, say) describes the motion and is neither a line nor an x axis
    config = [c[len("config."):] for c in frame.columns if c.startswith("config.")]
    varying = [c for c in config if c not in _IGNORED and c not in ("scene", "sequence")
               and (frame.groupby("case")[f"config.{c}"].nunique(dropna=False) > 1).any()]
    frame.attrs["varying"] = varying
    frame.attrs["folder"] = path.parent
    frame.attrs["path"] = path
    if "run_dir" not in frame:  # a table from before runs had readable folder names: runs/<run_id>
        frame["run_dir"] = frame["run_id"]
    return frame


def _named(labels: pd.Series | None, settings: pd.Series) -> pd.Series:
    """Each row's name: its label where the sweep file gave one (``labels``), followed by its ``settings`` in
    brackets where one label stands for rows of several settings (another axis varies what the labelled group
    set), else its ``settings``."""
    if labels is None:
        return settings
    given = labels.fillna("").astype(str)
    spans = settings.groupby(given).transform("nunique")
    named = given.where(spans == 1, given + " (" + settings + ")")
    return named.where(given != "", settings)


def _settings_name(row: pd.Series) -> str:
    """A run's method by its settings: its optimiser, and its preset in brackets."""
    preset = row.get("config.preset")
    given = isinstance(preset, str) and preset not in ("", "null", "nan")
    return _short(row["config.optimizer"]) + (f" ({preset})" if given else "")


def _method(row: pd.Series, fields: list[str]) -> str:
    """The run's method (:func:`load_table`'s ``method``), its options where ``fields`` names them, then the other
    ``fields``' values."""
    parts = [str(row["method"])]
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
    _finish_figure(fig, axes, X_SETTINGS[x], frame.groupby(["case", "series", "xpos"]).size(), "", 0.06, 0.93, path)


def _finish_figure(fig: Any, axes: np.ndarray, against: str, seeds: pd.Series, note: str, bottom: float,
                   top: float, path: Path) -> None:
    """A figure's legend (one entry per line, below the panels), its title (what accuracy is against, the
    seeds per point and ``note``), its layout between ``bottom`` (plus the legend's rows) and ``top``, and
    the file."""
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=min(4, len(labels)), fontsize=7, frameon=False)
    count = f"{seeds.min()}" if seeds.min() == seeds.max() else f"{seeds.min()}-{seeds.max()}"
    fig.suptitle(f"accuracy vs {against}\nmean over {count} seed(s); bars from the lowest to the highest seed{note}",
                 fontsize=9)
    fig.tight_layout(rect=(0, bottom + 0.02 * (len(labels) // 4), 1, top))
    with atomic_path(path) as temp:
        fig.savefig(temp, dpi=110)
    plt.close(fig)


def _plot_angles(frame: pd.DataFrame, case: str, path: Path) -> str | None:
    """True and estimated angles of the moving DOFs of one motion; None when drawn, else why not."""
    part = frame[frame["case"] == case]
    part = part.assign(series=_series(part, {"renders_per_frame"}))  # a line per setting, at the largest budget
    part = part.sort_values(["config.seed", "config.renders_per_frame"], ascending=[True, False])
    runs = part.drop_duplicates("series")
    folder: Path = frame.attrs["folder"]
    tracks = {}
    for _, row in runs.iterrows():
        csv_path = folder / "runs" / str(row["run_dir"]) / "metrics.csv"
        if csv_path.exists():
            tracks[row["series"]] = pd.read_csv(csv_path)
    if not tracks:
        return (f"they need the runs' metrics.csv under runs/, not found next to this table ({folder}); plot the "
                "table in its sweep's folder")
    named = runs.iloc[0].get("moving_dofs")  # an empty cell reads as NaN
    moving = [d for d in named.split(";") if d] if isinstance(named, str) else []
    if not moving:
        return "the table names no moving DOFs (a motion without a true pose, such as real input, has none)"
    first = next(iter(tracks.values()))
    # the DOFs that move most, in the scene's order
    ranges = {d: np.ptp(first[f"true_deg_{d}"]) for d in moving if f"true_deg_{d}" in first}
    most = sorted(ranges, key=ranges.__getitem__, reverse=True)[:8]
    shown = [d for d in moving if d in most]
    if not shown:
        return "the runs' metrics.csv hold no true angles of the moving DOFs"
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
    return None


def _places(value: float) -> int:
    """The decimal places that round ``value`` to :data:`SIGNIFICANT` significant figures, negative for tens or
    more (1234.5 at -1: 1230), taken after rounding so that 0.9996 is 1.00, not 1.000."""
    if not math.isfinite(value) or value == 0:
        return SIGNIFICANT - 1
    places = SIGNIFICANT - 1 - math.floor(math.log10(abs(value)))
    rounded = round(value, places)
    return places if rounded == 0 else SIGNIFICANT - 1 - math.floor(math.log10(abs(rounded)))


def _fixed(value: float, places: int) -> str:
    """``value`` rounded to ``places`` decimal places (see :func:`_places`), written without an exponent."""
    return f"{round(value, places):.{max(places, 0)}f}"


def _cell(mean: float, std: float) -> str:
    """A metric's cell: the mean to :data:`SIGNIFICANT` significant figures ± the standard deviation to the
    same places; ``n/a`` for a missing mean or for the spread of one seed."""
    if not math.isfinite(mean):
        return "n/a"
    places = _places(mean)
    return f"{_fixed(mean, places)} ± {_fixed(std, places) if math.isfinite(std) else 'n/a'}"


def _setting_text(value: Any) -> str:
    """A setting's value in a table cell: a whole number without ``.0``, a recording or policy by its name."""
    if isinstance(value, float) and value.is_integer():
        return str(int(value))
    return _short(value)


def summary_table(frame: pd.DataFrame) -> pd.DataFrame:
    """The sweep's table from a table of :func:`load_table`: per motion, one row per method at each value of
    the varied settings, with the mean ± sample standard deviation of each metric over seeds and the seed count.

    The columns are ``motion``, ``method`` (:func:`load_table`'s: a label, or the optimiser with its preset in
    brackets), one per varied setting
    (``renders per frame``, ``cameras``, ...), one per metric under its title, and ``seeds``. A mean has
    :data:`SIGNIFICANT` significant figures and its spread the same decimals. Motions keep the table's order;
    within one, rows run from the best headline metric (joint error, else the moving DOFs' error, else IoU)
    to the worst, a row without it last. ``table.attrs["best"]`` holds the (row, column title) cells whose
    mean, as shown, is the best of their motion (lowest; highest for IoU; renders used are not ranked; ties
    all count; none where all of a motion's rows show the same, or it has one); ``table.attrs["runs"]`` each
    row's runs as
    (seed, folder under ``runs/``) pairs, by seed.
    """
    settings = [s for s in frame.attrs["varying"] if s not in (*_CASE, "optimizer", "preset")]
    keys = pd.DataFrame({"motion": frame["case"], "method": frame.apply(lambda r: _method(r, []), axis=1)},
                        index=frame.index)
    for setting in settings:
        keys[_COLUMN_TITLES.get(setting, setting)] = frame[f"config.{setting}"].map(_setting_text)
    metrics = [m for m in METRICS if m in frame and frame[m].notna().any()]
    work = pd.concat([keys, frame[[*metrics, "config.seed", "run_dir"]]], axis=1)
    grouped = work.groupby(list(keys.columns), sort=False, dropna=False)
    mean, std = grouped[metrics].mean(), grouped[metrics].std(ddof=1)
    runs = grouped[["config.seed", "run_dir"]].apply(lambda g: [
        (_setting_text(seed), str(folder)) for seed, folder in g.sort_values("config.seed").itertuples(index=False)])
    order = {case: i for i, case in enumerate(dict.fromkeys(frame["case"]))}
    rank = pd.DataFrame({"order": [order[key[0]] for key in mean.index]}, index=mean.index)
    headline = _headline(frame)
    if headline is None:
        rank = rank.sort_values("order", kind="stable")
    else:
        metric, lower = headline
        rank["headline"] = mean[metric]
        rank = rank.sort_values(["order", "headline"], ascending=[True, lower], na_position="last")
    mean, std, runs = mean.loc[rank.index], std.loc[rank.index], runs.loc[rank.index]
    out = mean.index.to_frame(index=False)
    best: set[tuple[int, str]] = set()
    for metric in metrics:
        title = METRICS[metric]
        out[title] = [_cell(m, d) for m, d in zip(mean[metric], std[metric], strict=True)]
        if metric in _UNRANKED:
            continue
        shown = pd.Series([round(m, _places(m)) if math.isfinite(m) else math.nan for m in mean[metric]])
        for rows in out.groupby("motion", sort=False).indices.values():
            values = shown.iloc[rows].dropna()
            if values.nunique() > 1:  # where every row shows the same, none stands out
                top = values.max() if metric in _HIGHER_IS_BETTER else values.min()
                best.update((int(i), title) for i in values.index[values == top])
    out["seeds"] = grouped.size().loc[rank.index].to_numpy()
    out.attrs["best"] = frozenset(best)
    out.attrs["runs"] = [list(r) for r in runs]
    return out


def _headline(frame: pd.DataFrame) -> tuple[str, bool] | None:
    """The headline metric of the table and whether lower is better; None when the table has none."""
    for metric, lower in _HEADLINES:
        if metric in frame and pd.to_numeric(frame[metric], errors="coerce").notna().any():
            return metric, lower
    return None


def _speed_points(frame: pd.DataFrame) -> tuple[pd.DataFrame, str, bool] | None:
    """Each method at each budget per motion, with the mean, lowest and highest frames per second and headline
    metric over its seeds (runs without a positive, finite speed or a value left out), the metric and
    whether lower is better; None when the table has no speed or no headline metric."""
    headline = _headline(frame)
    if _SPEED not in frame or headline is None:
        return None
    metric, lower = headline
    speed = pd.to_numeric(frame[_SPEED], errors="coerce")
    value = pd.to_numeric(frame[metric], errors="coerce")
    budget = (pd.to_numeric(frame["config.renders_per_frame"], errors="coerce") if "config.renders_per_frame" in frame
              else pd.Series(np.nan, index=frame.index))
    runs = pd.DataFrame({"case": frame["case"], "method": _series(frame, {"renders_per_frame"}), "budget": budget,
                         "speed": speed, "value": value})
    runs = runs[np.isfinite(runs["speed"]) & (runs["speed"] > 0) & np.isfinite(runs["value"])]
    if runs.empty:
        return None
    grouped = runs.groupby(["case", "method", "budget"], sort=False, dropna=False)
    points = grouped[["speed", "value"]].agg(["mean", "min", "max"])
    points.columns = [f"{column}_{stat}" for column, stat in points.columns]
    points["seeds"] = grouped.size()
    return points.reset_index(), metric, lower


def _draws_speed(frame: pd.DataFrame) -> bool:
    """Whether the table has speeds to draw accuracy against: at least two methods or budgets."""
    found = _speed_points(frame)
    return found is not None and len(found[0].drop_duplicates(["method", "budget"])) >= 2


def _budget_text(value: float) -> str:
    return f"{value:g}"


def _minor_label(value: float, _position: int | None = None) -> str:
    """The label of a minor tick of a log axis: only at 2 and 5 times a power of ten, to leave room."""
    leading = round(value / 10 ** np.floor(np.log10(value))) if value > 0 else 0
    return f"{value:g}" if leading in (2, 5) else ""


def _realtime_rates(part: pd.DataFrame) -> list[float]:
    """The motion frame rates (``config.fps``) of one motion's runs: the speeds at which tracking keeps up."""
    if "config.fps" not in part:
        return []
    rates = pd.to_numeric(part["config.fps"], errors="coerce")
    return sorted({float(r) for r in rates if np.isfinite(r) and r > 0})


def _plot_speed(frame: pd.DataFrame, path: Path) -> None:
    """The headline accuracy against frames per second, one panel per motion and one line per method."""
    found = _speed_points(frame)
    assert found is not None
    points, metric, lower = found
    budgets_vary = "renders_per_frame" in frame.attrs.get("varying", [])
    cases = list(dict.fromkeys(points["case"]))
    fig, axes = plt.subplots(1, len(cases), figsize=(max(6.0, 4.2 * len(cases)), 3.8), squeeze=False)
    for j, case in enumerate(cases):
        ax = axes[0, j]
        part = points[points["case"] == case]
        for name, line in part.groupby("method", sort=False):
            line = line.sort_values("speed_mean")
            xerr = [line["speed_mean"] - line["speed_min"], line["speed_max"] - line["speed_mean"]]
            yerr = [line["value_mean"] - line["value_min"], line["value_max"] - line["value_mean"]]
            ax.errorbar(line["speed_mean"], line["value_mean"], xerr=xerr, yerr=yerr, marker="o", ms=4, capsize=3,
                        lw=1.2, label=name)
            if budgets_vary:
                for _, point in line.iterrows():
                    if np.isfinite(point["budget"]):
                        ax.annotate(_budget_text(point["budget"]), (point["speed_mean"], point["value_mean"]),
                                    textcoords="offset points", xytext=(4, 4), fontsize=6)
        low, high = float(part["speed_min"].min()), float(part["speed_max"].max())
        for rate in _realtime_rates(frame[frame["case"] == case]):
            ax.axvline(rate, color="grey", ls="--", lw=1.0)
            ax.text(rate, 0.98, f" real time ({rate:g} Hz)", transform=ax.get_xaxis_transform(), fontsize=6,
                    color="grey", va="top", ha="left")
            low, high = min(low, rate), max(high, rate)
        ax.set_xscale("log")
        ax.set_xlim(low / 1.5, high * 1.5)
        ax.xaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
        ax.xaxis.set_minor_formatter(FuncFormatter(_minor_label))
        ax.set_xlabel("frames per second (log scale)", fontsize=8)
        ax.set_ylabel(f"{METRICS[metric]}, {'lower' if lower else 'higher'} is better", fontsize=8)
        ax.tick_params(which="both", labelsize=7)
        ax.grid(alpha=0.3, which="both")
        ax.set_title(case, fontsize=9)
    _finish_figure(fig, axes, "speed", points["seeds"], "; numbers: renders per frame" if budgets_vary else "", 0.08,
                   0.9, path)


def pareto_table(frame: pd.DataFrame) -> pd.DataFrame:
    """The best at each speed of a table of :func:`load_table`: per motion, each method at a budget (its mean over
    seeds) that no other one beats in both speed (more frames per second) and the headline metric (joint error,
    else the moving DOFs' error, both lower is better, else IoU, higher is better), fastest first.

    Two that are equal in both are both kept. The columns are ``case``, ``method``, ``renders per frame`` (where
    the budget varies), ``frames/s`` and the headline metric's title; the table is empty (with no columns) when
    the runs have no speed (an older table) or no headline metric.
    """
    found = _speed_points(frame)
    if found is None:
        return pd.DataFrame()
    points, metric, lower = found
    keep = np.zeros(len(points), dtype=bool)
    for case in points["case"].unique():
        rows = np.flatnonzero((points["case"] == case).to_numpy())
        speed = points["speed_mean"].to_numpy()[rows]
        value = points["value_mean"].to_numpy()[rows]
        if not lower:
            value = -value  # lower is better from here on
        # row k is beaten when another row is at least as fast and as good, and faster or better
        at_least = (speed[:, None] >= speed[None, :]) & (value[:, None] <= value[None, :])
        strictly = (speed[:, None] > speed[None, :]) | (value[:, None] < value[None, :])
        keep[rows] = ~(at_least & strictly).any(axis=0)
    front = points[keep].copy()
    order = {case: i for i, case in enumerate(dict.fromkeys(points["case"]))}
    front["order"] = front["case"].map(order)
    front["better"] = front["value_mean"] if lower else -front["value_mean"]
    front = front.sort_values(["order", "speed_mean", "better"], ascending=[True, False, True], kind="stable")
    out = pd.DataFrame({"case": front["case"], "method": front["method"]})
    if "renders_per_frame" in frame.attrs.get("varying", []):
        out["renders per frame"] = [int(b) if np.isfinite(b) and float(b).is_integer() else b for b in front["budget"]]
    out["frames/s"] = front["speed_mean"].round(3)
    out[METRICS[metric]] = front["value_mean"].round(3)
    return out.reset_index(drop=True)


def _pareto_text(frame: pd.DataFrame) -> str:
    """The sentence saying what the best-at-each-speed table shows."""
    headline = _headline(frame)
    metric = METRICS[headline[0]] if headline else "accuracy"
    return (f"Each row is a method at a budget (mean over seeds) that no other row of its motion beats in both speed "
            f"(frames per second) and {metric}: going faster than a row costs accuracy, and doing better than it "
            "costs speed.")


# a run in the sweep table: its label (the seed) and its page's address relative to the report, None without one
_Link = tuple[str, str | None]


def markdown_table(table: pd.DataFrame, links: list[list[_Link]] | None = None) -> str:
    """A table as Markdown, one row per row, its columns as the header; the cells in ``table.attrs["best"]``
    (see :func:`summary_table`) in bold; with ``links``, a last column ``runs`` linking each row's runs."""
    best = table.attrs.get("best", frozenset())
    columns = [str(c) for c in table.columns]
    header = "| " + " | ".join([*columns, *(["runs"] if links is not None else [])]) + " |"
    lines = [header, "|" + " --- |" * (len(columns) + (links is not None))]
    for i, row in enumerate(table.itertuples(index=False)):
        cells = [f"**{v}**" if (i, c) in best else str(v) for c, v in zip(columns, row, strict=True)]
        if links is not None:
            cells.append(", ".join(f"[{label}]({href})" if href else label for label, href in links[i]))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _html_table(table: pd.DataFrame, links: list[list[_Link]]) -> str:
    """The sweep table as HTML, as :func:`markdown_table` writes it: the best cells bold, the runs linked."""
    best = table.attrs.get("best", frozenset())
    columns = [str(c) for c in table.columns]
    head = "".join(f"<th>{escape(c)}</th>" for c in [*columns, "runs"])
    body = []
    for i, row in enumerate(table.itertuples(index=False)):
        cells = [f"<td><b>{escape(str(v))}</b></td>" if (i, c) in best else f"<td>{escape(str(v))}</td>"
                 for c, v in zip(columns, row, strict=True)]
        runs = ", ".join(f'<a href="{escape(href)}">{escape(label)}</a>' if href else escape(label)
                         for label, href in links[i])
        body.append("<tr>" + "".join(cells) + f"<td>{runs}</td></tr>")
    return f"<table class='table'><thead><tr>{head}</tr></thead><tbody>{''.join(body)}</tbody></table>"


def _to_figures(table: pd.DataFrame) -> pd.DataFrame:
    """A table of :func:`pareto_table` as the report shows it: speeds and metrics as text to
    :data:`SIGNIFICANT` significant figures, as in the sweep table."""
    shown = table.copy()
    for column in shown.columns:
        if column == "frames/s" or column in METRICS.values():
            shown[column] = [_fixed(v, _places(v)) for v in shown[column]]
    return shown


def _run_links(table: pd.DataFrame, runs_of: Path, report: Path) -> tuple[list[list[_Link]], str | None]:
    """Each row's runs of a :func:`summary_table` as ``seed N`` with the address of its page
    (``runs_of/runs/<run_dir>/report.html``) relative to the folder ``report``, so that a copied sweep
    folder keeps its links; and, where some pages are missing, a note saying so."""
    links: list[list[_Link]] = []
    missing = total = 0
    for runs in table.attrs["runs"]:
        row: list[_Link] = []
        for seed, run_dir in runs:
            page = runs_of / "runs" / run_dir / "report.html"
            total += 1
            if page.is_file():
                row.append((f"seed {seed}", quote(Path(os.path.relpath(page, report)).as_posix())))
            else:
                missing += 1
                row.append((f"seed {seed}", None))
        links.append(row)
    if not missing:
        return links, None
    which = f"all {total}" if missing == total else f"{missing} of the {total}"
    return links, (f"run pages: no report.html under runs/ next to this table ({runs_of}) for {which} runs, so "
                   "their seeds are not linked")


def _links_clause(pages: bool, overlays: bool) -> str:
    """The end of the report's first sentence: what the runs column links."""
    linked = [*(["each seed's own page"] if pages else []), *(["the overlay of the row's seeds"] if overlays else [])]
    return f"; the runs column links {' and '.join(linked)}." if linked else "."


def _title(frame: pd.DataFrame) -> tuple[str, str | None]:
    """The report's title: the sweep's name from ``sweep.json`` beside the table; without one, the table's
    motions and optimisers (three of each at most), with a note saying why."""
    path: Path = frame.attrs["path"]
    sweep_json = path.parent / "sweep.json"
    try:
        return str(json.loads(sweep_json.read_text())["name"]), None
    except (OSError, ValueError, KeyError, TypeError):
        pass

    def listed(values: pd.Series) -> str:
        names = list(dict.fromkeys(values.astype(str)))
        return "; ".join(names[:3]) + (f" and {len(names) - 3} more" if len(names) > 3 else "")  # (labels hold commas)

    why = "was not found" if not sweep_json.exists() else "could not be read"
    return (f"{listed(frame['case'])}: {listed(frame['method'])}",
            f"title: sweep.json {why} next to this table ({path}), so the sweep's name is not known; the title "
            "names the table's motions and optimisers")


def _speed_note(frame: pd.DataFrame) -> str | None:
    """Why ``accuracy_vs_speed.png`` is not drawn where the table has several methods or budgets to compare;
    None when it is drawn or there is nothing to compare."""
    if _draws_speed(frame):
        return None
    budget = frame["config.renders_per_frame"] if "config.renders_per_frame" in frame else None
    compared = pd.DataFrame({"method": _series(frame, {"renders_per_frame"}), "budget": budget})
    if len(compared.drop_duplicates()) < 2:
        return None
    if _SPEED not in frame:
        why = "the table has no frames_per_second column (a table of an older silenv compare)"
    elif _headline(frame) is None:
        why = "the table has no accuracy metric (joint error, moving DOFs' error or IoU)"
    else:
        why = "fewer than two of its methods at a budget have a frames per second above zero"
    return f"accuracy_vs_speed.png (accuracy against frames per second): {why}"


def _figures(folder: Path) -> list[Path]:
    """The figures :func:`plot_sweep` writes that a table may not have (by the settings it varies, its motions)."""
    return [*folder.glob("accuracy_vs_*.png"), *folder.glob("angles_*.png")]


def remove_report(folder: str | Path) -> list[Path]:
    """Remove what :func:`plot_sweep` wrote into ``folder`` (``report.md``, ``report.html``, the figures and the
    overlay pages), as ``silenv compare`` does when no run of a sweep finished, so that nothing there shows an
    earlier sweep's results as this one's: the files removed."""
    folder = Path(folder)
    removed = [p for p in (folder / "report.md", folder / "report.html") if p.is_file()] + _figures(folder)
    for path in removed:
        path.unlink()
    return removed + clear_overlays(folder / OVERLAYS)


def plot_sweep(table: str | Path, out: str | Path | None = None, title: str | None = None) -> ReportFiles:
    """Write the sweep's plots, ``report.md`` and ``report.html`` into ``out`` (default: the table's folder).

    ``title`` defaults to the sweep's name (:func:`_title`). Returns the files written by kind, and in
    ``notes`` what the report could not show and why.
    """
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
    written = ReportFiles()
    if title is None:
        title, note = _title(frame)
        written.notes += [note] if note else []
    for stale in _figures(folder):
        stale.unlink()  # figures of an earlier table that this one may not have
    for x in X_SETTINGS:
        if x in frame.attrs["varying"]:
            name = _FIGURE_NAMES.get(x, x)
            written[f"vs_{name}"] = folder / f"accuracy_vs_{name}.png"
            _plot_against(frame, x, written[f"vs_{name}"])
    if _draws_speed(frame):
        written["vs_speed"] = folder / "accuracy_vs_speed.png"
        _plot_speed(frame, written["vs_speed"])
    elif (speed_note := _speed_note(frame)) is not None:
        written.notes.append(speed_note)
    undrawn: dict[str, list[str]] = {}  # why the angle plots were not drawn: the motions
    for n, case in enumerate(dict.fromkeys(frame["case"])):
        path = folder / f"angles_{n}.png"
        why = _plot_angles(frame, case, path)
        if why is None:
            written[f"angles_{n}"] = path
        else:
            undrawn.setdefault(why, []).append(case)
    written.notes += [f"angle plots of {'; '.join(cases)}: {why}" for why, cases in undrawn.items()]
    summary = summary_table(frame)
    links, links_note = _run_links(summary, frame.attrs["folder"], folder)
    written.notes += [links_note] if links_note else []
    others = [s for s in frame.attrs["varying"] if s not in (*_CASE, *_METHOD)]
    overlays = write_overlays(frame, summary, [(s, _COLUMN_TITLES.get(s, s)) for s in others], folder, _setting_text)
    written.notes += overlays.notes
    for row, href in zip(links, overlays.rows, strict=True):
        row += [("overlay", href)] if href else []
    seeds = summary["seeds"]
    count = f"{seeds.min()}" if seeds.min() == seeds.max() else f"{seeds.min()} to {seeds.max()}"
    failed = frame.attrs.get("failed", 0)
    headline = _headline(frame)
    order = (f"; rows run from the best {METRICS[headline[0]]} to the worst within each motion" if headline
             else "")
    intro = (f"{len(frame)} finished run{'s' * (len(frame) != 1)}"
             + (f" ({failed} failed: see results.csv)" if failed else "")
             + f"; {count} seed{'s' * bool(seeds.max() != 1)} per method and motion; each cell is the mean ± the "
             f"sample standard deviation over seeds, the mean to {SIGNIFICANT} significant figures; the best of each "
             f"column within a motion is in bold (lowest, highest for IoU){order}"
             + _links_clause(any(h for row in links for label, h in row if label != "overlay"), any(overlays.rows)))
    figures = list(written.values())
    front = pareto_table(frame)
    pareto = _pareto_text(frame) if not front.empty else ""
    md = [f"# {title}", "", intro, ""]
    if written.notes:
        md += ["Not shown:", "", *[f"- {note}" for note in written.notes], ""]
    md += [markdown_table(summary, links), ""]
    # one table per motion under its name: a row of the report that starts with a motion is a row of the
    # summary table above
    fronts = [(case, _to_figures(rows.drop(columns="case"))) for case, rows in front.groupby("case", sort=False)] \
        if not front.empty else []
    if fronts:
        md += ["## Best at each speed", "", pareto, ""]
        for case, rows in fronts:
            md += [f"### {case}", "", markdown_table(rows), ""]
    side = ("Each page overlays every method's run of one motion (charts, error per DOF, videos), at one value "
            "of the other varied settings and one seed:")
    if overlays.methods:
        md += ["## Methods side by side", "", side, "",
               *(f"- {case}, {label}: " + ", ".join(f"[{text}]({href})" if href else text for text, href in seeds)
                 for case, label, seeds in overlays.methods), ""]
    md += [f"![{p.stem}]({p.name})\n" for p in figures]
    written["markdown"] = write_text_atomic(folder / "report.md", "\n".join(md))
    images = "".join(f'<figure><img src="{png_uri(p.read_bytes())}" alt="{escape(p.stem)}"></figure>'
                     for p in figures)
    notes = ("<p>Not shown:</p><ul>" + "".join(f"<li>{escape(n)}</li>" for n in written.notes) + "</ul>"
             if written.notes else "")
    html_table = _html_table(summary, links)
    results = quote(Path(os.path.relpath(frame.attrs["path"], folder)).as_posix())
    if overlays.methods:
        html_table += f"<h2>Methods side by side</h2><p>{escape(side)}</p><ul>" + "".join(
            f"<li>{escape(case)}, {escape(label)}: " + ", ".join(
                f'<a href="{escape(href)}">{escape(text)}</a>' if href else escape(text) for text, href in seeds)
            + "</li>" for case, label, seeds in overlays.methods) + "</ul>"
    if fronts:
        html_table += f"<h2>Best at each speed</h2><p>{escape(pareto)}</p>" + "".join(
            f"<h3>{escape(case)}</h3>" + rows.to_html(index=False, border=0, classes="table") for case, rows in fronts)
    page = (f"<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'><title>{escape(title)}</title><style>"
            "body{font-family:system-ui,sans-serif;margin:2em;max-width:1400px}img{max-width:100%}"
            "table{border-collapse:collapse;font-size:13px}td,th{padding:3px 8px;border-bottom:1px solid #ddd;"
            "text-align:left}</style></head><body>"
            f"<h1>{escape(title)}</h1><p>{escape(intro)}</p>{notes}{html_table}{images}"
            f"<p><a href='{escape(results)}'>results.csv</a> · one folder per run under <code>runs/</code></p>"
            "</body></html>")
    written["html"] = write_text_atomic(folder / "report.html", page)
    return written
