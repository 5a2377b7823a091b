"""The ``silenv`` command line: ``track``, ``compare``, ``plot``, ``report``, ``train``, ``render``,
``bench``, ``outputs``; ``silenv <command> --help`` for each."""

from __future__ import annotations

import argparse
import difflib
import functools
import json
import signal
import sys
import threading
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NoReturn

import numpy as np
from tqdm.auto import tqdm

from silenv import load_scene, make_renderer
from silenv.cli.args import (
    Help,
    magnification,
    names_from,
    resolution_list,
    seed_arg,
    whole_numbers,
)
from silenv.cli.flags import TRACK_FIELDS, TRACK_FLAGS, add_run_flags, naming_flags, track_config
from silenv.cli.train import add_train_parser
from silenv.core.exceptions import InputError, OptionError, OutputError, SilenvError, SilenvWarning, UsageError
from silenv.core.version import __version__
from silenv.experiments.bench import format_markdown, format_report, run_benchmark
from silenv.experiments.sweep import check_workers, load_sweep, read_results, results_table, run_sweep
from silenv.experiments.sweep_report import plot_sweep, remove_report
from silenv.model.pose_space import PoseSpace
from silenv.model.scene import available_scenes
from silenv.output import glossary
from silenv.output.compare_runs import compare_runs
from silenv.output.files import check_output_file, prepare_run_folder, to_json, write_text_atomic
from silenv.output.report import write_report
from silenv.output.rerun_view import RerunView
from silenv.output.visualize import parts_image, save_png, silhouette_strip
from silenv.rendering import available_backends
from silenv.rendering.fast import needs_compilation
from silenv.tracking.build import build

__all__ = ["main"]


def _parse_pose(text: str, space: PoseSpace, seed: int) -> np.ndarray:
    if text == "default":
        return space.default.copy()
    if text == "random":
        return space.sample(np.random.default_rng(seed))
    try:
        values = json.loads(Path(text).read_text() if Path(text).is_file() else text)
    except (json.JSONDecodeError, OSError):
        raise InputError(f"--pose must be 'default', 'random', a JSON list of {space.n_dof} numbers, a JSON "
                         f"object of DOF offsets in degrees/metres, or a file with one; got {text!r}") from None
    if isinstance(values, dict):
        return space.offset(values)
    return space.validate(values)[0][0]


def _cmd_render(args: argparse.Namespace) -> int:

    if Path(args.out).suffix.lower() not in (".png", ".jpg", ".jpeg"):
        raise OutputError(f"--out {args.out}: the picture is written as PNG or JPEG; give a file name ending in .png "
                          "or .jpg")
    check_output_file(args.out, "--out")
    scene = load_scene(args.scene, cameras=args.cameras)
    renderer = make_renderer(scene, args.backend, args.resolution)
    pose = _parse_pose(args.pose, scene.pose_space, args.seed)
    if args.parts:
        image = parts_image(renderer.render_parts(pose), scale=args.scale)
    else:
        image = silhouette_strip(renderer.render(pose), scale=args.scale)
    unseen = [name for name, sil in zip(renderer.rig.names, renderer.render(pose), strict=True) if not sil.any()]
    if unseen:
        warnings.warn(f"camera(s) {unseen} see nothing of the object in this pose (behind the camera or off the "
                      "image): their pictures are empty; check the pose, the cameras and the scene's placement",
                      SilenvWarning, stacklevel=1)
    save_png(args.out, image)
    print(f"wrote {args.out}: {scene.name}, cameras {renderer.rig.names}, {renderer.width}x{renderer.height}, "
          f"backend {args.backend}")
    return 0


def _advance(bar: Any, text: str) -> None:
    bar.update()
    bar.set_postfix_str(text)


def _cmd_bench(args: argparse.Namespace) -> int:


    # fail now, not after minutes of measuring
    out = check_output_file(args.json, "--json") if args.json is not None else None
    markdown = check_output_file(args.markdown, "--markdown") if args.markdown is not None else None
    bar = tqdm(desc="benchmark", unit="measurement", disable=args.quiet)
    records = run_benchmark(
        backends=args.backends, scenes=args.scenes, resolutions=args.resolutions,
        cameras=args.cameras,
        batches=args.batches,
        n_poses=args.poses, min_seconds=args.seconds, seed=args.seed, agreement_poses=args.agreement_poses,
        tracking_frames=args.tracking_frames, env_seconds=args.env_seconds, cold_compile=args.cold_compile,
        search_frames=args.search_frames, load=args.load,
        progress=lambda r: _advance(bar, f"{r.kind} {r.backend} {r.scene}".strip()),
    )
    bar.close()
    print(format_report(records))
    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)
        write_text_atomic(out, to_json([r.to_dict() for r in records]) + "\n")
        print(f"wrote {out}")
    if markdown is not None:
        markdown.parent.mkdir(parents=True, exist_ok=True)
        write_text_atomic(markdown, format_markdown(records))
        print(f"wrote {markdown}")
    return 0


