"""The final table of issue 18: every search family on every target setting, seeds 0-2.

    python experiments/r18_final.py [--seeds 0,1,2] [--only LABEL,...] [--out runs/r18/final.jsonl]

Each row is one (method, scenario, seed) run through the public API (experiments/r18_harness.py); the table
(mean over seeds) is printed as markdown at the end, with the renderer's own rate (body, 3 cameras, batches
of 64, measured before and after) so that frames/s can be read against the state of the machine.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import r18_harness as h  # noqa: E402

import silenv  # noqa: E402

LIMBS = "limbs"  # the kinematic chains (r18_groups.limb_groups), resolved per scene by the harness
SCENARIOS = ["body13", "grab", "flexion", "random3", "fig10", "body131", "body0101"]
BODY = {"body13", "fig10", "body131", "body0101"}


def budget(table: dict[str, int], scenario: str) -> int:
    if scenario in table:
        return table[scenario]
    return table["body"] if scenario in BODY else table["hand"]


# label, optimizer, preset, options, budgets ("flexion" is the demo's setting at 150 renders)
METHODS = [
    ("greedy paper", "hierarchical-greedy", None, {}, {"body": 150, "hand": 150}),
    ("greedy budget", "hierarchical-greedy", "budget", {}, {"body": 1000, "hand": 1000, "flexion": 150}),
    ("PSO forth 64x25", "pso", "forth", {}, {"body": 1600, "hand": 1600, "flexion": 150}),
    ("PSO forth-hierarchical 64x25", "pso", "forth-hierarchical", {}, {"body": 1600, "hand": 1600, "flexion": 150}),
    ("APF", "annealed-pf", None, {}, {"body": 4000, "hand": 2000, "flexion": 150}),
    ("APF partitioned (limbs)", "annealed-pf", "partitioned", {"groups": LIMBS},
     {"body": 4000, "hand": 2000, "flexion": 150}),
    ("staged (limbs)", "staged-search", None, {"groups": LIMBS}, {"body": 4000, "hand": 2000, "flexion": 150}),
    ("staged (limbs) 3000", "staged-search", None, {"groups": LIMBS}, {"body": 3000, "hand": 1500, "flexion": 150}),
    ("staged (limbs), blocks of 64", "staged-search", None,
     {"groups": LIMBS, "stages": [["blocks", 0.3, {"layers": 3, "rounds": 1, "broad": 0.5, "batch": 64}],
                                  ["cma", 0.6, {"sigma": 1.0, "forget": 0.0}], ["polish", 0.1, {}]]},
     {"body": 4000, "hand": 2000, "flexion": 150}),
    ("staged (limbs), 2 hypotheses", "staged-search", None, {"groups": LIMBS, "hypotheses": 2},
     {"body": 4000, "hand": 2000, "flexion": 150}),
]


def renderer_rate() -> float:
    """Poses per second of the bare renderer: body, 3 cameras, 80x60, batches of 64 (counts against a target)."""
    from silenv.objective import Objective

    scene = silenv.load_scene("body", cameras=3)
    r = silenv.make_renderer(scene, resolution=(80, 60))
    r.warm_up()
    obj = Objective(r, "xor", None)
    obj.set_target(r.render(scene.pose_space.default))
    rng = np.random.default_rng(0)
    batches = [scene.pose_space.clip(scene.pose_space.default + rng.normal(0, 2, (64, 28)) * scene.pose_space.steps)
               for _ in range(60)]
    t = time.perf_counter()
    for X in batches:
        obj.evaluate(X)
    return 64 * len(batches) / (time.perf_counter() - t)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--only", default="", help="method labels separated by |")
    ap.add_argument("--scenarios", default=",".join(SCENARIOS))
    ap.add_argument("--out", default="runs/r18/final.jsonl")
    a = ap.parse_args()
    seeds = [int(s) for s in a.seeds.split(",")]
    only = set(a.only.split("|")) if a.only else None  # labels hold commas
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    print(f"renderer alone: {renderer_rate():,.0f} poses/s (body, 3 cameras, batches of 64)", flush=True)
    for label, name, preset, options, budgets in METHODS:
        if only and label not in only:
            continue
        for scenario in a.scenarios.split(","):
            b = budget(budgets, scenario)
            for seed in seeds:
                t = time.time()
                r = h.run(scenario, name, b, seed, options, preset)
                r.update(label=label, wall=round(time.time() - t, 1))
                with out.open("a") as fh:
                    fh.write(json.dumps(r) + "\n")
            print(f"{label:30s} {scenario:8s} done", flush=True)
    print(f"renderer alone: {renderer_rate():,.0f} poses/s (body, 3 cameras, batches of 64)", flush=True)


if __name__ == "__main__":
    main()
