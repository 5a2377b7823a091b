"""Run several (scenario, method, options, budget, seeds) in one process (the recordings convert once).

    python experiments/r18_batch.py '[["body13", "annealed-pf", {"partition": true}, 5000, [0]], ...]'
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import r18_harness as h  # noqa: E402

LOG = Path("runs/r18/log.jsonl")


def main() -> None:
    jobs = json.loads(sys.argv[1])
    tag = sys.argv[2] if len(sys.argv) > 2 else ""
    LOG.parent.mkdir(parents=True, exist_ok=True)
    for job in jobs:
        scenario, method, options, budget, seeds = job[:5]
        preset = job[5] if len(job) > 5 else None
        extra = job[6] if len(job) > 6 else {}
        rows = []
        for seed in seeds:
            t = time.time()
            r = h.run(scenario, method, budget, seed, options, preset, **extra)
            r["wall"], r["tag"] = round(time.time() - t, 1), tag
            rows.append(r)
            with LOG.open("a") as fh:
                fh.write(json.dumps(r) + "\n")
        m = {k: round(float(np.mean([r[k] for r in rows])), 3) for k in
             ("mean_joint_error_mm", "mean_iou", "min_iou", "mean_moving_dof_error_deg", "mean_dof_error_deg",
              "lost_frames", "frames_per_second", "mean_pixel_error")}
        f10 = f" fig10max={np.mean([r['fig10_max_err_deg'] for r in rows]):.1f}" if scenario == "fig10" else ""
        print(f"{scenario:8s} {method}{'/' + preset if preset else ''} {json.dumps(options)} b={budget} "
              f"seeds={seeds} mm={m['mean_joint_error_mm']:.1f} iou={m['mean_iou']:.3f} min={m['min_iou']:.2f} "
              f"mov={m['mean_moving_dof_error_deg']:.2f} dof={m['mean_dof_error_deg']:.2f} lost={m['lost_frames']:g} "
              f"px={m['mean_pixel_error']:.0f} fps={m['frames_per_second']:.1f}{f10}", flush=True)


if __name__ == "__main__":
    main()
