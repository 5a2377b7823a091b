"""The speed benchmark: every renderer backend side by side, agreement, tracking and env.step rates.

One run measures, on the same seeded random poses (``PoseSpace.sample``):

- ``render`` records: camera images per second of every backend x scene x resolution x camera count x
  batch size (kinematics and pose validation included; the fastest of repeated passes over the poses),
  and the mean IoU against ``mujoco``;
- ``agreement`` records: each backend against ``mujoco`` (mean and minimum IoU per pose) and against
  ``raycast`` (differing pixels) over ``agreement_poses`` random poses per scene and resolution;
- ``tracking`` records: frames per second of the paper's greedy search on the main job's setting
  (hand, ``flexion``, 2 cameras, 80x60, 150 renders per frame, 60 frames, targets drawn beforehand);
- ``env`` records: ``env.step`` calls per second of one env (hand, 2 cameras, 80x60) driven by the
  greedy search through :class:`~silenv.learning.policies.OptimizerPolicy` (the fastest window of 200 steps);
- ``search`` records: frames and renders per second of the searches at their budgets, with the ``fast``
  backend (:data:`SEARCHES`: the main job, PSO at FORTH's budget of 64 particles x 25 generations on the
  hand and the body, CMA-ES and random search at the same budget), and ``count`` records: the bare
  renderer's counts per second at PSO's batch, to compare the tracker's rate with;
- ``load``: the ``search`` and ``count`` measurements again beside ``load`` busy processes that the
  benchmark starts itself (``python -c "while True: pass"``, stopped when it is done), so that every rate
  that matters on a shared machine is known idle and loaded from the same run (records carry ``load``);
- ``compile`` records: how long the first ``fast`` render took in this process and whether numba
  loaded the compiled code from its disk cache; with ``cold_compile``, also ``import silenv`` and a
  first render in a fresh process with an empty cache (the one-time compilation), and the main job's
  frame rate in that fresh process, to compare with a warm one (compilation is kept off the clock).

:func:`check_targets` compares the records with the speed targets of the fast engine and says, for
each, the figure reached.
"""

from __future__ import annotations

import contextlib
import os
import platform
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from silenv.core.exceptions import OptionError
from silenv.core.limits import check_memory
from silenv.core.threads import available_cores
from silenv.input.sequences import make_sequence
from silenv.learning.env import SilhouetteTrackingEnv
from silenv.learning.policies import OptimizerPolicy
from silenv.model.scene import load_scene
from silenv.rendering import available_backends, make_renderer
from silenv.rendering.counts import Target, iou
from silenv.rendering.fast import kernel_compilations
from silenv.tracking.tracker import Tracker

__all__ = ["BenchRecord", "run_benchmark", "check_targets", "format_report", "format_markdown", "machine",
           "ENV_STEPS_BEFORE", "SEARCHES", "busy_processes"]

_REFERENCE = "mujoco"
# env.step calls per second before the fast engine (commit aaefe96, raycast backend, the greedy search
# through OptimizerPolicy, hand, 2 cameras, 80x60), measured on the development machine
ENV_STEPS_BEFORE = 782.0


@dataclass
class BenchRecord:
    """One measurement; which fields are filled depends on ``kind``."""

    kind: str  # render | agreement | tracking | env | search | count | compile | machine
    backend: str
    scene: str = ""
    width: int = 0
    height: int = 0
    cameras: int = 0
    batch: int = 0
    poses: int = 0
    seconds: float = 0.0
    silhouettes_per_s: float | None = None
    iou_vs_mujoco: float | None = None
    iou_min_vs_mujoco: float | None = None
    pixels_differing_from_raycast: int | None = None
    tracking_fps: float | None = None
    renders_per_frame: int | None = None
    renders_used_per_frame: float | None = None
    env_steps_per_s: float | None = None
    load: int = 0  # busy processes running beside the measurement
    optimizer: str | None = None  # search records: the optimiser and its setting, as a label
    renders_per_s: float | None = None
    first_call_s: float | None = None
    cache: str | None = None
    description: str | None = None
    error: str | None = None

    def to_dict(self) -> dict[str, Any]:
        """The measured fields (those left at None are left out)."""
        return {k: v for k, v in asdict(self).items() if v is not None}


