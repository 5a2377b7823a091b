"""Comparative experiments: a grid of runs from one YAML file, run in parallel, resumable, one table.

A sweep file (YAML or JSON) holds::

    name: optimisers on real motion        # a title for the report
    base: {resolution: 80x60, frames: 25}   # run settings (RunConfig fields) shared by every run
    grid:                                   # every combination of these values is run
      optimizer: [hierarchical-greedy, cma-es]          # a setting: its values
      motion:                                           # any other key: each value is a group of settings
        - {label: hand grab, scene: hand, sequence: "leap:$SILENV_DATA/hand/leap_grab.json"}
        - {scene: body, sequence: walk}
      renders_per_frame: [75, 150]
    seeds: 3                                # seeds 0, 1, 2 (or a list of seeds)

``$VAR`` and ``${VAR}`` in strings are expanded from the environment; ``SILENV_DATA`` defaults to the
shared data folder beside the repository (:func:`silenv.data.data_root`). Relative file paths are taken
from the sweep file's folder. Every run gets the same frames, start poses and seeds for each value of
the other axes, so optimisers are compared on equal terms.

The sweep folder holds ``results.jsonl`` (one finished run per line, appended and flushed to disk as each
run ends: the record a sweep resumes from), ``results.csv`` (the table: one row per run of the current
grid, every axis label, setting and headline metric), ``runs/<run_id>/`` (each run's ``metrics.csv``,
``summary.json`` and ``report.html``) and ``sweep.json`` (the expanded grid). Run again into the same
folder, a sweep runs only what is missing: a run killed mid-way is lost and run again, a finished one
is never repeated. A run whose settings cannot work (an optimiser refusing its budget) is recorded with
``status`` ``failed`` and its message, and not retried.

Runs execute on a local process pool (``workers``; each worker makes its own renderers, and numba's
threads are shared out between workers) or on Ray (``ray="auto"`` for a running cluster, an address,
or ``"local"`` to start one here), giving the same table.
"""

from __future__ import annotations

import concurrent.futures as cf
import csv
import hashlib
import itertools
import json
import multiprocessing
import os
import re
import time
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from tqdm.auto import tqdm

from silenv.data import data_root
from silenv.exceptions import InputError, OptionError, SilenvError
from silenv.output import atomic_path, write_text_atomic
from silenv.run import RunConfig
from silenv.sequences import recording

__all__ = ["Sweep", "RunSpec", "load_sweep", "run_sweep", "read_results", "results_table", "run_one",
           "TABLE_METRICS"]

# the headline metrics of a run kept in the table, in this order (see silenv.glossary.SUMMARY_KEYS)
TABLE_METRICS = (
    "mean_moving_dof_error_deg", "mean_dof_error_deg", "median_dof_error_deg", "max_dof_error_deg",
    "mean_translation_error_mm", "mean_joint_error_mm", "max_joint_error_mm", "frames_under_5deg",
    "frames_under_10deg", "frames_under_20mm", "frames_under_50mm", "mean_iou", "min_iou", "lost_frames",
    "tracking_loss_rate", "losses", "recovered_losses", "mean_frames_to_reacquire", "mean_pixel_error",
    "mean_renders_used", "frames", "frames_per_second", "wall_seconds",
)
_SWEEP_KEYS = {"name", "base", "grid", "seeds"}
_VAR = re.compile(r"\$(\w+|\{\w+\})")


@dataclass(frozen=True)
class RunSpec:
    """One run of a sweep: its id (a hash of its settings), the label of each axis, and its settings."""

    run_id: str
    labels: dict[str, str]
    config: RunConfig


@dataclass(frozen=True)
class Sweep:
    """An expanded sweep: its name, axis names (``seed`` last) and runs in grid order."""

    name: str
    axes: list[str]
    runs: list[RunSpec]


def _expand(value: Any, folder: Path, where: str) -> Any:
    """Environment variables expanded in every string of ``value``; unknown ones are an error."""
    if isinstance(value, str):
        def sub(match: re.Match[str]) -> str:
            var = match.group(1).strip("{}")
            if var in os.environ:
                return os.environ[var]
            if var == "SILENV_DATA" and (root := data_root()) is not None:
                return str(root)
            raise OptionError(f"{where}: ${var} is not set in the environment; set it or write the path out")
        return _VAR.sub(sub, value)
    if isinstance(value, Mapping):
        return {k: _expand(v, folder, f"{where}.{k}") for k, v in value.items()}
    if isinstance(value, list):
        return [_expand(v, folder, where) for v in value]
    return value