def _cmd_outputs(args: argparse.Namespace) -> int:
    print(glossary.markdown(), end="")
    return 0


def _cmd_compare(args: argparse.Namespace) -> int:

    check_workers(args.workers)
    sweep = load_sweep(args.config)  # every run checked before any starts
    out = Path(args.out) if args.out else Path("runs") / "compare" / Path(args.config).stem
    runs = len(sweep.runs)
    print(f"{sweep.name}: {runs} run{'s' * (runs != 1)} ({' x '.join(sweep.axes)}) into {out}")
    ran: list[dict[str, Any]] = []
    table = run_sweep(sweep, out, workers=args.workers, ray=args.ray, progress=not args.quiet,
                      retry_failed=args.retry_failed, after_each=ran.append)
    print(f"ran {len(ran)} of the {runs} run{'s' * (runs != 1)} ({runs - len(ran)} recorded already); wrote {table}")
    rows = results_table(sweep, read_results(out))
    failed = [r for r in rows if r["status"] == "failed"]
    if not args.no_plots and len(failed) < len(rows):
        written = plot_sweep(table, title=sweep.name)
        print(f"wrote {written['markdown']}; open {written['html']} in a browser")
    elif len(failed) == len(rows):  # no run finished: a report of an earlier sweep there would show old results
        stale = remove_report(out)
        if stale:
            shown = ", ".join(map(str, stale[:3])) + (f" and {len(stale) - 3} more" if len(stale) > 3 else "")
            print(f"removed the earlier report ({shown}): no run finished, so it no longer holds")
    if failed:  # the sweep did not do all it was asked: a failing exit, so that scripts notice
        first = "; ".join(f"{k.removeprefix('axis.')} {v}" for k, v in failed[0].items() if k.startswith("axis."))
        print(f"silenv compare: {len(failed)} of {len(rows)} runs failed (status and message in results.csv; "
              f"--retry-failed runs them again); the first, {first}: {failed[0]['message']}", file=sys.stderr)
        return 2 if len(failed) == len(rows) else 1
    return 0


def _cmd_plot(args: argparse.Namespace) -> int:

    if args.out and Path(args.out).exists() and not Path(args.out).is_dir():
        raise OutputError(f"--out {args.out} is a file; give a folder for the plots and report")

    written = plot_sweep(args.table, args.out)
    print("wrote " + ", ".join(str(p) for p in written.values()))
    for note in written.notes:  # what the report could not show: as the report says it
        print(f"silenv plot: not shown: {note}", file=sys.stderr)
    return 0


def _cmd_report(args: argparse.Namespace) -> int:
    page = compare_runs(args.runs, args.out)
    print(f"wrote {page}; open it in a browser")
    return 0


class _Terminated(KeyboardInterrupt):
    """SIGTERM, raised where Ctrl-C would be, so that both stop a run the same way."""


def _cmd_track(args: argparse.Namespace) -> int:

    config = track_config(args)
    view = None  # the 3D view, made first: it says now what it lacks (rerun-sdk, a display, a writable file)
    if args.viewer == "rerun" or args.save_rrd is not None:
        view = RerunView(spawn=args.viewer == "rerun", save=args.save_rrd)
    try:
        run = build(config)
    except OptionError as exc:
        given = {field for dest, field in TRACK_FIELDS.items() if getattr(args, dest, None) is not None}
        raise naming_flags(exc, dict.fromkeys(given)) from None
    ready = run.model.warm_up()  # its own step: compiling is never inside the frame rate
    if ready > 1.0 and not args.quiet:
        print(f"silenv: renderer ready in {ready:.1f} s (the time is not counted in frames_per_second)",
              file=sys.stderr)
    start = run.start_pose()  # before the folder: a refused first frame or a Ctrl-C here leaves it alone
    out = prepare_run_folder(args.out, overwrite=args.overwrite)  # before tracking: nothing is lost at the end
    if view is not None:
        view.start(run.model, run.sequence)
    # Ctrl-C or SIGTERM ends it with the frames done
    result = run.track(progress=not args.quiet, start=start, listeners=[view.log_frame] if view is not None else ())
    if view is not None:
        view.close()
        if view.save is not None:
            print(f"wrote {view.save}; open it with: rerun {view.save}")
    written = write_report(result, run.model, out, video=not args.no_video, progress=not args.quiet)
    if result.interrupted:
        print(f"interrupted after {len(result.records)} of {run.sequence.n_frames} frames; wrote "
              + ", ".join(str(p) for p in written.values()), file=sys.stderr)
        return _INTERRUPTED_EXIT
    summary = result.summary()
    keys = ["frames", "mean_dof_error_deg", "median_dof_error_deg", "mean_joint_error_mm", "mean_iou",
            "tracking_loss_rate", "mean_renders_used", "frames_per_second"]
    config, model = run.config, run.model
    print(f"{model.scene.name} / {run.sequence.name}, {len(model.rig)} cameras {model.width}x{model.height}, "
          f"{config.optimizer}, {config.renders_per_frame} renders per frame, backend {model.name}")
    for k in keys:
        if k in summary:
            v = summary[k]
            print(f"  {k:<22} {v:.3f}" if isinstance(v, float) else f"  {k:<22} {v}")
    print("wrote " + ", ".join(str(p) for p in written.values()))
    print(f"open {written['report']} in a browser to see the run")
    return 0


