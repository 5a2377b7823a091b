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
shared data folder beside the repository (:func:`silenv.core.data.data_root`). Relative file paths are taken
from the sweep file's folder. Every run gets the same frames, start poses and seeds for each value of
the other axes, so optimisers are compared on equal terms.

The sweep folder holds ``results.jsonl`` (one finished run per line, appended and flushed to disk as each run
ends: the record a sweep resumes from), ``results.csv`` (the table: one row per run of the current grid, every
axis label, setting and headline metric, and ``label.method`` and ``label.motion``, the labels the grid gave the
run's method and motion, which the report shows in place of the settings: see :class:`RunSpec`),
``runs/<run_dir>/`` (each run's ``metrics.csv``, ``summary.json`` and ``report.html``; the folder is named by
:func:`run_folder`) and ``sweep.json`` (the expanded grid). A run's identity is its ``run_id``, a hash of its
settings; a sweep folder written before runs had readable folder names keeps its runs under ``runs/<run_id>/``.
Run again into the same folder, a sweep runs only what is missing: a run killed mid-way is lost and run again, a
finished one is repeated only where a file it read has changed since (:func:`run_inputs`: a network or policy
trained again into its folder, an edited scene, recording or real input; each row keeps their digest). A run
that fails (an optimiser refusing its budget, an error in a library) is recorded with ``status`` ``failed`` and
its message, and the sweep goes on; ``retry_failed`` (``--retry-failed``) runs the failed ones again. One sweep
at a time writes into a folder.

Runs execute on a local process pool (``workers``; each worker makes its own renderers, and numba's
threads are shared out between workers) or on Ray (``ray="auto"`` for a running cluster, an address,
or ``"local"`` to start one here), giving the same table.
"""

from __future__ import annotations

import csv
import fcntl
import functools
import hashlib
import itertools
import json
import math
import os
import re
import shutil
import socket
import threading
import time
import warnings
from collections import Counter
from collections.abc import Callable, Iterable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import cv2
import yaml
from tqdm.auto import tqdm

import silenv.optimizers as optimizers
from silenv.core import limits
from silenv.core.checks import is_whole
from silenv.core.data import data_root
from silenv.core.exceptions import InputError, OptionError, OutputError, SilenvError, SilenvWarning, WorkerError
from silenv.core.threads import THREADS_ENV, available_cores, share_cores
from silenv.core.workers import WorkerPool
from silenv.input.masks import MaskFolderSequence
from silenv.input.real import real_input
from silenv.input.sequences import BUILTIN, available_sequences, recording
from silenv.input.stored import calibration_file, folder_entries, image_files
from silenv.model.scene import load_scene, scene_files
from silenv.output.files import atomic_path, to_json, write_text_atomic
from silenv.output.report import write_report
from silenv.tracking.build import build
from silenv.tracking.config import GUESS_SETTINGS, RunConfig, absolute_path, guess_plugin, names_file, run_view
from silenv.tracking.tracker import RunView, tracker_plugin

__all__ = ["Sweep", "RunSpec", "load_sweep", "run_sweep", "read_results", "results_table", "run_one",
           "run_folder", "run_inputs", "input_digest", "current_rows", "TABLE_METRICS"]

# the headline metrics of a run kept in the table, in this order (see silenv.output.glossary.SUMMARY_KEYS)
TABLE_METRICS = (
    "mean_moving_dof_error_deg", "mean_dof_error_deg", "median_dof_error_deg", "max_dof_error_deg",
    "mean_translation_error_mm", "mean_joint_error_mm", "max_joint_error_mm", "frames_under_5deg",
    "frames_under_10deg", "frames_under_20mm", "frames_under_50mm", "mean_iou", "min_iou", "lost_frames",
    "tracking_loss_rate", "losses", "recovered_losses", "mean_frames_to_reacquire", "mean_pixel_error",
    "mean_renders_used", "frames", "frames_per_second", "wall_seconds", "init_iou", "init_renders",
    "recovery_attempts", "recovery_successes", "frozen_share",
)
_SWEEP_KEYS = {"name", "base", "grid", "seeds"}
MAX_RUNS = 10_000  # a larger grid is almost surely a mistake (a sweep of 10,000 runs takes hours here)
MAX_FILE_BYTES = 1 << 20  # a sweep file is a few lines of settings
MAX_VALUES = 100_000  # values a sweep file may expand to, its YAML aliases followed
_VAR = re.compile(r"\$(\w+|\{\w+\})")
MAX_FOLDER_CHARS = 80  # a run folder's name, short hash included
_PART_CHARS = 24  # each setting in a run folder's name, so that a long file name does not crowd out the seed
_SHORT_HASH = 8  # hex digits of the run's id in its folder's name
_NOT_IN_SLUG = re.compile(r"[^a-z0-9._-]+")


# what a labelled grid value names in the sweep's report, by the settings it sets: a run's method or its motion
NAMED_BY = {"method": ("optimizer", "preset", "optimizer_options"), "motion": ("scene", "sequence")}


@dataclass(frozen=True)
class RunSpec:
    """One run of a sweep: its id (a hash of its settings), the label of each axis, its settings, the name
    of its folder under ``runs/`` (:func:`run_folder`) and ``named``: the labels the grid gave its method and
    its motion (``{"method": ..., "motion": ...}``, each only where a grid value with a ``label`` sets one of
    that role's settings in :data:`NAMED_BY`; several such axes' labels joined by `` + ``), which
    the report shows in place of the settings (followed by them where one label stands for several); ``inputs``:
    the digest of the files it reads as they are now (:func:`input_digest`; None: it reads none)."""

    run_id: str
    labels: dict[str, str]
    config: RunConfig
    run_dir: str
    named: dict[str, str] = field(default_factory=dict)
    inputs: str | None = None


@dataclass(frozen=True)
class Sweep:
    """An expanded sweep: its name, axis names (``seed`` last) and runs in grid order."""

    name: str
    axes: list[str]
    runs: list[RunSpec]
    # the files (and their hashes) each of its runs' input digests stands for, as it loaded: kept in its folder
    # (INPUTS) to say which ones changed when a run's record no longer holds
    input_files: dict[str, dict[str, str]] = field(default_factory=dict, repr=False, compare=False)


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


def _run_words(labels: Mapping[str, str]) -> str:
    """A run in messages, by its axes' labels: ``optimizer hierarchical-greedy; sequence flexon; seed 1``."""
    return "; ".join(f"{axis} {label}" for axis, label in labels.items())


def _is_relative_folder(text: str, folder: Path, plugin: object) -> bool:
    """Whether a plug-in's ``text`` is a relative folder to take from ``folder``: any relative path, except a
    name the plug-in ships (its ``shipped()``, e.g. ``learned:hand-recovery``) with no folder of that name there."""
    if not text.strip() or Path(text).is_absolute():
        return False
    shipped = getattr(plugin, "shipped", None)
    return not (callable(shipped) and text in shipped() and not (folder / text).exists())


def _refuse_hidden_name(text: str, plugin: object, setting: str) -> None:
    """InputError where a setting names a network the plug-in ships (no folder of that name beside the sweep
    file) while the working folder holds one of that name, which the run would take instead."""
    shipped = getattr(plugin, "shipped", None)
    if callable(shipped) and text in shipped() and Path(text).exists():
        raise InputError(f"{setting} names the shipped network {text}, but the working folder holds "
                         f"{Path(text).absolute()}, which a run would take instead: run the sweep from another "
                         f"folder, or rename that one (a folder {text} beside the sweep file is taken from there)")


def _anchor_paths(settings: dict[str, Any], folder: Path) -> dict[str, Any]:
    """Relative paths taken from the sweep file's folder: a recording's and real input's (not a camera index),
    and a tracker plug-in's folder (``sb3:``, ``learned:``) and a learned guess's (``init_guess``,
    ``recovery_guess``: ``KIND:FOLDER``) always, but for the name of a network the plug-in ships with no folder
    of that name there; a scene's and cameras' file (:func:`~silenv.tracking.config.names_file`; else they are
    names). A link in a path's last part is kept (:func:`~silenv.tracking.config.absolute_path`): re-pointed, the
    run is the same and its files' contents differ."""
    out = dict(settings)
    for name in ("scene", "cameras"):
        value = out.get(name)
        if isinstance(value, str) and names_file(name, value) and not Path(value).is_absolute():
            out[name] = absolute_path(folder / value)
    optimizer = out.get("optimizer")
    if isinstance(optimizer, str) and (plugin := tracker_plugin(optimizer)) is not None:
        named, rest = plugin.split(optimizer)
        if _is_relative_folder(named, folder, plugin):
            out["optimizer"] = f"{optimizer.partition(':')[0]}:{absolute_path(folder / named)}{rest}"
        else:
            _refuse_hidden_name(named, plugin, "optimizer")
    for name in GUESS_SETTINGS:
        plugin, kind, path = guess_plugin(value if isinstance(value := out.get(name), str) else None)
        if plugin is not None and _is_relative_folder(path, folder, plugin):
            out[name] = f"{kind}:{absolute_path(folder / path)}"
        elif plugin is not None:
            _refuse_hidden_name(path, plugin, name)
    sequence = out.get("sequence")
    source = (recording(sequence) or real_input(sequence)) if isinstance(sequence, str) else None
    if source is not None and source[1].strip() and not Path(source[1]).is_absolute() and not source[1].isdigit():
        out["sequence"] = f"{source[0]}:{absolute_path(folder / source[1])}"
    return out


def short_label(text: str) -> str:
    """A setting as a label: a recording (``bvh:FILE``) by its file's name, a tracker plug-in (``sb3:FOLDER``,
    ``learned:FOLDER@SEARCH``) by its folder's (and what follows it); anything else as it is."""
    plugin = tracker_plugin(text)
    if plugin is not None:
        named, rest = plugin.split(text)
        return f"{text.partition(':')[0]}:{Path(named).name}{rest}"
    source = recording(text) or real_input(text)
    return f"{source[0]}:{Path(source[1]).stem}" if source is not None else text


def _label(value: Any) -> str:
    if isinstance(value, Mapping):
        if "label" in value:
            return str(value["label"])
        return ", ".join(f"{k}={_label(v)}" for k, v in value.items())
    if isinstance(value, str):
        return short_label(value)
    if isinstance(value, list):
        return ",".join(_label(v) for v in value)
    return "null" if value is None else str(value)


INPUTS = "inputs"  # the sweep folder's folder of the files each input digest stands for (<digest>.json)
# settings added since the sweep format settled, which count in a run's identity only when set: runs of a sweep
# written before them keep their ids, so the sweep resumes instead of running again
_LATER_SETTINGS = ("init_guess", "recovery_guess")


def run_inputs(config: RunConfig, known: dict[Any, Any] | None = None) -> list[Path]:
    """The files a run reads besides its settings, whose contents make its results: the network's or policy's
    files of a tracker plug-in or a learned guess (their ``inputs``), a scene or calibration file, a recording,
    real input (a folder of masks: the files in it and in its camera folders, hidden ones left out; not a live
    camera). A scene file counts with the files it names in turn (a description's MJCF, an MJCF's includes,
    meshes and textures: :func:`~silenv.model.scene.scene_files`); a scene named from the package (``hand``,
    ``body``) does not: it changes only with silenv's version. ``known`` caches folder listings and scene files
    for the runs of one sweep."""
    files: list[Path] = []
    plugin = tracker_plugin(config.optimizer)
    if plugin is not None and callable(inputs := getattr(plugin, "inputs", None)):
        files += inputs(config.optimizer)
    for name in GUESS_SETTINGS:
        guess, _, argument = guess_plugin(getattr(config, name))
        if guess is not None and callable(inputs := getattr(guess, "inputs", None)):
            files += inputs(argument)
    known = {} if known is None else known
    if names_file("scene", config.scene):
        if ("scene", config.scene) not in known:
            known["scene", config.scene] = scene_files(config.scene)
        files += known["scene", config.scene]
    cameras = config.cameras
    if isinstance(cameras, str) and names_file("cameras", cameras) and Path(cameras).is_file():
        files.append(Path(cameras))
    source = recording(config.sequence) or real_input(config.sequence)
    if source is not None and source[1].strip() and not (source[0] == "video" and source[1].isdigit()):
        path = Path(source[1])
        if not path.is_dir():
            files.append(path)
        else:
            if ("folder", path) not in known:
                known["folder", path] = _folder_files(path)
            files += known["folder", path]
    return files


def _folder_files(folder: Path) -> list[Path]:
    """What the mask reader reads of a folder: the images and the calibration file in it and in each camera
    folder (one level down), hidden ones left out; [] where it cannot be listed (the run then fails on its own,
    saying why)."""
    try:
        folders = [folder, *(d for d in folder_entries(folder) if d.is_dir())]
        return [f for d in folders for f in (*image_files(d), *filter(None, [calibration_file(d)]))]
    except SilenvError:
        return []


def input_digest(config: RunConfig, known: dict[Any, Any] | None = None) -> str | None:
    """A hash of the names and contents of :func:`run_inputs` (a file that is not there counts as such; one that
    cannot be read is refused: :func:`_file_hash`); None for a run that reads none. ``known`` caches each file's
    hash and each folder's listing for the runs of one sweep."""
    known = {} if known is None else known
    return _digest(run_inputs(config, known), known)


def _digest(files: list[Path], known: dict[Any, Any]) -> str | None:
    """:func:`input_digest` of the files a run reads, their hashes cached in ``known``."""
    if not files:
        return None
    digest = hashlib.sha1()
    for path in files:
        if path not in known:
            known[path] = _file_hash(path)
        digest.update(f"{path.name}\0{known[path]}\0".encode())
    return digest.hexdigest()[:16]


def _file_hash(path: Path) -> str:
    """The SHA-1 of a file's contents; ``absent`` for a file that does not exist (the run then fails, saying so).
    InputError for one that cannot be read or is not a regular file (a pipe would block): the sweep stops before
    any run, keeping what it recorded."""
    if not path.exists():
        return "absent"
    if not path.is_file():
        raise InputError(f"{path} is not a regular file, and a run reads it; give a file")
    try:
        with path.open("rb") as fh:
            digest = hashlib.sha1()
            while chunk := fh.read(1 << 20):
                digest.update(chunk)
            return digest.hexdigest()
    except OSError as exc:
        raise InputError(f"cannot read {path} ({exc.strerror or type(exc).__name__}), and a run reads it; make it "
                         "readable") from None


def run_id(config: RunConfig) -> str:
    """A run's identity: a hash of every setting, so a resumed sweep recognises the runs it has done."""
    settings = {k: v for k, v in config.to_dict().items() if not (k in _LATER_SETTINGS and v is None)}
    return hashlib.sha1(json.dumps(settings, sort_keys=True).encode()).hexdigest()[:16]


def _slug(text: str, limit: int) -> str:
    """``text`` lowercased, each run of characters other than ``a-z0-9._-`` made one ``-``, at most ``limit``
    characters, without ``-``, ``.`` or ``_`` at either end (a name that cannot start with a dot)."""
    return _NOT_IN_SLUG.sub("-", text.lower())[:limit].strip("-._")


def run_folder(config: RunConfig, rid: str) -> str:
    """The name of a run's folder under ``runs/``: ``<method>-<budget>-<scene>-<sequence>-seed<N>-<hash>``.

    The method is the optimiser and its preset, the budget the renders per frame, the scene a file's name
    without its folder and extension, a recording by its file's name; each of these is slugified (lowercase
    ``a-z0-9._-``) and cut to 24 characters, and together cut to what leaves ``seed<N>-<hash>`` whole within
    80 characters. The first 8 hex digits of the run's id (``rid``) tell apart runs that differ only in
    settings the name leaves out (cameras, noise, ...).
    """
    scene = Path(config.scene).stem if config.scene.lower().endswith((".xml", ".json")) else config.scene
    parts = [short_label(config.optimizer), config.preset or "", str(config.renders_per_frame), scene,
             short_label(config.sequence)]
    head = "-".join(filter(None, (_slug(p, _PART_CHARS) for p in parts)))
    tail = f"seed{config.seed}-{rid[:_SHORT_HASH]}"
    return f"{_slug(head, MAX_FOLDER_CHARS - len(tail) - 1)}-{tail}"


def _unique_folders(runs: list[RunSpec]) -> list[RunSpec]:
    """``runs`` with folders that no two share: where two names clash (the same name and short hash, about
    one pair in four billion), those runs take the whole run id as their hash (8 characters more)."""
    count: dict[str, int] = {}
    for spec in runs:
        count[spec.run_dir] = count.get(spec.run_dir, 0) + 1
    return [spec if count[spec.run_dir] == 1 else
            replace(spec, run_dir=f"{spec.run_dir.rpartition('-')[0]}-{spec.run_id}") for spec in runs]


def load_sweep(path: str | Path) -> Sweep:
    """Read and expand a sweep file. Checked here, before any run starts: every run's settings, its
    optimiser and options, and that the recordings and policies it reads exist; what only running can tell
    (an optimiser refusing a budget) makes that run ``failed``."""

    class Loader(yaml.SafeLoader):
        """YAML that refuses a key given twice in one mapping (YAML itself keeps the last silently)."""

        def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict[Any, Any]:
            keys = [self.construct_object(k, deep=deep) for k, _ in node.value]
            twice = sorted({str(k) for k in keys if keys.count(k) > 1})
            if twice:
                raise yaml.constructor.ConstructorError(None, None, f"key(s) {twice} given twice", node.start_mark)
            return super().construct_mapping(node, deep=deep)

    path = Path(path)
    try:
        size = path.stat().st_size
        if size > MAX_FILE_BYTES:
            raise InputError(f"the sweep file {path} has {size:,} bytes, more than {MAX_FILE_BYTES:,}: a sweep file is "
                             "a few lines of settings; is it the right file?")
        text = path.read_bytes().decode("utf-8")
    except OSError as exc:
        raise InputError(f"cannot read the sweep file {path}: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise InputError(f"the sweep file {path} is not text (UTF-8): give a YAML or JSON file of settings") from None
    try:
        root = yaml.compose(text, Loader=Loader)
        if root is not None and _expanded_size(root) > MAX_VALUES:
            raise InputError(f"the sweep file {path} expands to more than {MAX_VALUES:,} values (YAML aliases "
                             "repeated within each other?); a sweep file is a few lines of settings")
        data = yaml.load(text, Loader=Loader)  # noqa: S506  a SafeLoader
    except yaml.YAMLError as exc:
        raise InputError(f"{path} is not valid YAML: {exc}") from None
    return sweep_from_dict(data, path.parent, str(path))


def _expanded_size(root: yaml.Node) -> int:
    """How many values a composed YAML document holds once its aliases are expanded (counted per node, once)."""
    sizes: dict[int, int] = {}

    def size(node: yaml.Node) -> int:
        known = sizes.get(id(node))
        if known is not None:
            return known
        sizes[id(node)] = 1  # a node reached again while it is counted: a recursive alias
        if isinstance(node, yaml.MappingNode):
            total = 1 + sum(size(k) + size(v) for k, v in node.value)
        elif isinstance(node, yaml.SequenceNode):
            total = 1 + sum(size(v) for v in node.value)
        else:
            total = 1
        sizes[id(node)] = min(total, MAX_VALUES + 1)
        return sizes[id(node)]

    return size(root)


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
    if not (is_whole(seeds) and seeds >= 1 or isinstance(seeds, list) and seeds):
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
        given = [v["label"] for v in values if isinstance(v, Mapping) and "label" in v]
        bad = [g for g in given if not isinstance(g, (str, int, float)) or isinstance(g, bool) or not str(g).strip()]
        if bad:
            raise InputError(f"{where}: axis {axis!r}: a label is the name the report gives a group of settings, a "
                             f"non-empty text; got {bad[0]!r}")
        repeated = sorted(text for text, n in Counter(map(str, given)).items() if n > 1)
        if repeated:
            raise InputError(f"{where}: axis {axis!r} gives the label {repeated[0]!r} to two groups of settings; give "
                             "each its own (the report names them by it)")
    count = len(seed_list) * math.prod(len(v) for v in grid.values())  # Python integers: never wraps
    if count > MAX_RUNS:
        raise InputError(f"{where}: the grid makes {count:,} runs, more than {MAX_RUNS:,}; sweep fewer values at once")
    axes = [*grid, "seed"]
    runs: list[RunSpec] = []
    seen: set[str] = set()
    for combo in itertools.product(*grid.values(), seed_list):
        settings: dict[str, Any] = dict(base)
        labels: dict[str, str] = {}
        named: dict[str, list[str]] = {role: [] for role in NAMED_BY}
        for axis, value in zip(axes, combo, strict=True):
            labels[axis] = _label(value)
            if axis in fields or axis == "seed":
                settings[axis] = value
            else:
                settings.update({k: v for k, v in value.items() if k != "label"})
                for role, keys in NAMED_BY.items():
                    if "label" in value and any(k in value for k in keys):
                        named[role].append(str(value["label"]))
        try:
            config = RunConfig.from_dict(_anchor_paths(settings, folder))
        except SilenvError as exc:
            raise OptionError(f"{where}: the run ({_run_words(labels)}) is not valid: {exc}") from None
        rid = run_id(config)
        if rid in seen:
            raise InputError(f"{where}: two values of the grid give the same run ({_run_words(labels)}); remove the "
                             "repetition")
        seen.add(rid)
        runs.append(RunSpec(rid, labels, config, run_folder(config, rid),
                            {role: " + ".join(names) for role, names in named.items() if names}))
    runs = _unique_folders(runs)
    _check_runs(runs, where)
    known: dict[Any, Any] = {}  # the files' hashes and folders' listings, once for every run
    input_files: dict[str, dict[str, str]] = {}
    try:
        for n, spec in enumerate(runs):
            files = run_inputs(spec.config, known)
            digest = _digest(files, known)
            runs[n] = replace(spec, inputs=digest)
            if digest is not None and digest not in input_files:
                input_files[digest] = {str(path): known[path] for path in files}
    except InputError as exc:
        raise InputError(f"{where}: {exc}") from None
    return Sweep(str(data.get("name") or where), axes, runs, input_files)


def _check_runs(runs: list[RunSpec], where: str) -> None:
    """What can be checked of the runs without running them: optimisers and their options, that the files they
    read exist and a mask folder holds images the reader can find, and that a network a run names (``learned:``,
    ``sb3:``, a learned guess) was trained on the run's scene, cameras and resolution, where these are known
    before the run (:func:`run_view`)."""
    checked: set[str] = set()
    views: dict[str, RunView | None] = {}
    motions: dict[str, list[str] | None] = {}  # each scene's synthetic motions (None: it does not load)
    masks_read: set[str] = set()  # mask folders whose layout was read

    def seen_by(config: RunConfig) -> tuple[str, RunView | None]:
        """The run's view (worked out once per scene, cameras, resolution and input) and its key."""
        key = json.dumps([config.scene, config.cameras, config.resolution, real_input(config.sequence) is None])
        if key not in views:
            views[key] = run_view(config)
        return key, views[key]

    for spec in runs:
        config, the_run = spec.config, f"{where}: the run ({_run_words(spec.labels)})"
        plugin = tracker_plugin(config.optimizer)
        if plugin is not None:
            seen_key, seen = seen_by(config)
            key = json.dumps([config.optimizer, seen_key])
            if key not in checked:
                try:
                    plugin.check(config.optimizer, seen)
                except SilenvError as exc:
                    raise type(exc)(f"{the_run}: {exc}") from None
        else:
            key = json.dumps([config.optimizer, config.preset, config.optimizer_options], sort_keys=True)
            if key not in checked:
                try:
                    optimizers.make(config.optimizer, config.preset, **config.optimizer_options).close()
                except SilenvError as exc:
                    raise OptionError(f"{the_run}: {exc}") from None
        checked.add(key)
        for name in GUESS_SETTINGS:
            guess, _, argument = guess_plugin(getattr(config, name))
            if guess is not None and hasattr(guess, "check"):
                seen_key, seen = seen_by(config)
                key = json.dumps([name, getattr(config, name), seen_key])
                if key not in checked:
                    try:
                        guess.check(argument, seen)
                    except SilenvError as exc:
                        raise type(exc)(f"{the_run}: {name}: {exc}") from None
                    checked.add(key)
        for name in ("scene", "cameras"):
            value = getattr(config, name)
            if names_file(name, value) and not Path(value).is_file():
                what = "scene" if name == "scene" else "calibration"
                raise InputError(f"{the_run}: the {what} file {value} does not exist (a relative "
                                 "path is taken from the sweep file's folder)")
        synthetic = recording(config.sequence) is None and real_input(config.sequence) is None \
            and config.sequence not in BUILTIN
        if (synthetic or names_file("scene", config.scene)) and config.scene not in motions:
            try:  # a scene file that does not load (a mesh or include gone): refused, no record lost
                motions[config.scene] = available_sequences(load_scene(config.scene))
            except SilenvError as exc:
                if names_file("scene", config.scene):
                    raise InputError(f"{the_run}: {exc}") from None
                motions[config.scene] = None  # a scene name that does not load: the run says why
            except (TypeError, ValueError, KeyError) as exc:  # a description's entry of the wrong kind
                raise InputError(f"{the_run}: the scene {config.scene} does not load: {type(exc).__name__}: "
                                 f"{exc}") from None
        if synthetic:
            known = motions[config.scene]
            if known is not None and config.sequence not in known:
                raise OptionError(f"{the_run}: unknown sequence {config.sequence!r} for scene "
                                  f"{config.scene!r}; available: {', '.join(known)}")
        source = recording(config.sequence)
        if source is not None and not Path(source[1]).is_file():
            problem = f"the recording {source[1]} is not a file" if source[1].strip() else \
                f"sequence {config.sequence!r} names no file; give {source[0]}:FILE"
            raise InputError(f"{the_run}: {problem}")
        real = real_input(config.sequence)
        if real is not None and not real[1].isdigit() and not (real[1].strip() and (
                Path(real[1]).is_dir() if real[0] == "masks" else Path(real[1]).is_file())):
            what = "folder" if real[0] == "masks" else "file"
            if not real[1].strip():
                raise InputError(f"{the_run}: sequence {config.sequence!r} names no {what}; give "
                                 f"{real[0]}:{what.upper()}")
            raise InputError(f"{the_run}: the {real[0]} {what} {real[1]} does not exist")
        if real is not None and real[0] == "masks" and real[1] not in masks_read:
            try:
                MaskFolderSequence.camera_folders(Path(real[1]))  # an empty or unreadable folder: before any run
            except InputError as exc:
                raise InputError(f"{the_run}: {exc}") from None
            masks_read.add(real[1])


# --- one run ------------------------------------------------------------------------------------------
def run_one(spec: dict[str, Any], folder: str) -> dict[str, Any]:
    """Run one sweep run (``spec``: run_id, run_dir, labels, config as data, and the digest of the files it
    reads, ``inputs``) and write its files into ``folder/runs/<run_dir>``; a run that fails removes that folder
    (it held an earlier run's results, which its record no longer gives).

    Returns its row for ``results.jsonl``. Made for worker processes: it builds its own renderers.
    """

    row: dict[str, Any] = {"run_id": spec["run_id"], "run_dir": spec["run_dir"], "labels": spec["labels"],
                           "config": spec["config"]}
    if spec.get("inputs") is not None:  # the digest of the files it reads (input_digest)
        row["inputs"] = spec["inputs"]
    t0 = time.perf_counter()
    try:
        run = build(RunConfig.from_dict(spec["config"]))
        result = run.track()
    except Exception as exc:  # noqa: BLE001  one run's failure (a user's setting, a library's bug) is its row
        message = str(exc) if isinstance(exc, SilenvError) else f"{type(exc).__name__}: {exc}"
        row.update(status="failed", message=message, seconds=time.perf_counter() - t0)
        name = str(spec["run_dir"])
        if name and Path(name).name == name and name not in (".", ".."):  # (one folder under runs/, no other)
            shutil.rmtree(Path(folder) / "runs" / name, ignore_errors=True)  # an earlier record's files
        return row
    if result.interrupted:  # Ctrl-C or SIGTERM: the run is not finished and is not recorded
        raise KeyboardInterrupt
    write_report(result, run.model, Path(folder) / "runs" / spec["run_id"], video=False, plot=False,
                 no_video_reason="sweep runs write no video, to save time; to get one, repeat this run with "
                                 "`silenv track --config summary.json --out DIR` in this folder")
    _move_into_place(Path(folder) / "runs", spec["run_id"], spec["run_dir"])
    summary = result.summary()
    row.update(status="done", message="", seconds=time.perf_counter() - t0,
               metrics={k: summary.get(k) for k in TABLE_METRICS if k in summary},
               moving_dofs=summary.get("moving_dofs", []))
    return json.loads(to_json(row, indent=None))  # as results.jsonl holds it (a missing figure is null)


def _move_into_place(runs: Path, written: str, name: str) -> None:
    """The run's folder ``runs/written``, renamed ``runs/name``; a folder already there (a run ended before
    it was recorded, run again) is replaced."""
    if written == name:
        return
    target = runs / name
    if target.exists():
        shutil.rmtree(target)
    os.replace(runs / written, target)


def _worker_init(threads: int) -> None:
    """A pool worker: its share of the cores for renderers (``SILENV_THREADS``), PyTorch (a policy's network)
    and OpenCV, read before any of them starts its threads; progress bars that hold no semaphore of the
    process group (tqdm's default lock is one, which a worker ended mid-run would leave behind); a warning
    (values clipped to bounds) shown once per worker, not once per run."""
    os.environ[THREADS_ENV] = str(threads)
    for name in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):  # torch, numpy's BLAS
        os.environ[name] = str(threads)
    cv2.setNumThreads(threads)
    tqdm.set_lock(threading.RLock())
    warnings.simplefilter("once", SilenvWarning)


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
            raise InputError(f"{path}, line {number}, is damaged (not only a last line cut short); delete that line "
                             "(its run will run again) and start the sweep again") from None
    if cut:
        with path.open("r+b") as fh:
            fh.truncate(len(raw) - len(cut))
    return rows


def _append(path: Path, row: dict[str, Any]) -> None:
    with path.open("a") as fh:
        fh.write(to_json(row, indent=None) + "\n")
        fh.flush()
        os.fsync(fh.fileno())


def current_rows(sweep: Sweep, rows: Iterable[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Each run's last record among ``rows`` by run id, where the files it read then are those it would read now
    (the digests are the same; a run that reads none has none); a run whose files have changed since has none."""
    latest = {r["run_id"]: r for r in rows}
    return {s.run_id: latest[s.run_id] for s in sweep.runs
            if s.run_id in latest and latest[s.run_id].get("inputs") == s.inputs}


def results_table(sweep: Sweep, rows: Iterable[dict[str, Any]]) -> list[dict[str, Any]]:
    """One flat row per run of ``sweep`` that is recorded, in grid order: its id and folder under ``runs/``,
    status, axis labels, metrics, settings (a run's last record, where it read the files it reads now:
    :func:`current_rows`)."""
    by_id = current_rows(sweep, rows)
    table = []
    for spec in sweep.runs:
        row = by_id.get(spec.run_id)
        if row is None:
            continue
        # a run recorded before runs had readable folder names is in runs/<run_id>
        flat: dict[str, Any] = {"run_id": spec.run_id, "run_dir": row.get("run_dir", spec.run_id),
                                "status": row["status"], "message": row.get("message", "")}
        flat.update({f"axis.{a}": spec.labels[a] for a in sweep.axes})
        flat.update({f"label.{role}": spec.named.get(role, "") for role in NAMED_BY})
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
class _Executor:
    """Where the runs of a sweep run: :meth:`rows` yields each finished run's row as it finishes; :meth:`stop`
    ends the runs still going (they are not recorded, and run again on resume) and returns the rows that
    finished meanwhile."""

    def rows(self) -> Iterator[dict[str, Any]]:
        raise NotImplementedError

    def stop(self) -> list[dict[str, Any]]:
        return []


class _InProcess(_Executor):
    def __init__(self, tasks: list[dict[str, Any]], folder: str):
        self.tasks, self.folder = tasks, folder

    def rows(self) -> Iterator[dict[str, Any]]:
        for task in self.tasks:
            yield run_one(task, self.folder)


class _Local(_Executor):
    """A pool of spawned workers (:class:`~silenv.core.workers.WorkerPool`), each with its share of the cores."""

    def __init__(self, tasks: list[dict[str, Any]], folder: str, workers: int):
        self.tasks = tasks
        self.pool = WorkerPool(functools.partial(run_one, folder=folder), workers, _worker_init,
                               (share_cores(workers),))

    def rows(self) -> Iterator[dict[str, Any]]:
        for _, row in self.pool.map_unordered(self.tasks):
            if isinstance(row, WorkerError):
                raise row
            yield row

    def stop(self) -> list[dict[str, Any]]:
        return [row for _, row in self.pool.stop() if not isinstance(row, WorkerError)]


class _OnRay(_Executor):
    def __init__(self, tasks: list[dict[str, Any]], folder: str, address: str):
        try:
            import ray
        except ImportError:
            raise OptionError("--ray needs Ray: pip install 'silenv[distributed]'") from None
        self.ray, self.started = ray, False
        if not ray.is_initialized():
            if address not in ("local", "auto"):
                _check_reachable(address)
            try:
                ray.init(address=None if address == "local" else address, include_dashboard=False,
                         log_to_driver=False,
                         runtime_env={"env_vars": {"MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}})
            except ConnectionError as exc:
                raise OptionError(f"--ray {address}: no Ray cluster to connect to ({exc}); start one (ray start "
                                  "--head) or use --ray local") from None
            self.started = True
        remote = ray.remote(num_cpus=1)(run_one)
        self.pending = [remote.remote(task, folder) for task in tasks]

    def rows(self) -> Iterator[dict[str, Any]]:
        while self.pending:
            done, self.pending = self.ray.wait(self.pending, num_returns=1)
            yield self.ray.get(done[0])

    def stop(self) -> list[dict[str, Any]]:
        done, self.pending = self.ray.wait(self.pending, num_returns=len(self.pending), timeout=0)
        finished = [self.ray.get(ref) for ref in done]
        for ref in self.pending:  # the runs in flight are cancelled, and none queued starts
            self.ray.cancel(ref, force=True)
        self.pending = []
        if self.started:
            self.ray.shutdown()
        return finished


def _check_reachable(address: str) -> None:
    """Refuse a Ray address nothing listens at, rather than let Ray retry it for ever."""
    host, _, port = address.rpartition(":")
    if not host or not port.isdigit():
        raise OptionError(f"--ray {address!r}: give auto, local or HOST:PORT of a Ray cluster's head")
    try:
        socket.create_connection((host, int(port)), timeout=5).close()
    except OSError as exc:
        raise OptionError(f"--ray {address}: nothing answers there ({exc.strerror or exc}); is the cluster's head "
                          "running (ray start --head)?") from None


def check_workers(workers: int | None) -> int:
    """The pool size: ``workers``, or one per core; refused when not a whole number, or beyond memory."""
    if workers is None:
        return available_cores()
    if not is_whole(workers) or workers < 1:
        raise OptionError(f"--workers (workers) must be a whole number of at least 1, got {workers!r}")
    return limits.check_workers(workers, "--workers (workers)", "use fewer --workers")


@contextmanager
def _sweep_folder(folder: Path) -> Iterator[None]:
    """The sweep's folder, created, and held by this sweep alone while it runs."""
    if folder.exists() and not folder.is_dir():
        raise OutputError(f"--out {folder} is a file; give a folder for the sweep")
    if (folder / "summary.json").exists() and not (folder / "sweep.json").exists():
        raise OutputError(f"--out {folder} holds a tracking run (summary.json); give another folder for the sweep")
    try:
        folder.mkdir(parents=True, exist_ok=True)
        lock = (folder / ".sweep.lock").open("w")
    except OSError as exc:
        raise OutputError(f"--out {folder}: cannot write there ({exc.strerror or exc})") from None
    try:
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise OutputError(f"another sweep is running into {folder}; wait for it, or give another --out") from None
        yield
    finally:
        lock.close()


def run_sweep(sweep: Sweep, folder: str | Path, workers: int | None = None, ray: str | None = None,
              progress: bool = True, after_each: Callable[[dict[str, Any]], None] | None = None,
              retry_failed: bool = False) -> Path:
    """Run the runs of ``sweep`` not yet recorded in ``folder``; returns the path of ``results.csv``.

    ``workers`` (default: the machine's cores) sizes the local process pool; ``ray`` runs on Ray instead
    (see the module docstring). ``retry_failed`` runs again the runs recorded as failed. ``after_each``
    is called with each finished row, after it is recorded. Ctrl-C or SIGTERM stops the sweep (the
    ``KeyboardInterrupt`` propagates) with every finished run recorded and the table written.
    """
    folder = Path(folder)
    workers = check_workers(workers)
    with _sweep_folder(folder):
        return _run_sweep(sweep, folder, workers, ray, progress, after_each, retry_failed)


def _changed_inputs(sweep: Sweep, stale: list[RunSpec], last: dict[str, dict[str, Any]],
                    folder: Path) -> list[str] | None:
    """The files whose hash differs between a stale run's record and now (added or gone ones too), from the
    lists kept under ``INPUTS``; None where a record's list is not there (recorded by an older silenv)."""
    changed: set[str] = set()
    for spec in stale:
        digest = last[spec.run_id].get("inputs")
        path = folder / INPUTS / f"{digest}.json"
        if not isinstance(digest, str) or not re.fullmatch(r"[0-9a-f]+", digest) or not path.is_file():
            return None
        try:
            before = json.loads(path.read_text())
        except (OSError, ValueError):
            return None
        now = sweep.input_files.get(spec.inputs or "", {})
        changed |= {p for p in before.keys() | now.keys() if before.get(p) != now.get(p)}
    return sorted(changed)


def _run_sweep(sweep: Sweep, folder: Path, workers: int, ray: str | None, progress: bool,
               after_each: Callable[[dict[str, Any]], None] | None, retry_failed: bool) -> Path:
    previous = folder / "sweep.json"
    if previous.exists():
        try:
            known = {r["run_id"] for r in json.loads(previous.read_text())["runs"]}
        except (OSError, ValueError, KeyError, TypeError):
            known = set()
        others = known - {s.run_id for s in sweep.runs}
        if others:
            raise OutputError(f"--out {folder} holds another sweep ({len(others)} of its runs are not in this sweep "
                              "file): give another --out, or delete the folder to start again; adding seeds or "
                              "values to the same sweep is fine")
    write_text_atomic(folder / "sweep.json", json.dumps(
        {"name": sweep.name, "axes": sweep.axes,
         "runs": [{"run_id": s.run_id, "run_dir": s.run_dir, "labels": s.labels, "config": s.config.to_dict()}
                  for s in sweep.runs]},
        indent=1))
    rows = read_results(folder)
    latest = current_rows(sweep, rows)
    last = {r["run_id"]: r for r in rows}
    stale = [s for s in sweep.runs if s.run_id in last and s.run_id not in latest]
    if stale:
        undigested = sum("inputs" not in last[s.run_id] for s in stale)
        why = [f"{len(stale) - undigested} read files that have changed since they ran (or that silenv counts now "
               "and did not then)"] * (undigested < len(stale)) \
            + [f"{undigested} have no digest of the files they read on record (an older silenv's record, or they "
               "read none then)"] * bool(undigested)
        changed = _changed_inputs(sweep, stale, last, folder)
        read = sorted({f for s in stale for f in sweep.input_files.get(s.inputs or "", {})})
        files = changed if changed is not None else read
        listed = ", ".join(files[:3]) + (f" and {len(files) - 3} more" if len(files) > 3 else "")
        what = "changed: " if changed is not None else "the files they read: "
        warnings.warn(f"sweep {sweep.name}: of the recorded runs, {'; '.join(why)}: they run again ({what}"
                      f"{listed})", SilenvWarning, stacklevel=3)
    for digest, files_read in sweep.input_files.items():  # what each digest stands for, kept
        path = folder / INPUTS / f"{digest}.json"
        if not path.exists():
            path.parent.mkdir(exist_ok=True)
            write_text_atomic(path, json.dumps(files_read, indent=1))
    done = {rid for rid, r in latest.items() if r.get("status") == "done" or not retry_failed}
    tasks = [{"run_id": s.run_id, "run_dir": s.run_dir, "labels": s.labels, "config": s.config.to_dict(),
              "inputs": s.inputs} for s in sweep.runs if s.run_id not in done]
    workers = min(workers, max(1, len(tasks)))
    if not ray:  # runs that set their renderer's threads must fit beside each other
        for spec in sweep.runs:
            if spec.config.threads is not None:
                share_cores(workers, spec.config.threads, "workers (--workers)")
    record = folder / "results.jsonl"
    bar = tqdm(total=len(sweep.runs), initial=len(sweep.runs) - len(tasks), desc=f"sweep {sweep.name}",
               unit="run", disable=not progress)
    executor: _Executor
    if ray:
        executor = _OnRay(tasks, str(folder), ray)
    elif workers == 1 or len(tasks) <= 1:
        executor = _InProcess(tasks, str(folder))
    else:
        executor = _Local(tasks, str(folder), workers)

    def record_row(row: dict[str, Any]) -> None:
        _append(record, row)
        rows.append(row)
        bar.update(1)
        bar.set_postfix_str(f"last: {row['status']}")
        if after_each is not None:
            after_each(row)

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("once", SilenvWarning)  # the same clipping in every run of a recording: once
            for row in executor.rows():
                record_row(row)
    except BaseException:  # Ctrl-C, SIGTERM, an error: runs in flight are ended, those finished kept
        for row in executor.stop():
            record_row(row)
        raise
    finally:
        executor.stop()
        bar.close()
        _write_table(sweep, rows, folder)
    return folder / "results.csv"