def _anchor_paths(settings: dict[str, Any], folder: Path) -> dict[str, Any]:
    """Relative file paths (scene, cameras, a recording, a policy) taken from the sweep file's folder when they
    exist there."""
    out = dict(settings)
    for name in ("scene", "cameras"):
        value = out.get(name)
        if isinstance(value, str) and not Path(value).is_absolute() and (folder / value).is_file():
            out[name] = str((folder / value).resolve())
    optimizer = out.get("optimizer")
    if isinstance(optimizer, str) and optimizer.startswith("sb3:") and not Path(optimizer[4:]).is_absolute() \
            and (folder / optimizer[4:]).is_dir():
        out["optimizer"] = f"sb3:{(folder / optimizer[4:]).resolve()}"
    sequence = out.get("sequence")
    if isinstance(sequence, str) and ":" in sequence:
        kind, _, path = sequence.partition(":")
        if path and not Path(path).is_absolute() and (folder / path).is_file():
            out["sequence"] = f"{kind}:{(folder / path).resolve()}"
    return out


def _label(value: Any) -> str:
    if isinstance(value, Mapping):
        if "label" in value:
            return str(value["label"])
        return ", ".join(f"{k}={_label(v)}" for k, v in value.items())
    if isinstance(value, str) and value.startswith("sb3:"):
        return f"sb3:{Path(value[4:]).name}"  # a policy: its folder's name
    if isinstance(value, str) and (source := recording(value)) is not None:
        return f"{source[0]}:{Path(source[1]).stem}"  # a recording: its file's name says enough
    if isinstance(value, list):
        return ",".join(_label(v) for v in value)
    return "null" if value is None else str(value)


def run_id(config: RunConfig) -> str:
    """A run's identity: a hash of every setting, so a resumed sweep recognises the runs it has done."""
    return hashlib.sha1(json.dumps(config.to_dict(), sort_keys=True).encode()).hexdigest()[:16]


def load_sweep(path: str | Path) -> Sweep:
    """Read and expand a sweep file; every run's settings are checked here, before any run starts."""
    import yaml

    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except OSError as exc:
        raise InputError(f"cannot read the sweep file {path}: {exc.strerror or exc}") from None
    except yaml.YAMLError as exc:
        raise InputError(f"{path} is not valid YAML: {exc}") from None
    return sweep_from_dict(data, path.parent, str(path))


def sweep_from_dict(data: Any, folder: Path = Path("."), where: str = "sweep") -> Sweep:
    """A sweep from data (as read from its file); ``folder`` anchors relative paths."""
    if not isinstance(data, Mapping):
        raise InputError(f"{where} must hold a mapping with 'grid' (and optionally 'name', 'base', 'seeds')")
    unknown = sorted(set(data) - _SWEEP_KEYS)
    if unknown:
        raise InputError(f"{where}: unknown key(s) {unknown}; a sweep has {sorted(_SWEEP_KEYS)}")
    data = _expand(dict(data), folder, where)
    base = data.get("base") or {}
    grid = data.get("grid") or {}
    if not isinstance(base, Mapping):
        raise InputError(f"{where}: 'base' must be a mapping of run settings")
    if not isinstance(grid, Mapping) or not all(isinstance(v, list) and v for v in grid.values()):
        raise InputError(f"{where}: 'grid' must map each axis to a non-empty list of values")
    seeds = data.get("seeds", 1)
    if isinstance(seeds, bool) or not (isinstance(seeds, int) and seeds >= 1 or isinstance(seeds, list) and seeds):
        raise InputError(f"{where}: 'seeds' must be a count of at least 1 or a list of seeds, got {seeds!r}")
    seed_list = list(range(seeds)) if isinstance(seeds, int) else list(seeds)
    if "seed" in grid or "seed" in base:
        raise InputError(f"{where}: give seeds with 'seeds', not as a setting")
    fields = set(RunConfig.fields())
    for axis, values in grid.items():
        if axis not in fields and not all(isinstance(v, Mapping) for v in values):
            raise InputError(f"{where}: axis {axis!r} is not a run setting, so each of its values must be a group of "
                             f"settings such as {{scene: hand, sequence: flexion}}; the settings are: "
                             f"{', '.join(sorted(fields))}")
    axes = [*grid, "seed"]
    runs: list[RunSpec] = []
    seen: set[str] = set()
    for combo in itertools.product(*grid.values(), seed_list):
        settings: dict[str, Any] = dict(base)
        labels: dict[str, str] = {}
        for axis, value in zip(axes, combo, strict=True):
            labels[axis] = _label(value)
            if axis in fields or axis == "seed":
                settings[axis] = value
            else:
                settings.update({k: v for k, v in value.items() if k != "label"})
        try:
            config = RunConfig.from_dict(_anchor_paths(settings, folder))
        except SilenvError as exc:
            raise OptionError(f"{where}: the run {labels} is not valid: {exc}") from None
        rid = run_id(config)
        if rid in seen:
            raise InputError(f"{where}: two values of the grid give the same run {labels}; remove the repetition")
        seen.add(rid)
        runs.append(RunSpec(rid, labels, config))
    return Sweep(str(data.get("name") or where), axes, runs)


