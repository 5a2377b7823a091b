"""Scenarios of issue 18 (search methods that hold real motion) and a runner that logs each run as JSON.

Every scenario is a RunConfig through the public API (silenv.build(...).track().summary()). Use:
    python experiments/r18_harness.py SCENARIO METHOD BUDGET [SEEDS] [--opts JSON] [--log FILE]
or import :func:`run` and :data:`SCENARIOS`.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import silenv
from silenv.loop import FrameHook

DATA = Path(os.environ.get("SILENV_DATA", Path(__file__).resolve().parents[2] / "shared" / "data"))
MOCAP, HAND = DATA / "mocap", DATA / "hand"
REAL = {"resolution": "80x60", "fps": 10, "frames": 30, "init_noise": 2.0}

SCENARIOS: dict[str, dict] = {
    # the README's Results settings: 80x60, 10 Hz, 30 frames, 2 steps per DOF off the true first pose
    "body13": {**REAL, "scene": "body", "cameras": 3, "start_s": 2.0,
               "sequence": f"bvh:{MOCAP / 'cmu_13_26_direct_traffic_wave.bvh'}"},
    "body131": {**REAL, "scene": "body", "cameras": 3, "sequence": f"bvh:{MOCAP / 'cmu_131_01_start_walk_stop.bvh'}"},
    "body0101": {**REAL, "scene": "body", "cameras": 3, "sequence": f"bvh:{MOCAP / 'cmu_01_01_forward_jumps.bvh'}"},
    # diagnostics: one frame of 13_26 from 2 steps per DOF off its true pose (a static problem)
    "static13": {**REAL, "scene": "body", "cameras": 3, "start_s": 2.0, "frames": 1,
                 "sequence": f"bvh:{MOCAP / 'cmu_13_26_direct_traffic_wave.bvh'}"},
    "grab": {**REAL, "scene": "hand", "cameras": 2, "sequence": f"leap:{HAND / 'leap_grab.json'}"},
    "grab3": {**REAL, "scene": "hand", "cameras": 3, "sequence": f"leap:{HAND / 'leap_grab.json'}"},
    # the demo's setting (make demo): hand, flexion, 2 cameras, 60 frames, from the true pose
    "flexion": {"scene": "hand", "cameras": 2, "sequence": "flexion", "frames": 60, "resolution": "80x60"},
    "random3": {"scene": "hand", "cameras": 3, "sequence": "random", "frames": 60, "resolution": "80x60"},
    # the paper's Figure 10 study (experiments/paper.py): arm-raise, 3 cameras, 10 Hz, every frame, true start
    "fig10": {"scene": "body", "cameras": 3, "sequence": "arm-raise", "fps": 10, "frames": None, "resolution": "80x60"},
}
FIG10_DOFS = ("left_shoulder_flex", "left_shoulder_abd", "left_shoulder_rot", "left_elbow",
              "right_shoulder_flex", "right_shoulder_abd", "right_shoulder_rot", "right_elbow")
FIG10_FRAME = 42
KEYS = ("mean_joint_error_mm", "mean_iou", "min_iou", "mean_moving_dof_error_deg", "mean_dof_error_deg",
        "lost_frames", "frames_per_second", "mean_renders_used", "mean_pixel_error")


def resolve_groups(scenario: str, options: dict | None) -> dict:
    """``"groups": "limbs"`` becomes the scene's kinematic chains (experiments/r18_groups.py) as DOF names."""
    options = dict(options or {})
    if options.get("groups") == "limbs":
        from r18_groups import limb_groups

        options["groups"] = limb_groups(silenv.load_scene(SCENARIOS[scenario]["scene"], cameras=1))
    return options


class TruthHook(FrameHook):
    """A diagnostic: propose the true pose of the previous frame (``lag=1``) or of this one (``lag=0``)."""

    def __init__(self, sequence, lag: int = 1):
        self.sequence, self.lag = sequence, lag

    def propose(self, frame: int, pose: np.ndarray, error: float) -> np.ndarray | None:
        truth = self.sequence.truth(max(0, frame - self.lag))
        return None if truth is None else truth[None]


def run(scenario: str, method: str, budget: int, seed: int = 0, options: dict | None = None,
        preset: str | None = None, oracle_lag: int | None = None, **extra) -> dict:
    """One run; returns the summary's headline keys (and, for fig10, the arm DOF errors at frame 42).

    ``oracle_lag``: a diagnostic that proposes the true pose of ``oracle_lag`` frames ago at each frame start.
    """
    options = resolve_groups(scenario, options)
    config = silenv.RunConfig(**{**SCENARIOS[scenario], **extra}, optimizer=method, preset=preset,
                              optimizer_options=dict(options or {}), renders_per_frame=int(budget), seed=seed)
    built = silenv.build(config)
    if oracle_lag is not None:
        built = silenv.build(config, hooks=[TruthHook(built.sequence, oracle_lag)])
    result = built.track()
    s = result.summary()
    out = {"scenario": scenario, "method": method, "preset": preset,
           "options": {k: v for k, v in options.items() if k != "groups"}, "budget": budget,
           "groups_limbs": isinstance((options or {}).get("groups"), list),
           "seed": seed, **{k: s.get(k) for k in KEYS}, "threads": s.get("threads"), **extra}
    if oracle_lag is not None:
        out["oracle_lag"] = oracle_lag
    if scenario == "fig10":
        names = list(built.model.scene.pose_space.names) if hasattr(built.model, "scene") else None
        names = names or list(result.scene.pose_space.names)
        pose, truth = result.records[FIG10_FRAME].pose, result.records[FIG10_FRAME].truth
        out["fig10_err_deg"] = {d: round(float(np.degrees(abs(pose[names.index(d)] - truth[names.index(d)]))), 1)
                                for d in FIG10_DOFS}
        out["fig10_max_err_deg"] = max(out["fig10_err_deg"].values())
    out["per_frame_iou"] = [round(float(x), 3) for x in result.ious]
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("scenario", nargs="+")
    ap.add_argument("--method", required=True)
    ap.add_argument("--budget", type=int, required=True)
    ap.add_argument("--seeds", default="0")
    ap.add_argument("--opts", default="{}")
    ap.add_argument("--preset", default=None)
    ap.add_argument("--log", default="runs/r18/log.jsonl")
    ap.add_argument("--extra", default="{}")
    a = ap.parse_args()
    Path(a.log).parent.mkdir(parents=True, exist_ok=True)
    for scenario in a.scenario:
        rows = []
        for seed in [int(s) for s in a.seeds.split(",")]:
            t = time.time()
            r = run(scenario, a.method, a.budget, seed, json.loads(a.opts), a.preset, **json.loads(a.extra))
            r["wall"] = round(time.time() - t, 1)
            rows.append(r)
            with open(a.log, "a") as fh:
                fh.write(json.dumps(r) + "\n")
            print(scenario, seed, {k: (round(v, 3) if isinstance(v, float) else v) for k, v in r.items()
                                   if k in KEYS or k.startswith("fig10_max")}, flush=True)
        if len(rows) > 1:
            m = {k: round(float(np.mean([r[k] for r in rows])), 3) for k in KEYS}
            print("MEAN", scenario, a.method, a.opts, a.budget, m, flush=True)


if __name__ == "__main__":
    main()