def _time_renders(renderer, poses: np.ndarray, batch: int, min_seconds: float) -> tuple[np.ndarray, float, int]:
    """Render ``poses`` in calls of ``batch``, pass after pass until ``min_seconds``.

    Returns the first pass's silhouettes and the time and pose count of the fastest pass: on a shared
    machine the fastest pass is the rate the code can reach, the others also measure the neighbours.
    """
    renderer.render(poses[:batch])  # warm-up: contexts, threads, caches
    first = np.concatenate([renderer.render(poses[i : i + batch]) for i in range(0, len(poses), batch)])
    start, best = time.perf_counter(), np.inf
    while True:
        begin = time.perf_counter()
        for i in range(0, len(poses), batch):
            renderer.render(poses[i : i + batch])
        best = min(best, time.perf_counter() - begin)
        if time.perf_counter() - start >= min_seconds:
            return first, best, len(poses)


_FIRST_RENDER = """
import time
start = time.perf_counter()
import silenv
scene = silenv.load_scene("hand", cameras=2)
renderer = silenv.make_renderer(scene, "fast", (80, 60))
renderer.render(scene.pose_space.default)
renderer.render(scene.pose_space.sample(__import__("numpy").random.default_rng(0), 4))
compiled = time.perf_counter() - start
result = silenv.build().track()  # the main job (make demo's), as a new user's first run
print(compiled, result.summary()["frames_per_second"])
"""


def _cold_compile_record() -> BenchRecord:
    """Time ``import silenv`` and a first ``fast`` render in a fresh process whose numba cache is empty."""
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}
        done = subprocess.run([sys.executable, "-c", _FIRST_RENDER], env=env, capture_output=True, text=True,
                              check=False)
    if done.returncode != 0:
        return BenchRecord("compile", "fast", cache="empty", error=done.stderr.strip().splitlines()[-1])
    first, fps = (float(v) for v in done.stdout.split()[-2:])
    return BenchRecord("compile", "fast", first_call_s=first, tracking_fps=fps,
                       cache="empty: import and compile in a fresh process")


def machine() -> str:
    """The CPU model, its core count and whether a GPU is visible to MuJoCo's EGL (for the report)."""
    model = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as fh:
            names = [line.split(":", 1)[1].strip() for line in fh if line.startswith("model name")]
        model = names[0] if names else model
    except OSError:
        pass
    system = f"{platform.system()} {platform.release()}"
    return f"{os.cpu_count()} cores, {model}, {system}, Python {platform.python_version()}"


def _compile_record() -> BenchRecord:
    """Time the first ``fast`` render of this process (numba compiles, or loads its disk cache)."""
    scene = load_scene("hand", cameras=2)
    misses = kernel_compilations()
    start = time.perf_counter()
    renderer = make_renderer(scene, "fast", (80, 60))
    renderer.render(scene.pose_space.default)
    renderer.render(scene.pose_space.sample(np.random.default_rng(0), 4))
    elapsed = time.perf_counter() - start
    compiled = kernel_compilations() > misses
    return BenchRecord("compile", "fast", first_call_s=elapsed, cache="miss: compiled" if compiled else "hit: loaded")


def _render_records(backends, scenes, resolutions, cameras, batches, n_poses, min_seconds, seed, step):
    records: list[BenchRecord] = []
    for scene_name in scenes:
        for n_cam in cameras:
            scene = load_scene(scene_name, cameras=n_cam)
            poses = scene.pose_space.sample(np.random.default_rng(seed), n_poses)
            for width, height in resolutions:
                reference = None
                for backend in backends:
                    for batch in batches:
                        rec = BenchRecord("render", backend, scene_name, width, height, n_cam, batch)
                        try:
                            with make_renderer(scene, backend, (width, height)) as renderer:
                                sils, elapsed, rendered = _time_renders(renderer, poses, batch, min_seconds)
                        except Exception as exc:  # a backend that cannot run here is reported, not fatal
                            rec.error = f"{type(exc).__name__}: {exc}"
                            records.append(step(rec))
                            continue
                        if backend == _REFERENCE and reference is None:
                            reference = sils
                        rec.poses, rec.seconds = rendered, elapsed
                        rec.silhouettes_per_s = rendered * n_cam / elapsed
                        if reference is not None:
                            rec.iou_vs_mujoco = float(np.mean(iou(sils, reference)))
                        records.append(step(rec))
    return records


def _agreement_records(backends, scenes, resolutions, n_poses, seed, step):
    records: list[BenchRecord] = []
    for scene_name in scenes:
        scene = load_scene(scene_name, cameras=3)
        poses = scene.pose_space.sample(np.random.default_rng(seed + 1), n_poses)
        for width, height in resolutions:
            try:
                parts = {b: make_renderer(scene, b, (width, height)).render_parts(poses) for b in backends}
            except Exception as exc:
                records.append(step(BenchRecord("agreement", ",".join(backends), scene_name, width, height, 3,
                                                error=f"{type(exc).__name__}: {exc}")))
                continue
            for backend in backends:
                rec = BenchRecord("agreement", backend, scene_name, width, height, 3, poses=n_poses)
                if _REFERENCE in parts:
                    per_pose = iou(parts[backend] >= 0, parts[_REFERENCE] >= 0)
                    rec.iou_vs_mujoco, rec.iou_min_vs_mujoco = float(per_pose.mean()), float(per_pose.min())
                if "raycast" in parts:
                    rec.pixels_differing_from_raycast = int(np.count_nonzero((parts[backend] >= 0)
                                                                             != (parts["raycast"] >= 0)))
                records.append(step(rec))
    return records