# --- one run ------------------------------------------------------------------------------------------
def run_one(spec: dict[str, Any], folder: str) -> dict[str, Any]:
    """Run one sweep run (``spec``: run_id, labels, config as data) and write its files under ``folder``.

    Returns its row for ``results.jsonl``. Made for worker processes: it builds its own renderers.
    """
    from silenv.report import write_report
    from silenv.run import build

    row: dict[str, Any] = {"run_id": spec["run_id"], "labels": spec["labels"], "config": spec["config"]}
    t0 = time.perf_counter()
    try:
        run = build(RunConfig.from_dict(spec["config"]))
        result = run.track()
    except SilenvError as exc:
        row.update(status="failed", message=str(exc), seconds=time.perf_counter() - t0)
        return row
    write_report(result, run.model, Path(folder) / "runs" / spec["run_id"], video=False, plot=False)
    summary = result.summary()
    row.update(status="done", message="", seconds=time.perf_counter() - t0,
               metrics={k: summary.get(k) for k in TABLE_METRICS if k in summary},
               moving_dofs=summary.get("moving_dofs", []))
    return row


def _worker_init(threads: int) -> None:
    """A pool worker: numba's threads shared out between the workers (read when numba is first imported)."""
    os.environ["NUMBA_NUM_THREADS"] = str(threads)
    os.environ.setdefault("MUJOCO_GL", "egl")


# --- the record --------------------------------------------------------------------------------------
def read_results(folder: str | Path) -> list[dict[str, Any]]:
    """The finished runs recorded in ``folder/results.jsonl``. A last line cut short by a kill (no newline)
    is dropped, and cut from the file so that the next append starts a line of its own."""
    path = Path(folder) / "results.jsonl"
    if not path.exists():
        return []
    raw = path.read_bytes()
    *complete, cut = raw.split(b"\n")
    rows = []
    for number, line in enumerate(complete, 1):
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError:
            raise InputError(f"{path}, line {number}, is damaged (not only a last line cut short); move the file "
                             "away to run the sweep again from the start") from None
    if cut:
        with path.open("r+b") as fh:
            fh.truncate(len(raw) - len(cut))
    return rows


def _append(path: Path, row: dict[str, Any]) -> None:
    with path.open("a") as fh:
        fh.write(json.dumps(row) + "\n")
        fh.flush()
        os.fsync(fh.fileno())


