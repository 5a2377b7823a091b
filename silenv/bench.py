"""Renderer benchmark: silhouettes per second and agreement with MuJoCo's renderer, side by side.

For every backend x scene x resolution x camera count x batch size it renders the same random poses
(``PoseSpace.sample``, seeded) and reports camera images per second, kinematics and pose mapping
included, and the IoU of its silhouettes against the ``mujoco`` backend's on those poses.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass

import numpy as np

from silenv.errors import iou
from silenv.rendering import available_backends, make_renderer
from silenv.scene import load_scene

__all__ = ["BenchRecord", "run_benchmark", "format_table"]

_REFERENCE = "mujoco"


@dataclass
class BenchRecord:
    backend: str
    scene: str
    width: int
    height: int
    cameras: int
    batch: int
    poses: int
    seconds: float
    silhouettes_per_s: float
    iou_vs_mujoco: float | None
    error: str | None = None

    def to_dict(self) -> dict:
        return asdict(self)


def _time_renders(renderer, poses: np.ndarray, batch: int, min_seconds: float) -> tuple[np.ndarray, float, int]:
    """Render ``poses`` in calls of ``batch``, repeating until ``min_seconds``; returns the first pass too."""
    renderer.render(poses[:batch])  # warm-up: contexts, threads, caches
    first = np.concatenate([renderer.render(poses[i : i + batch]) for i in range(0, len(poses), batch)])
    start, rendered = time.perf_counter(), 0
    while True:
        for i in range(0, len(poses), batch):
            renderer.render(poses[i : i + batch])
        rendered += len(poses)
        elapsed = time.perf_counter() - start
        if elapsed >= min_seconds:
            return first, elapsed, rendered


def run_benchmark(backends: Sequence[str] | None = None, scenes: Sequence[str] = ("hand", "body"),
                  resolutions: Sequence[tuple[int, int]] = ((80, 60), (160, 120)),
                  cameras: Sequence[int] = (1, 2, 3), batches: Sequence[int] = (1, 16), n_poses: int = 32,
                  min_seconds: float = 0.5, seed: int = 0, progress=None) -> list[BenchRecord]:
    """Measure every combination; a backend that fails to start yields records with ``error`` set."""
    backends = list(backends or available_backends())
    if _REFERENCE in backends:  # the reference goes first so the others can be compared with it
        backends.remove(_REFERENCE)
        backends.insert(0, _REFERENCE)
    records: list[BenchRecord] = []
    for scene_name in scenes:
        for n_cam in cameras:
            scene = load_scene(scene_name, cameras=n_cam)
            poses = scene.pose_space.sample(np.random.default_rng(seed), n_poses)
            for width, height in resolutions:
                reference = None
                for backend in backends:
                    for batch in batches:
                        rec = BenchRecord(backend, scene_name, width, height, n_cam, batch, 0, 0.0, 0.0, None)
                        try:
                            with make_renderer(scene, backend, (width, height)) as renderer:
                                sils, elapsed, rendered = _time_renders(renderer, poses, batch, min_seconds)
                        except Exception as exc:  # a backend that cannot run here is reported, not fatal
                            rec.error = f"{type(exc).__name__}: {exc}"
                            records.append(rec)
                            continue
                        if backend == _REFERENCE and reference is None:
                            reference = sils
                        rec.poses, rec.seconds = rendered, elapsed
                        rec.silhouettes_per_s = rendered * n_cam / elapsed
                        if reference is not None:
                            rec.iou_vs_mujoco = float(np.mean(iou(sils, reference)))
                        records.append(rec)
                        if progress is not None:
                            progress(rec)
    return records


def format_table(records: Sequence[BenchRecord]) -> str:
    head = f"{'backend':<9} {'scene':<5} {'res':>8} {'cams':>4} {'batch':>5} {'sil/s':>9} {'IoU vs mujoco':>13}"
    lines = [head, "-" * len(head)]
    for r in records:
        res = f"{r.width}x{r.height}"
        if r.error:
            lines.append(f"{r.backend:<9} {r.scene:<5} {res:>8} {r.cameras:>4} {r.batch:>5}   unavailable: {r.error}")
            continue
        iou_text = "-" if r.iou_vs_mujoco is None else f"{r.iou_vs_mujoco:.4f}"
        lines.append(f"{r.backend:<9} {r.scene:<5} {res:>8} {r.cameras:>4} {r.batch:>5} "
                     f"{r.silhouettes_per_s:>9.0f} {iou_text:>13}")
    return "\n".join(lines)
