"""The tracking networks tried for learned:hand (issue 21), each tracking the same 30 held-back motions.

    .venv/bin/python experiments/learned_tracking_variants.py [--out runs/learned_tracking_variants]

Trains each recipe of :data:`VARIANTS` into ``OUT/NAME`` where that folder holds no network yet (2 cameras,
80x60, ``silenv train --algo proposal`` with these options; 2 to 10 minutes each with 2 threads, about 40
minutes for all), then tracks hand ``random`` motions of seeds 10-39 at 50 renders per frame with each and with
the greedy search (60 frames; about 4 minutes) and prints, and writes to ``OUT/variants.md``, the mean joint
error and IoU over the 30 motions and the joint error's ratio to the greedy search's. Retraining a network (its
folder deleted) reruns the sweep: a run is known by its folder's name, not by the network in it. Seeds 10-39
are the motions the shipped recipe was chosen on; ``experiments/learned_tracking_hand.yaml`` measures it on
others (40-69).

A recipe trains the same network with 1 or 2 threads (the same random draws; checked bit for bit here), but
another draw of the same recipe tracks differently by up to 0.7 mm here, as much as the recipes differ.
"""

from __future__ import annotations

import argparse
import shutil
from pathlib import Path

import pandas as pd

from silenv.experiments.sweep import read_results, results_table, run_sweep, sweep_from_dict
from silenv.experiments.sweep_report import markdown_table
from silenv.learning.proposal import train_proposal

BASE = {"spread": [3, 4, 1], "iterations": 3}
VARIANTS = {  # name: (description, training options)
    "b3000x64": ("3,000 batches of 64 (shipped first)", {"steps": 3000, "batch": 64}),
    "b3000x64-scales3": ("3,000 x 64, scales [0.5, 3]", {"steps": 3000, "batch": 64, "scales": [0.5, 3]}),
    "b4000x128": ("4,000 x 128 (shipped before)", {"steps": 4000, "batch": 128}),
    "b4000x128-scales3": ("4,000 x 128, scales [0.5, 3]", {"steps": 4000, "batch": 128, "scales": [0.5, 3]}),
    "b4000x128-scales5": ("4,000 x 128, scales [0.5, 5]", {"steps": 4000, "batch": 128, "scales": [0.5, 5]}),
    "b6000x128": ("6,000 x 128", {"steps": 6000, "batch": 128}),
    "b4000x128-root500": ("4,000 x 128, root_steps 500 (shipped)", {"steps": 4000, "batch": 128, "root_steps": 500}),
}
SEEDS = list(range(10, 40))
GREEDY = "hierarchical-greedy"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="runs/learned_tracking_variants", help="folder for the networks and runs")
    args = parser.parse_args()
    out = Path(args.out).resolve()
    for name, (_, options) in VARIANTS.items():
        if not (out / name / "proposal.json").is_file():
            result = train_proposal(out / name, scene="hand", cameras=2, resolution="80x60", **{**BASE, **options})
            print(f"{name}: trained in {result.settings['training_seconds'] / 60:.1f} min")
            shutil.rmtree(out / "sweep", ignore_errors=True)  # a run's id names the folder, not the network in it
    methods = [{"optimizer": f"learned:{out / name}"} for name in VARIANTS] + [{"optimizer": GREEDY}]
    sweep = sweep_from_dict({"name": "learned:hand variants", "seeds": SEEDS, "grid": {"method": methods},
                             "base": {"scene": "hand", "cameras": 2, "resolution": "80x60", "sequence": "random",
                                      "frames": 60, "renders_per_frame": 50}}, out)
    run_sweep(sweep, out / "sweep", retry_failed=True)
    rows = pd.DataFrame(results_table(sweep, read_results(out / "sweep")))  # the last record of each run
    failed = rows[rows["status"] != "done"]
    if len(failed):
        raise SystemExit(f"{len(failed)} runs failed ({failed['message'].iloc[0]}); run this again to retry them")
    means = rows.groupby("config.optimizer")[["mean_joint_error_mm", "mean_iou"]].mean()
    means.columns = ["joint", "iou"]
    greedy = means.loc[GREEDY, "joint"]
    names = {f"learned:{out / name}": description for name, (description, _) in VARIANTS.items()} | {GREEDY: GREEDY}
    table = pd.DataFrame([{"network": names[key], "joint error (mm)": f"{row.joint:.2f}",
                           "x greedy": f"{row.joint / greedy:.2f}", "IoU": f"{row.iou:.3f}"}
                          for key, row in means.loc[list(names)].iterrows()])
    text = markdown_table(table)
    (out / "variants.md").write_text(text + "\n")
    print(text)


if __name__ == "__main__":
    main()