def results_table(sweep: Sweep, rows: Iterable[dict[str, Any]]) -> list[dict[str, Any]]:
    """One flat row per run of ``sweep`` that is recorded, in grid order: status, axis labels, metrics, settings."""
    by_id = {r["run_id"]: r for r in rows}
    table = []
    for spec in sweep.runs:
        row = by_id.get(spec.run_id)
        if row is None:
            continue
        flat: dict[str, Any] = {"run_id": spec.run_id, "status": row["status"], "message": row.get("message", "")}
        flat.update({f"axis.{a}": spec.labels[a] for a in sweep.axes})
        flat.update({k: row.get("metrics", {}).get(k, "") for k in TABLE_METRICS})
        flat["seconds"] = row.get("seconds", "")
        flat["moving_dofs"] = ";".join(row.get("moving_dofs", []))
        for key, value in spec.config.to_dict().items():
            flat[f"config.{key}"] = json.dumps(value) if isinstance(value, (dict, list)) or value is None else value
        table.append(flat)
    return table


def _write_table(sweep: Sweep, rows: list[dict[str, Any]], folder: Path) -> Path:
    table = results_table(sweep, rows)
    path = folder / "results.csv"
    with atomic_path(path) as temp, temp.open("w", newline="") as fh:
        if table:
            writer = csv.DictWriter(fh, fieldnames=list(table[0]))
            writer.writeheader()
            writer.writerows(table)
    return path


# --- executors ----------------------------------------------------------------------------------------
def _local(tasks: list[dict[str, Any]], folder: str, workers: int) -> Iterator[dict[str, Any]]:
    if workers == 1:
        for task in tasks:
            yield run_one(task, folder)
        return
    threads = max(1, (os.cpu_count() or 1) // workers)
    ctx = multiprocessing.get_context("spawn")  # a fresh interpreter: no EGL or OpenMP state inherited
    with cf.ProcessPoolExecutor(workers, mp_context=ctx, initializer=_worker_init, initargs=(threads,)) as pool:
        futures = [pool.submit(run_one, task, folder) for task in tasks]
        try:
            for future in cf.as_completed(futures):
                yield future.result()
        finally:
            for future in futures:
                future.cancel()


def _on_ray(tasks: list[dict[str, Any]], folder: str, address: str) -> Iterator[dict[str, Any]]:
    try:
        import ray
    except ImportError:
        raise OptionError("--ray needs Ray: pip install 'silenv[distributed]'") from None
    if not ray.is_initialized():
        ray.init(address=None if address == "local" else address, include_dashboard=False,
                 log_to_driver=False, runtime_env={"env_vars": {"MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}})
    remote = ray.remote(num_cpus=1)(run_one)
    pending = [remote.remote(task, folder) for task in tasks]
    while pending:
        done, pending = ray.wait(pending, num_returns=1)
        yield ray.get(done[0])


def run_sweep(sweep: Sweep, folder: str | Path, workers: int | None = None, ray: str | None = None,
              progress: bool = True, after_each: Callable[[dict[str, Any]], None] | None = None) -> Path:
    """Run the runs of ``sweep`` not yet recorded in ``folder``; returns the path of ``results.csv``.

    ``workers`` (default: the machine's cores) sizes the local process pool; ``ray`` runs on Ray instead
    (see the module docstring). ``after_each`` is called with each finished row, after it is recorded.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
        raise OptionError(f"workers must be a whole number of at least 1, got {workers!r}")
    write_text_atomic(folder / "sweep.json", json.dumps(
        {"name": sweep.name, "axes": sweep.axes,
         "runs": [{"run_id": s.run_id, "labels": s.labels, "config": s.config.to_dict()} for s in sweep.runs]},
        indent=1))
    rows = read_results(folder)
    done = {r["run_id"] for r in rows}
    tasks = [{"run_id": s.run_id, "labels": s.labels, "config": s.config.to_dict()}
             for s in sweep.runs if s.run_id not in done]
    workers = min(workers or os.cpu_count() or 1, max(1, len(tasks)))
    record = folder / "results.jsonl"
    bar = tqdm(total=len(sweep.runs), initial=len(sweep.runs) - len(tasks), desc=f"sweep {sweep.name}",
               unit="run", disable=not progress)
    finished = _on_ray(tasks, str(folder), ray) if ray else _local(tasks, str(folder), workers)
    try:
        for row in finished:
            _append(record, row)
            rows.append(row)
            bar.update(1)
            bar.set_postfix_str(f"last: {row['status']}")
            if after_each is not None:
                after_each(row)
    finally:
        bar.close()
        _write_table(sweep, rows, folder)
    return folder / "results.csv"