def build_parser() -> argparse.ArgumentParser:

    parser = argparse.ArgumentParser(prog="silenv", description=__doc__)
    parser.add_argument("--version", action="version", version=f"silenv {__version__}")
    sub = parser.add_subparsers(dest="command", required=True,
                                metavar="{track,compare,plot,report,train,render,bench,outputs}")
    add_parser = functools.partial(sub.add_parser, formatter_class=Help)

    p = add_parser("render", help="write a picture of a pose's silhouettes, all cameras side by side")
    add_run_flags(p, ["--scene", "--cameras", "--backend", "--resolution"], defaults=True)
    p.add_argument("--pose", default="default",
                   help="'default', 'random', a JSON list of DOF values, or a JSON object of offsets {name: deg|m}")
    p.add_argument("--seed", type=seed_arg, default=0, help="seed of --pose random")
    p.add_argument("--parts", action="store_true", help="colour each body part instead of plain silhouettes")
    p.add_argument("--scale", type=magnification, default=2, help="pixel magnification of the picture, 1 to 16")
    p.add_argument("--out", required=True, help="PNG file to write")
    p.set_defaults(func=_cmd_render)

    p = add_parser("bench", help="speed of every renderer backend side by side, agreement, tracking and env.step "
                                 "rates, and the fast engine's targets")
    # string defaults go through the flag's type like a typed value, and --help shows them as typed
    p.add_argument("--backends", type=names_from("backends", available_backends),
                   default=",".join(available_backends()), help="comma-separated renderer backends")
    p.add_argument("--scenes", type=names_from("built-in scenes", available_scenes), default="hand,body",
                   help="comma-separated built-in scenes")
    p.add_argument("--resolutions", type=resolution_list, default="80x60,160x120",
                   help="comma-separated WIDTHxHEIGHT")
    p.add_argument("--cameras", default="1,2,3", type=whole_numbers, help="camera counts")
    p.add_argument("--batches", default="1,16,64", type=whole_numbers, help="poses per render call")
    p.add_argument("--poses", type=int, default=64, help="random poses per measurement")
    p.add_argument("--seconds", type=float, default=0.5, help="minimum timing per measurement")
    p.add_argument("--agreement-poses", type=int, default=200, help="random poses compared across backends (0: skip)")
    p.add_argument("--tracking-frames", type=int, default=60, help="frames of the tracking measurement (0: skip)")
    p.add_argument("--env-seconds", type=float, default=2.0, help="duration of the env.step measurement (0: skip)")
    p.add_argument("--search-frames", type=int, default=30,
                   help="frames of each search measurement: PSO, CMA-ES, random search at 1600 renders per frame "
                        "(the main job: 60); 0 skips the searches")
    p.add_argument("--load", type=int, default=1,
                   help="busy processes to start beside a second measurement of the searches (0: idle only)")
    p.add_argument("--cold-compile", action="store_true",
                   help="also time the one-time compilation: a fresh process with an empty numba cache")
    p.add_argument("--seed", type=int, default=0, help="seed of the random poses")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--json", help="also write the records to this JSON file")
    p.add_argument("--markdown", help="also write the README's speed tables to this Markdown file")
    p.set_defaults(func=_cmd_bench)

    p = add_parser("track", help="track a synthetic sequence and write a report (report.html), metrics, plots and "
                                 "a video",
                   description="Track a synthetic sequence and write its run folder (open report.html in a browser). "
                               "Every setting defaults to the main job's (make demo) or, with --config, to a saved "
                               "run's; the flags given override those. The meaning of every output: silenv outputs.")
    p.add_argument("--config", help="a run's summary.json (or a RunConfig JSON) to start from: repeats that run")
    add_run_flags(p)
    for kind, what in (("bvh", "a BVH motion capture of a body (--scene body)"),
                       ("leap", "a Leap Motion recording (JSON) of a hand (--scene hand)")):
        p.add_argument(f"--{kind}", metavar="FILE", default=argparse.SUPPRESS,
                       help=f"track real motion: {what}; the same as --sequence {kind}:FILE")
    p.add_argument("--masks", metavar="DIR", default=argparse.SUPPRESS,
                   help="track real input: binary masks (PNG/JPEG), one image per frame, in DIR or in one "
                        "sub-folder per camera, each with an optional calibration.yaml; the same as --sequence "
                        "masks:DIR (see the README's 'Real input'; add --init auto to place the model)")
    p.add_argument("--video", metavar="FILE", default=argparse.SUPPRESS,
                   help="track real input: a colour video (or a camera index) segmented by background subtraction "
                        "(--segmentation); the same as --sequence video:FILE")
    p.add_argument("--no-video", action="store_true", help="skip the video")
    p.add_argument("--viewer", choices=["rerun"],
                   help="follow the run live in a viewer window: rerun's 3D view of the tracked and true geoms, the "
                        "cameras and their input, model and overlay images, the error and IoU (pip install "
                        "'silenv[rerun]'; needs a display, else use --save-rrd)")
    p.add_argument("--save-rrd", metavar="FILE",
                   help="save that 3D view as a rerun recording, to open later with: rerun FILE (pip install "
                        "'silenv[rerun]')")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--out", default="runs/track",
                   help="output folder; refused if it already holds a run, unless --overwrite")
    p.add_argument("--overwrite", action="store_true", help="replace the run already in --out")
    p.set_defaults(func=_cmd_track)

    p = add_parser("compare", help="run a sweep of tracking runs from a YAML file: one table, plots and a report",
                   description="Run every combination of a sweep file's grid (optimisers, scenes, sequences, "
                               "cameras, budgets, noise, seeds; see silenv.experiments.sweep) and write results.csv, "
                               "one folder per run, plots and report.md/report.html. Run again into the same --out, "
                               "it runs only what is missing, and again the runs whose files (a network, a policy, a "
                               "recording, real input, a scene or calibration file) have changed since they ran.")
    p.add_argument("config", help="the sweep file (YAML or JSON)")
    p.add_argument("--out", help="the sweep's folder (default: runs/compare/<the file's name>)")
    p.add_argument("--workers", type=int, default=None,
                   help="parallel runs on this machine (default: one per core)")
    p.add_argument("--ray", metavar="ADDRESS", default=None,
                   help="run on Ray instead: auto (a running cluster), an address, or local (start one here)")
    p.add_argument("--retry-failed", action="store_true", help="run again the runs recorded as failed")
    p.add_argument("--no-plots", action="store_true", help="only the table, no plots or report")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_compare)

    p = add_parser("plot", help="plots and a report (report.md, report.html) from a sweep's results.csv")
    p.add_argument("table", help="a results.csv written by silenv compare (or its folder)")
    p.add_argument("--out", help="folder for the plots and report (default: the table's folder)")
    p.set_defaults(func=_cmd_plot)

    p = add_parser("report", help="one page overlaying several runs of the same sequence: charts, per-DOF errors, "
                                  "videos side by side, the settings that differ",
                   description="Overlay runs of the same sequence (folders written by silenv track, or a sweep's "
                               "runs/ folders) on one page, DIR/report.html: error, IoU and DOF charts with one "
                               "trace per run, the mean error per DOF with the best run marked, the videos side by "
                               "side under one frame slider (copied into DIR, so it opens offline), and the "
                               "settings that differ.")
    p.add_argument("runs", nargs="+", metavar="RUN", help="run folders to compare (at least 2)")
    p.add_argument("--out", metavar="DIR", required=True, help="folder for report.html and the videos' copies")
    p.set_defaults(func=_cmd_report, backend=None)  # renders nothing: no notice of the fast engine's compilation


    add_train_parser(sub)

    p = add_parser("outputs", help="what every column of metrics.csv and key of summary.json means (Markdown)")
    p.set_defaults(func=_cmd_outputs)
    return parser