def _tracking_record(backend: str, frames: int) -> BenchRecord:

    scene = load_scene("hand", cameras=2)
    renderer = make_renderer(scene, backend, (80, 60))
    sequence = make_sequence("flexion", make_renderer(scene.copy(), backend, (80, 60)), frames=frames)  # the world
    for i in range(frames):
        sequence.target(i)  # the cameras' work, not the tracker's
    tracker = Tracker(renderer, "hierarchical-greedy", renders_per_frame=150, preset="paper")
    tracker.run(make_sequence("flexion", renderer, frames=2))  # warm-up
    result = tracker.run(sequence)
    return BenchRecord("tracking", backend, "hand", 80, 60, 2, poses=frames, seconds=result.wall_seconds,
                       tracking_fps=frames / result.wall_seconds, renders_per_frame=150,
                       renders_used_per_frame=float(result.renders.mean()))


def _env_record(backend: str, min_seconds: float) -> BenchRecord:

    env = SilhouetteTrackingEnv(scene="hand", cameras=2, resolution=(80, 60), sequence="flexion", frames=60,
                                backend=backend)
    obs, info = env.reset(seed=0)
    policy = OptimizerPolicy(env, "hierarchical-greedy")
    window, best, start = 200, np.inf, time.perf_counter()
    while True:  # the fastest window of steps, as for renders
        begin = time.perf_counter()
        for _ in range(window):
            obs, _, _, truncated, info = env.step(policy(obs, info))
            if truncated:
                obs, info = env.reset(seed=0)
        best = min(best, time.perf_counter() - begin)
        if time.perf_counter() - start >= min_seconds:
            env.close()
            return BenchRecord("env", backend, "hand", 80, 60, 2, poses=window, seconds=best,
                               env_steps_per_s=window / best)


# the searches whose rates matter, each (label, scene, cameras, sequence, optimizer, options, renders per frame)
SEARCHES: tuple[tuple[str, str, int, str, str, dict[str, Any], int], ...] = (
    ("paper preset, 150 renders", "hand", 2, "flexion", "hierarchical-greedy", {"preset": "paper"}, 150),
    ("PSO 64 x 25", "hand", 2, "flexion", "pso", {"particles": 64}, 1600),
    ("PSO 64 x 25", "body", 3, "walk", "pso", {"particles": 64}, 1600),
    ("CMA-ES, 1600 renders", "hand", 2, "flexion", "cma-es", {}, 1600),
    ("random search, 1600 renders", "hand", 2, "flexion", "random-search", {}, 1600),
)
_COUNT_BATCH = 64  # PSO's swarm: the batch the tracker's rate is compared with


def _search_records(frames: int, load: int, step: Callable[[BenchRecord], BenchRecord]) -> list[BenchRecord]:
    """Each of :data:`SEARCHES` tracking ``frames`` frames (the main job 60) with targets drawn beforehand;
    the fastest of two runs after a warm-up, as for renders."""

    records = []
    for label, scene_name, n_cam, motion, optimizer, options, budget in SEARCHES:
        scene = load_scene(scene_name, cameras=n_cam)
        renderer = make_renderer(scene, "fast", (80, 60))
        n = max(frames, 60) if optimizer == "hierarchical-greedy" else frames
        sequence = make_sequence(motion, make_renderer(scene.copy(), "fast", (80, 60)), frames=n)
        for i in range(n):
            sequence.target(i)  # the cameras' work, not the tracker's
        tracker = Tracker(renderer, optimizer, renders_per_frame=budget, **options)
        tracker.run(make_sequence(motion, renderer, frames=2))  # warm-up
        best = min((tracker.run(sequence) for _ in range(2)), key=lambda r: r.wall_seconds)
        records.append(step(BenchRecord(
            "search", "fast", scene_name, 80, 60, n_cam, poses=n, seconds=best.wall_seconds, load=load,
            optimizer=label, tracking_fps=n / best.wall_seconds, renders_per_frame=budget,
            renders_used_per_frame=float(best.renders.mean()),
            renders_per_s=float(best.renders.sum()) / best.wall_seconds)))
    return records


