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
from silenv.output.interactive import PLOTLY_FILE, write_plotly_js

__all__ = ["Overlays", "write_overlays", "OVERLAYS"]

OVERLAYS = "overlays"  # the folder, beside the report, that holds the pages
_BY = "silenv compare (the sweep's report)"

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
    """Writes pages into ``report/overlays``, plotly.js before the first of them; counts refusals."""

    def __init__(self, report: Path) -> None:
        self.report, self.folder = report, report / OVERLAYS
        self.folder.mkdir(exist_ok=True)
        for stale in self.folder.glob("*.html"):  # pages of an earlier table that this one may not have
            stale.unlink()
        self.shared = False
        self.refused: list[str] = []

    def page(self, name: str, folders: Sequence[Path]) -> str | None:
        try:
            page = overlay_page(folders, self.folder / name, PLOTLY_FILE, _BY)
        except InputError as exc:
            self.refused.append(str(exc))
            return None
        if not self.shared:
            write_plotly_js(self.folder)
            self.shared = True
        return _relative(page, self.report)


def write_overlays(frame: pd.DataFrame, table: pd.DataFrame, settings: Sequence[tuple[str, str]], report: Path,
                   text: Callable[[Any], str] = str) -> Overlays:
    """Write the overlay pages of a sweep into ``report/overlays`` (see the module docstring).

    ``frame``: the runs, as :func:`silenv.experiments.sweep_report.load_table` reads them; ``table``: its
    :func:`~silenv.experiments.sweep_report.summary_table` (``attrs["runs"]``: each row's (seed, run folder)
    pairs); ``settings``: the varied settings that are not the method, as (name, title) (``config.<name>``
    columns of ``frame``); ``text``: a setting's value as the pages' list shows it.
    """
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
    if writer.refused:
        why = ("their seeds track different motions (a random motion's seed draws the motion)"
               if all(m.startswith(DIFFERENT_MOTIONS) for m in writer.refused) else writer.refused[0])
        out.notes.append(f"overlays of a row's seeds: {len(writer.refused)} of the {len(table)} rows are not "
                         f"overlaid: {why}; 'Methods side by side' overlays the methods on one seed's motion")
    writer.refused = []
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
            links.append((f"seed {seed}", writer.page(f"methods-{count}.html", folders)))
        if links:
            out.methods.append((str(values[0]), label, links))
    if writer.refused:
        out.notes.append(f"methods side by side: {len(writer.refused)} pages not written, because {writer.refused[0]}")
    return out