def _announce_compilation(args: argparse.Namespace) -> None:
    """Say so before the first run's compilation of the fast backend, when this command will use it."""
    if args.command == "bench":
        uses_fast = "fast" in args.backends
    else:  # track's --backend is absent unless given (its default comes from the config)
        uses_fast = getattr(args, "backend", "auto") in ("auto", "fast")

    if uses_fast and needs_compilation():
        print("silenv: compiling the 'fast' renderer for this machine (about 30 s on 2 cores, once; later runs load "
              "it from numba's cache)", file=sys.stderr, flush=True)


_INTERRUPTED_EXIT = 130  # 128 + SIGINT, as shells report a process stopped by Ctrl-C
_TERMINATED_EXIT = 143  # 128 + SIGTERM


def _command_parser(parser: argparse.ArgumentParser, command: str) -> argparse.ArgumentParser:
    """The parser of ``command`` (``track``, ``compare``, ...) under the top-level ``parser``."""
    commands = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return commands.choices[command]


def _long_flags(parser: argparse.ArgumentParser) -> list[str]:
    return [o for a in parser._actions for o in a.option_strings if o.startswith("--")]


def _refuse_unknown(parser: argparse.ArgumentParser, name: str, unknown: Sequence[str],
                    given: Sequence[str]) -> NoReturn:
    """Exit with 2 for arguments that neither the top level nor command ``name`` takes: said by the command's
    own parser (its usage, not the top level's) with the flag meant, or by the top level's where they came before
    the command."""
    first = given.index(unknown[0]) if unknown[0] in given else len(given)
    if first < given.index(name):  # before the command: the top level's mistake
        parser.error(f"unrecognized arguments: {' '.join(unknown)}")
    command = _command_parser(parser, name)
    misplaced = [u for u in unknown if u in _long_flags(parser)]
    close = _close_flags(unknown, _long_flags(command))
    hint = (f" ({', '.join(misplaced)} goes before the command: silenv {misplaced[0]})" if misplaced
            else f" (did you mean {', '.join(close)}?)" if close else "")
    command.error(f"unrecognized arguments: {' '.join(unknown)}{hint}")