def _count_record(load: int, min_seconds: float, step: Callable[[BenchRecord], BenchRecord]) -> BenchRecord:
    """The bare renderer's pixel counts per second at PSO's batch (hand, 2 cameras, 80x60), as the tracker
    asks for them (``count`` against a target, no image)."""

    scene = load_scene("hand", cameras=2)
    renderer = make_renderer(scene, "fast", (80, 60))
    space = scene.pose_space
    target = Target.of(renderer.render(space.default))
    poses = space.clip(space.default + np.random.default_rng(0).normal(0.0, 3.0, (_COUNT_BATCH * 8, space.n_dof))
                       * space.steps)  # a swarm's spread around one pose
    renderer.count(poses[:_COUNT_BATCH], target)
    best, start = np.inf, time.perf_counter()
    while True:
        begin = time.perf_counter()
        for i in range(0, len(poses), _COUNT_BATCH):
            renderer.count(poses[i : i + _COUNT_BATCH], target)
        best = min(best, time.perf_counter() - begin)
        if time.perf_counter() - start >= min_seconds:
            break
    return step(BenchRecord("count", "fast", "hand", 80, 60, 2, _COUNT_BATCH, len(poses), best, load=load,
                            renders_per_s=len(poses) / best))


_BUSY = "import os\nparent = os.getppid()\nwhile os.getppid() == parent:\n    for _ in range(100000): pass\n"


@contextlib.contextmanager
def busy_processes(count: int) -> Iterator[list[subprocess.Popen]]:
    """``count`` processes that each keep a core busy, as ``python3 -c "while True: pass"`` does, for as long
    as the block runs; they also stop on their own when this process dies (they watch their parent)."""
    procs = [subprocess.Popen([sys.executable, "-c", _BUSY], stdin=subprocess.DEVNULL) for _ in range(count)]
    try:
        time.sleep(0.2)  # running before the first measurement
        yield procs
    finally:
        for proc in procs:
            proc.kill()
        for proc in procs:
            proc.wait()


def run_benchmark(backends: Sequence[str] | None = None, scenes: Sequence[str] = ("hand", "body"),
                  resolutions: Sequence[tuple[int, int]] = ((80, 60), (160, 120)),
                  cameras: Sequence[int] = (1, 2, 3), batches: Sequence[int] = (1, 16, 64), n_poses: int = 64,
                  min_seconds: float = 0.5, seed: int = 0, agreement_poses: int = 200, tracking_frames: int = 60,
                  env_seconds: float = 2.0, cold_compile: bool = False, search_frames: int = 30, load: int = 1,
                  progress: Callable[[BenchRecord], None] | None = None) -> list[BenchRecord]:
    """Measure everything listed in the module docstring; a backend that fails yields records with ``error``.

    ``search_frames`` 0 skips the searches (and then ``load``); ``load`` 0 measures idle only.
    """
    # names as the CLI's flags, then the keyword: the same message serves both doors
    for name, values in (("--batches (batches)", batches), ("--cameras (cameras)", cameras)):
        if not values or any(int(v) != v or v < 1 for v in values):
            raise OptionError(f"{name} must be whole numbers of at least 1, got {list(values)}")
    for name, value, least in (("--poses (n_poses)", n_poses, 1), ("--agreement-poses (agreement_poses)",
                                                                    agreement_poses, 0),
                               ("--tracking-frames (tracking_frames)", tracking_frames, 0),
                               ("--search-frames (search_frames)", search_frames, 0), ("--load (load)", load, 0)):
        if int(value) != value or value < least:
            skip = " (0 skips that measurement)" if least == 0 else ""
            raise OptionError(f"{name} must be a whole number of at least {least}{skip}, got {value}")
    if load > 4 * available_cores():
        raise OptionError(f"--load (load) must be at most {4 * available_cores()} busy processes (4 per core of this "
                          f"machine), got {load}")
    if not (np.isfinite(min_seconds) and min_seconds > 0):
        raise OptionError(f"--seconds (min_seconds) must be a finite number of seconds above 0, got {min_seconds}")
    if not (np.isfinite(env_seconds) and env_seconds >= 0):
        raise OptionError(f"--env-seconds (env_seconds) must be a finite number of seconds, 0 to skip, got "
                         f"{env_seconds}")
    pixels = max(w * h for w, h in resolutions)
    n_backends = len(backends or available_backends())
    # render records keep one pass of bool silhouettes per backend; agreement keeps int16 part images (3 cameras)
    check_memory(f"{n_poses:,} benchmark poses and their images",
                 n_poses * (8.0 * 64 + 2 * max(cameras) * pixels), "measure with fewer --poses")
    check_memory(f"{agreement_poses:,} agreement poses and their part images",
                 agreement_poses * 3 * pixels * 2.0 * n_backends, "compare fewer --agreement-poses")
    unknown = sorted(set(backends or ()) - set(available_backends()))
    if unknown:
        raise OptionError(f"unknown backend(s) {unknown}; available: {available_backends()}")
    backends = list(backends or available_backends())
    if _REFERENCE in backends:  # the reference goes first so the others can be compared with it
        backends.remove(_REFERENCE)
        backends.insert(0, _REFERENCE)

    def step(rec: BenchRecord) -> BenchRecord:
        if progress is not None:
            progress(rec)
        return rec

    records = [BenchRecord("machine", "", description=machine())]
    if "fast" in backends:
        records.append(step(_compile_record()))
    if cold_compile and "fast" in backends:
        records.append(step(_cold_compile_record()))
    records += _render_records(backends, scenes, resolutions, cameras, batches, n_poses, min_seconds, seed, step)
    if agreement_poses:
        records += _agreement_records(backends, scenes, resolutions, agreement_poses, seed, step)
    for backend in backends:
        for measure in ((lambda b: _tracking_record(b, tracking_frames)) if tracking_frames else None,
                        (lambda b: _env_record(b, env_seconds)) if env_seconds else None):
            if measure is None:
                continue
            try:
                records.append(step(measure(backend)))
            except Exception as exc:
                records.append(step(BenchRecord("tracking/env", backend, error=f"{type(exc).__name__}: {exc}")))
    if search_frames and "fast" in backends:
        records += _search_records(search_frames, 0, step)
        records.append(_count_record(0, min_seconds, step))
        if load:
            with busy_processes(load):
                records += _search_records(search_frames, load, step)
                records.append(_count_record(load, min_seconds, step))
    return records


