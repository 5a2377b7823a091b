"""Learned guesses (issue 21): the initialisation's first guess and loss recovery's hypotheses.

    .venv/bin/python experiments/learned_init.py [--out runs/learned_init] [--starts 40] [--sequences 10]

Trains, where ``OUT/hand`` and ``OUT/body`` do not hold one yet, a proposal network per scene on the root's
corrections (2 cameras, 80x60, the README's command: 1,500 batches of 64 pairs, 10 steps of Gaussian spread on
the six root DOFs, 4 rounds; about 1.5 minutes each on 2 cores), the initialisation's first guess. Loss recovery
uses the networks that ship with the package, ``learned:hand-recovery`` and ``learned:body-recovery`` (every
DOF, spread ``[10, 3]``; the README's command reproduces them).

Then prints the initialisation table of ``experiments/robustness.py`` (random starts up to 4 cm and 30 deg off,
world scales 10-15 % off; 40 per scene, robustness.py's 20 and 20 more) three ways: the grid with its 6,000
renders, the grid with 2,000, and the learned first guess with 2,000 (a third); and its loss recovery table
(two brusque jumps injected into each of 10 sequences of a scripted motion) with recovery off, on, and on
with the recovery network refining its hypotheses (``recovery_guess``). Both are written to
``OUT/learned_init.md``. About 6 minutes once the networks exist.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import pandas as pd
from robustness import initialisation_table, recovery_table  # beside this script

from silenv.experiments.sweep_report import markdown_table
from silenv.learning.proposal import train_proposal

ROOT = ["root_tx", "root_ty", "root_tz", "root_rx", "root_ry", "root_rz"]
RECIPE = {"cameras": 2, "resolution": "80x60", "steps": 1500, "batch": 64, "spread": 10.0, "iterations": 4,
          "motion": "random", "dofs": ROOT}
RECOVERY = {"hand": "learned:hand-recovery", "body": "learned:body-recovery"}  # shipped with the package


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="runs/learned_init", help="folder for the networks and learned_init.md")
    parser.add_argument("--starts", type=int, default=40, help="random starts per scene for the initialisation "
                        "(40: medians of 20 moved by 0.01-0.02 between draws)")
    parser.add_argument("--sequences", type=int, default=10, help="sequences with two jumps each per scene for loss "
                        "recovery")
    args = parser.parse_args()
    for name in ("starts", "sequences"):
        if getattr(args, name) < 1:
            parser.error(f"--{name} must be at least 1, got {getattr(args, name)}")
    out = Path(args.out)
    guesses = {}
    for scene in ("hand", "body"):
        folder = out / scene
        if not (folder / "proposal.json").is_file():
            result = train_proposal(folder, scene=scene, **RECIPE)
            minutes = result.settings["training_seconds"] / 60
            print(f"{scene}: trained in {minutes:.1f} min; held out {result.evaluation}")
        guesses[scene] = f"learned:{folder}"
    rows = [*initialisation_table(args.starts), *initialisation_table(args.starts, budget=2000),
            *initialisation_table(args.starts, budget=2000, guesses=guesses)]
    table = pd.DataFrame(rows).sort_values(["scene"], kind="stable")
    recovery = pd.DataFrame(recovery_table(args.sequences, RECOVERY))
    text = f"{markdown_table(table)}\n\n{markdown_table(recovery)}"
    (out / "learned_init.md").write_text(text + "\n")
    print(text)


if __name__ == "__main__":
    main()
