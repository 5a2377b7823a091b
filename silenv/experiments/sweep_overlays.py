"""A sweep report's overlay pages: its runs overlaid as ``silenv report`` overlays them, written beside the
report under ``overlays/`` (see :func:`write_overlays`).

Two kinds, both :func:`silenv.output.compare_runs.overlay_page`:

- **a row's seeds** (``overlays/row-<n>.html``, linked from the row's runs as ``overlay``): where the seeds
  track the same motion (a capture, a scripted sequence, noise drawn per seed); a random motion's seed
  draws the motion, so its rows are not overlaid, and the report says so once;
- **methods side by side** (``overlays/methods-<n>.html``): per motion, per value of the varied settings
  other than the method (the budget, the cameras, ...) and per seed, every method's run of that motion.

The pages share one plotly.js (``overlays/plotly.min.js``) instead of inlining 4.6 MB each, and link the
runs' videos where they are, so the sweep's folder copied whole still opens offline; a page alone does not.
A report writes at most :data:`MAX_PAGES` pages of at most :data:`MAX_RUNS` runs each, and says what it left
out.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from urllib.parse import quote

import pandas as pd

from silenv.core.exceptions import InputError
from silenv.output.compare_runs import DIFFERENT_MOTIONS, overlay_page
from silenv.output.interactive import PLOTLY_FILE, RUN_COLOURS, write_plotly_js

__all__ = ["Overlays", "write_overlays", "clear_overlays", "OVERLAYS"]

OVERLAYS = "overlays"  # the folder, beside the report, that holds the pages
_BY = "silenv's sweep report"
MAX_PAGES = 200  # overlay pages one report writes at most (each reads its runs' files again)
MAX_RUNS = len(RUN_COLOURS)  # runs on one page at most: one colour each

Link = tuple[str, str | None]  # a link's text and address relative to the report, None where there is no page


@dataclass
class Overlays:
    """What :func:`write_overlays` wrote: per row of the sweep table the address of its seeds' overlay (or
    None), the methods-side-by-side pages as (motion, settings, per seed a link), and what it could not
    write and why."""

    rows: list[str | None]
    methods: list[tuple[str, str, list[Link]]] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)


def _relative(page: Path, report: Path) -> str:
    return quote(Path(os.path.relpath(page, report)).as_posix())


class _Writer:
    """Writes pages into ``report/overlays`` (plotly.js beside the first), at most :data:`MAX_PAGES`, each of
    at most :data:`MAX_RUNS` runs; keeps what it refused and left out, and why."""

    def __init__(self, report: Path) -> None:
        self.report, self.folder = report, report / OVERLAYS
        self.written = 0
        self.refused: list[str] = []
        self.crowded = self.over = 0

    def page(self, name: str, folders: Sequence[Path]) -> str | None:
        if len(folders) > MAX_RUNS:
            self.crowded += 1
            return None
        if self.written >= MAX_PAGES:
            self.over += 1
            return None
        self.folder.mkdir(exist_ok=True)
        try:
            page = overlay_page(folders, self.folder / name, PLOTLY_FILE, _BY)
        except InputError as exc:
            self.refused.append(str(exc))
            return None
        if not self.written:
            write_plotly_js(self.folder)
        self.written += 1
        return _relative(page, self.report)

    def left_out(self, what: str) -> list[str]:
        """Notes of the pages of ``what`` not written since the last call, and why; resets the counts."""
        notes = []
        if self.crowded:
            notes.append(f"{what}: {self.crowded} not written, each of more than {MAX_RUNS} runs (one colour per run)")
        if self.over:
            notes.append(f"{what}: {self.over} not written, past the report's {MAX_PAGES} overlay pages")
        self.crowded = self.over = 0
        return notes


def clear_overlays(folder: Path) -> list[Path]:
    """Remove the pages (and plotly.js) of an earlier report from its ``overlays`` ``folder`` (and the folder,
    left empty), which a new report may not write again: the files removed."""
    if not folder.is_dir():
        return []
    stale = [p for p in [*folder.glob("*.html"), folder / PLOTLY_FILE] if p.is_file()]
    for path in stale:
        path.unlink()
    if not any(folder.iterdir()):
        folder.rmdir()
    return stale


def write_overlays(frame: pd.DataFrame, table: pd.DataFrame, settings: Sequence[tuple[str, str]], report: Path,
                   text: Callable[[Any], str] = str) -> Overlays:
    """Write the overlay pages of a sweep into ``report/overlays`` (see the module docstring), replacing an
    earlier report's.

    ``frame``: the runs, as :func:`silenv.experiments.sweep_report.load_table` reads them; ``table``: its
    :func:`~silenv.experiments.sweep_report.summary_table` (``attrs["runs"]``: each row's (seed, run folder)
    pairs); ``settings``: the varied settings that are not the method, as (name, title) (``config.<name>``
    columns of ``frame``); ``text``: a setting's value (and a seed) as the pages' list shows it.
    """
    clear_overlays(report / OVERLAYS)
    runs_root: Path = frame.attrs["folder"] / "runs"
    found = {d for d in frame["run_dir"].astype(str) if (runs_root / d / "metrics.csv").is_file()}
    if not found:
        return Overlays([None] * len(table), notes=[
            f"overlays: no run folders under {runs_root} next to this table, so no runs are overlaid"])
    writer = _Writer(report)
    rows: list[str | None] = []
    for n, runs in enumerate(table.attrs["runs"], 1):
        folders = [runs_root / d for _, d in runs if d in found]
        rows.append(writer.page(f"row-{n}.html", folders) if len(folders) > 1 else None)
    out = Overlays(rows)
    refused_rows, writer.refused = writer.refused, []
    row_notes = writer.left_out("overlays of a row's seeds")
    count = 0
    groups = frame.groupby(["case", *(f"config.{name}" for name, _ in settings)], sort=False, dropna=False)
    for values, part in groups:
        values = values if isinstance(values, tuple) else (values,)
        label = ", ".join(f"{title} {text(v)}" for (_, title), v in zip(settings, values[1:], strict=True)) \
            or "all runs"
        links: list[Link] = []
        for seed, runs in part.groupby("config.seed", sort=True):
            folders = [runs_root / d for d in runs["run_dir"].astype(str) if d in found]
            if len(folders) < 2:
                continue
            count += 1
            links.append((f"seed {text(seed)}", writer.page(f"methods-{count}.html", folders)))
        if links:
            out.methods.append((str(values[0]), label, links))
    if refused_rows:
        why = ("their seeds track different motions (a random motion's seed draws the motion)"
               if all(m.startswith(DIFFERENT_MOTIONS) for m in refused_rows) else refused_rows[0])
        side = "; 'Methods side by side' overlays the methods on one seed's motion" if out.methods else ""
        out.notes.append(f"overlays of a row's seeds: {len(refused_rows)} of the {len(table)} rows are not "
                         f"overlaid: {why}{side}")
    out.notes += row_notes
    if writer.refused:
        out.notes.append(f"methods side by side: {len(writer.refused)} pages not written, because {writer.refused[0]}")
    out.notes += writer.left_out("methods side by side pages")
    return out