# --- targets -------------------------------------------------------------------------------------------
@dataclass
class SpeedTarget:
    """One target of the fast engine: what it asks, the figure reached (None if not measured), passed?"""

    what: str
    wanted: str
    reached: float | None
    passed: bool | None
    unit: str = ""
    detail: str = field(default="")

    def reached_text(self) -> str:
        if self.reached is None:
            return "not measured"
        if self.unit == "x":
            return f"{self.reached:,.1f}x" if self.reached >= 10 else f"{self.reached:.2f}x"
        if self.reached >= 100:
            return f"{self.reached:,.0f} {self.unit}"
        return f"{self.reached:.1f} {self.unit}" if self.reached >= 1 else f"{self.reached:.4f} {self.unit}"


def _best_rate(records, backend, scene, res, cams=None) -> float | None:
    rates = [r.silhouettes_per_s for r in records if r.kind == "render" and r.backend == backend and r.scene == scene
             and (r.width, r.height) == res and (cams is None or r.cameras == cams) and r.silhouettes_per_s]
    return max(rates) if rates else None


def _search_fps(records: Sequence[BenchRecord], label: str, scene: str, loaded: bool) -> BenchRecord | None:
    found = [r for r in records if r.kind == "search" and r.optimizer == label and r.scene == scene and not r.error
             and (r.load > 0) == loaded]
    return found[0] if found else None