def _close_flags(unknown: Sequence[str], options: Sequence[str]) -> list[str]:
    """The command's flags that ``unknown`` arguments may have meant: a run setting's own flag
    (``--renders-per-frame``: ``--budget``), else the closest spelling."""
    by_setting = {flag.field: name for name, flag in TRACK_FLAGS.items() if name in options}
    close: dict[str, None] = {}
    for text in (u.partition("=")[0] for u in unknown if u.startswith("--")):
        setting = text[2:].replace("-", "_")
        matches = [by_setting[setting]] if setting in by_setting else \
            difflib.get_close_matches(text, options, n=1, cutoff=0.75)
        close.update(dict.fromkeys(matches))
    return list(close)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit status.

    A user's mistake (any SilenvError) prints one line and exits with 2; Ctrl-C exits with 130 and SIGTERM
    with 143, without a traceback (``track`` first writes the frames done); anything else is a bug and
    shows its traceback.
    """
    parser = build_parser()
    args, unknown = parser.parse_known_args(argv)
    if unknown:
        _refuse_unknown(parser, args.command, unknown, list(sys.argv[1:] if argv is None else argv))
    _announce_compilation(args)
    warnings.showwarning = _show_warning
    terminated = False

    def note_termination(signum: int, frame: object) -> None:
        nonlocal terminated
        terminated = True
        raise _Terminated()

    previous = signal.signal(signal.SIGTERM, note_termination) if _in_main_thread() else None
    try:
        status = int(args.func(args))
        return _TERMINATED_EXIT if status == _INTERRUPTED_EXIT and terminated else status
    except SilenvError as exc:  # the user's mistake: one line; anything else is a bug and shows its traceback
        if isinstance(exc, UsageError):
            raise  # the command line made the calls: a call in the wrong state is silenv's bug
        parser.exit(2, f"silenv {args.command}: error: {exc}\n")
    except KeyboardInterrupt as exc:
        terminated = terminated or isinstance(exc, _Terminated)
        print(f"silenv {args.command}: {'terminated' if terminated else 'interrupted'}", file=sys.stderr)
        return _TERMINATED_EXIT if terminated else _INTERRUPTED_EXIT
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
    return 1


def _show_warning(message: Warning | str, category: type[Warning], filename: str, lineno: int,
                  file: object = None, line: str | None = None) -> None:
    """silenv's own warnings as one line for people; others as Python shows them."""
    if category.__module__.startswith("silenv"):
        print(f"silenv: warning: {message}", file=sys.stderr)
    else:
        print(warnings.formatwarning(message, category, filename, lineno, line), end="", file=sys.stderr)


def _in_main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()


if __name__ == "__main__":
    raise SystemExit(main())
