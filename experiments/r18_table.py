"""The final table of issue 18 from runs/r18/final.jsonl (experiments/r18_final.py): mean over seeds per
(method, scenario): joint error (mm), IoU, moving-DOF error (deg), lost frames, frames/s, renders per frame;
for fig10 the largest arm-DOF error at frame 42 (deg)."""

from __future__ import annotations

import json
import sys
from collections import defaultdict

import numpy as np

rows = [json.loads(line) for line in open(sys.argv[1] if len(sys.argv) > 1 else "runs/r18/final.jsonl")]
cells: dict[tuple[str, str], list[dict]] = defaultdict(list)
order: list[str] = []
for r in rows:
    cells[(r["label"], r["scenario"])].append(r)
    if r["label"] not in order:
        order.append(r["label"])
scenarios = ["body13", "grab", "flexion", "random3", "fig10", "body131", "body0101"]


def cell(rs: list[dict], scenario: str) -> str:
    m = lambda k: float(np.mean([r[k] for r in rs]))  # noqa: E731
    all_dofs = f" (all DOFs {m('mean_dof_error_deg'):.2f})" if scenario in ("flexion", "random3") else ""
    base = (f"{m('mean_joint_error_mm'):.0f} mm, IoU {m('mean_iou'):.3f}, {m('mean_moving_dof_error_deg'):.1f} deg"
            f"{all_dofs}, lost {m('lost_frames'):g}, {m('frames_per_second'):.1f} f/s, {m('mean_renders_used'):.0f} r")
    if scenario == "fig10":
        worst = [r["fig10_max_err_deg"] for r in rs]
        base += f", arm max {np.mean(worst):.0f} deg ({sum(w <= 10 for w in worst)}/{len(rs)} within 10)"
    return base + (f" [n={len(rs)}]" if len(rs) != 3 else "")


print("| method | " + " | ".join(scenarios) + " |")
print("| --- |" + " --- |" * len(scenarios))
for label in order:
    print(f"| {label} | " + " | ".join(cell(cells[(label, s)], s) if cells.get((label, s)) else "-" for s in scenarios)
          + " |")