def _search_targets(records: Sequence[BenchRecord]) -> list[SpeedTarget]:
    """The targets of tracking on a shared machine: frame rates idle and loaded, and searches at engine speed."""
    out: list[SpeedTarget] = []

    def add(what: str, wanted: str, reached: float | None, ok: object, unit: str, detail: str = "") -> None:
        out.append(SpeedTarget(what, wanted, reached, None if reached is None else bool(ok), unit, detail))

    def ratio(a: float | None, b: float | None) -> float | None:
        return a / b if a and b else None

    loads = sorted({r.load for r in records if r.kind == "search" and r.load})
    busy = (f"beside {loads[0]} busy process{'es' if loads[0] > 1 else ''}" if loads
            else "beside busy processes")
    wanted = (("paper preset, 150 renders", "hand", 2, 300, None), ("PSO 64 x 25", "hand", 2, 40, 20),
              ("PSO 64 x 25", "body", 3, 45, 22))
    for label, scene, cams, idle_min, loaded_min in wanted:
        idle, loaded = _search_fps(records, label, scene, False), _search_fps(records, label, scene, True)
        fps_idle = idle.tracking_fps if idle else None
        fps_loaded = loaded.tracking_fps if loaded else None
        what = f"{label}, {scene}, {cams} cameras, 80x60"
        add(f"{what}, idle", f">= {idle_min} frames/s", fps_idle, fps_idle and fps_idle >= idle_min, "frames/s")
        if loaded_min is None:
            share = ratio(fps_loaded, fps_idle)
            add(f"{what}, {busy} / idle", ">= 0.5x", share, share and share >= 0.5, "x",
                f"{fps_loaded:,.0f} frames/s loaded" if fps_loaded else "")
        else:
            add(f"{what}, {busy}", f">= {loaded_min} frames/s", fps_loaded, fps_loaded and fps_loaded >= loaded_min,
                "frames/s", f"{ratio(fps_loaded, fps_idle):.2f}x idle" if fps_loaded and fps_idle else "")
    pso = _search_fps(records, "PSO 64 x 25", "hand", False)
    for label in ("CMA-ES, 1600 renders", "random search, 1600 renders"):
        other = _search_fps(records, label, "hand", False)
        share = ratio(other.renders_per_s if other else None, pso.renders_per_s if pso else None)
        add(f"{label.split(',')[0]} / PSO renders/s, hand, 1600 renders/frame, same run", ">= 0.7x", share,
            share and share >= 0.7, "x", f"{other.renders_per_s:,.0f} vs {pso.renders_per_s:,.0f} renders/s"
            if share and other and pso else "")
    bare = next((r for r in records if r.kind == "count" and r.load == 0 and not r.error), None)
    share = ratio(pso.renders_per_s if pso else None, bare.renders_per_s if bare else None)
    add(f"PSO renders/s in the tracker / the bare renderer's at batch {_COUNT_BATCH}, hand", ">= 0.7x", share,
        share and share >= 0.7, "x", f"bare: {bare.renders_per_s:,.0f} counts/s" if share and bare else "")
    cold = next((r for r in records if r.kind == "compile" and r.cache and r.cache.startswith("empty")
                 and r.tracking_fps), None)
    main = _search_fps(records, "paper preset, 150 renders", "hand", False)
    share = ratio(cold.tracking_fps if cold else None, main.tracking_fps if main else None)
    add("main job's frame rate in a fresh environment (compiling) / warm", ">= 0.7x", share, share and share >= 0.7,
        "x", f"{cold.tracking_fps:,.0f} vs {main.tracking_fps:,.0f} frames/s" if share and cold and main else "")
    return out


def check_targets(records: Sequence[BenchRecord]) -> list[SpeedTarget]:
    """The fast engine's targets, each with the figure these records reach."""
    out: list[SpeedTarget] = []

    def add(what: str, wanted: str, reached: float | None, ok: object, unit: str, detail: str = "") -> None:
        out.append(SpeedTarget(what, wanted, reached, None if reached is None else bool(ok), unit, detail))

    hand80 = _best_rate(records, "fast", "hand", (80, 60), 3)
    add("fast, hand 80x60, 3 cameras, batched", ">= 100,000 images/s", hand80, hand80 and hand80 >= 100_000,
        "images/s")
    for other, factor in (("mujoco", 100), ("raycast", 50)):
        rate = _best_rate(records, other, "hand", (80, 60), 3)
        ratio = hand80 / rate if hand80 and rate else None
        add(f"fast / {other}, hand 80x60, same run", f">= {factor}x", ratio, ratio and ratio >= factor, "x",
            f"{other}: {rate:,.0f} images/s" if rate else "")
    hand160 = _best_rate(records, "fast", "hand", (160, 120), 3)
    add("fast, hand 160x120, 3 cameras, batched", ">= 30,000 images/s", hand160, hand160 and hand160 >= 30_000,
        "images/s")
    body80 = _best_rate(records, "fast", "body", (80, 60), 3)
    ratio = body80 / hand80 if body80 and hand80 else None
    add("fast, body / hand, 80x60", ">= 0.9x", ratio, ratio and ratio >= 0.9, "x",
        f"body: {body80:,.0f} images/s" if body80 else "")
    agreement = [r for r in records if r.kind == "agreement" and r.backend == "fast" and r.iou_vs_mujoco is not None
                 and r.iou_min_vs_mujoco is not None]
    for r in agreement:
        assert r.iou_vs_mujoco is not None and r.iou_min_vs_mujoco is not None
        add(f"fast vs mujoco IoU, {r.scene} {r.width}x{r.height}, {r.poses} poses", ">= 0.99 mean, >= 0.97 min",
            r.iou_vs_mujoco, r.iou_vs_mujoco >= 0.99 and r.iou_min_vs_mujoco >= 0.97, "mean",
            f"min {r.iou_min_vs_mujoco:.4f}; {r.pixels_differing_from_raycast} pixels differ from raycast")
    out += _search_targets(records)
    env = {r.backend: r.env_steps_per_s for r in records if r.kind == "env" and r.env_steps_per_s}
    steps = env.get("fast")
    ratio = steps / ENV_STEPS_BEFORE if steps else None
    same_run = f"; {steps / env['raycast']:.1f}x raycast in this run" if steps and "raycast" in env else ""
    add("env.step, hand, 2 cameras, 80x60 (vs before the fast engine)", ">= 10x", ratio, ratio and ratio >= 10, "x",
        f"{steps:,.0f} steps/s vs {ENV_STEPS_BEFORE:,.0f} on the development machine{same_run}" if steps else "")
    return out


# --- text ----------------------------------------------------------------------------------------------
def format_report(records: Sequence[BenchRecord]) -> str:
    """Tables of the records, with each backend as a ratio of ``mujoco``'s rate, then the targets."""
    lines: list[str] = []
    compile_recs = [r for r in records if r.kind == "compile"]
    for r in compile_recs:
        if r.error:
            lines.append(f"fast backend, first render with an empty numba cache failed: {r.error}")
        else:
            lines.append(f"fast backend, first render: {r.first_call_s:.2f} s (numba cache {r.cache})")
    head = (f"{'backend':<8} {'scene':<5} {'res':>8} {'cams':>4} {'batch':>5} {'images/s':>10} {'x mujoco':>9} "
            f"{'IoU vs mujoco':>13}")
    lines += ["", head, "-" * len(head)]
    renders = [r for r in records if r.kind == "render"]
    for r in renders:
        res = f"{r.width}x{r.height}"
        if r.error:
            lines.append(f"{r.backend:<8} {r.scene:<5} {res:>8} {r.cameras:>4} {r.batch:>5}   unavailable: {r.error}")
            continue
        ref = _best_rate(renders, _REFERENCE, r.scene, (r.width, r.height), r.cameras)
        rate = r.silhouettes_per_s or 0.0
        ratio = f"{rate / ref:.1f}" if ref else "-"
        iou_text = "-" if r.iou_vs_mujoco is None else f"{r.iou_vs_mujoco:.4f}"
        lines.append(f"{r.backend:<8} {r.scene:<5} {res:>8} {r.cameras:>4} {r.batch:>5} "
                     f"{rate:>10,.0f} {ratio:>9} {iou_text:>13}")
    agreement = [r for r in records if r.kind == "agreement"]
    if agreement:
        head = (f"{'backend':<8} {'scene':<5} {'res':>8} {'poses':>5} {'IoU mean':>9} {'IoU min':>8} "
                f"{'px != raycast':>13}")
        lines += ["", "agreement (3 cameras)", head, "-" * len(head)]
        for r in agreement:
            if r.error:
                lines.append(f"{r.backend:<8} {r.scene:<5}   unavailable: {r.error}")
                continue
            mean = "-" if r.iou_vs_mujoco is None else f"{r.iou_vs_mujoco:.4f}"
            low = "-" if r.iou_min_vs_mujoco is None else f"{r.iou_min_vs_mujoco:.4f}"
            diff = "-" if r.pixels_differing_from_raycast is None else f"{r.pixels_differing_from_raycast}"
            lines.append(f"{r.backend:<8} {r.scene:<5} {f'{r.width}x{r.height}':>8} {r.poses:>5} {mean:>9} {low:>8} "
                         f"{diff:>13}")
    loops = [r for r in records if r.kind in ("tracking", "env", "tracking/env")]
    if loops:
        lines += ["", "loops (hand, 2 cameras, 80x60)"]
        for r in loops:
            if r.error:
                lines.append(f"  {r.backend:<8} unavailable: {r.error}")
            elif r.kind == "tracking":
                lines.append(f"  {r.backend:<8} tracking {r.tracking_fps:8.1f} frames/s  (paper preset, "
                             f"{r.renders_used_per_frame:.1f} of {r.renders_per_frame} renders per frame used)")
            else:
                lines.append(f"  {r.backend:<8} env.step {r.env_steps_per_s:8,.0f} steps/s")
    searches = [r for r in records if r.kind in ("search", "count")]
    if searches:
        lines += ["", "searches, fast backend, 80x60 (load: busy processes beside)"]
        for r in searches:
            if r.error:
                lines.append(f"  {r.optimizer or r.kind}: unavailable: {r.error}")
            elif r.kind == "count":
                name = f"bare renderer, batch {r.batch}"
                lines.append(f"  {name:<28} {r.scene:<5} {r.cameras} cams load {r.load}  "
                             f"{r.renders_per_s:>9,.0f} counts/s")
            else:
                lines.append(f"  {r.optimizer:<28} {r.scene:<5} {r.cameras} cams load {r.load}  {r.tracking_fps:7.1f} "
                             f"frames/s {r.renders_per_s:>9,.0f} renders/s ({r.renders_used_per_frame:.0f} of "
                             f"{r.renders_per_frame} per frame)")
    lines += ["", "targets"]
    for t in check_targets(records):
        mark = {True: "PASS", False: "MISS", None: "n/a "}[t.passed]
        lines.append(f"  {mark} {t.what}: {t.reached_text()} (wanted {t.wanted}){'; ' + t.detail if t.detail else ''}")
    return "\n".join(lines)


def format_markdown(records: Sequence[BenchRecord]) -> str:
    """The README's speed section: rates per backend (3 cameras, best batch), agreement, loops and targets."""
    renders = [r for r in records if r.kind == "render" and not r.error]
    columns = sorted({(r.scene, r.width, r.height) for r in renders}, key=lambda k: (k[0] != "hand", k[0], k[1]))
    backends = list(dict.fromkeys(r.backend for r in renders))
    lines = []
    machines = [r.description for r in records if r.kind == "machine"]
    if machines:
        lines += [f"Measured on: {machines[0]}.", ""]
    lines.append("| backend | " + " | ".join(f"{s} {w}x{h}" for s, w, h in columns) + " |")
    lines.append("| --- |" + " --- |" * len(columns))
    for backend in backends:
        cells = []
        for scene, w, h in columns:
            rate = _best_rate(renders, backend, scene, (w, h), 3)
            ref = _best_rate(renders, _REFERENCE, scene, (w, h), 3)
            ratio = f" ({rate / ref:,.0f}x)" if rate and ref and backend != _REFERENCE else ""
            cells.append("-" if rate is None else f"{rate:,.0f}{ratio}")
        lines.append(f"| `{backend}` | " + " | ".join(cells) + " |")
    agreement = [r for r in records if r.kind == "agreement" and not r.error]
    if agreement:
        lines += ["", "| backend | scene | resolution | poses | IoU vs mujoco, mean | min | pixels differing from "
                      "raycast |", "| --- | --- | --- | --- | --- | --- | --- |"]
        for r in agreement:
            if r.backend == _REFERENCE:
                continue
            mean, low = (("-", "-") if r.iou_vs_mujoco is None else
                         (f"{r.iou_vs_mujoco:.4f}", f"{r.iou_min_vs_mujoco:.4f}"))
            diff = ("-" if r.pixels_differing_from_raycast is None else
                    f"{r.pixels_differing_from_raycast} of {r.poses * 3 * r.width * r.height:,}")
            lines.append(f"| `{r.backend}` | {r.scene} | {r.width}x{r.height} | {r.poses} | {mean} | {low} | {diff} |")
    loops = {r.backend: r for r in records if r.kind == "tracking" and not r.error}
    envs = {r.backend: r for r in records if r.kind == "env" and not r.error}
    if loops or envs:
        lines += ["", "| backend | tracking, frames/s | env.step, steps/s |", "| --- | --- | --- |"]
        for backend in backends:
            fps = f"{loops[backend].tracking_fps:,.1f}" if backend in loops else "-"
            steps = f"{envs[backend].env_steps_per_s:,.0f}" if backend in envs else "-"
            lines.append(f"| `{backend}` | {fps} | {steps} |")
    search = [r for r in records if r.kind == "search" and not r.error and r.load == 0]
    if search:
        loads = sorted({r.load for r in records if r.kind == "search" and r.load})
        busy = f"beside {loads[0]} busy" if loads else "loaded"
        lines += ["", f"| search (fast, 80x60) | scene | cameras | renders/frame | frames/s idle | frames/s {busy} | "
                      f"loaded / idle | renders/s idle |", "| --- | --- | --- | --- | --- | --- | --- | --- |"]
        for r in search:
            other = _search_fps(records, r.optimizer or "", r.scene, True)
            loaded = f"{other.tracking_fps:,.1f}" if other and other.tracking_fps else "-"
            share = f"{other.tracking_fps / r.tracking_fps:.2f}x" if other and other.tracking_fps and r.tracking_fps \
                else "-"
            lines.append(f"| {r.optimizer} | {r.scene} | {r.cameras} | {r.renders_used_per_frame:,.0f} of "
                         f"{r.renders_per_frame:,} | {r.tracking_fps:,.1f} | {loaded} | {share} | "
                         f"{r.renders_per_s:,.0f} |")
    lines += ["", "| target | wanted | reached |", "| --- | --- | --- |"]
    for t in check_targets(records):
        mark = {True: " (yes)", False: " (**no**)", None: ""}[t.passed]
        lines.append(f"| {t.what} | {t.wanted} | {t.reached_text()}{mark} |")
    compiles = [r for r in records if r.kind == "compile" and not r.error]
    for r in compiles:
        lines += ["", f"First `fast` render: {r.first_call_s:.2f} s (numba cache {r.cache})."]
    return "\n".join(lines) + "\n"
