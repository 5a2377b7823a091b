"""The seed paper's experiments (De La Rivière and Guitton 2004) rerun, on synthetic and real motion.

Each study is a sweep (:mod:`silenv.experiments.sweep`) with the paper's settings: 150 renders per frame, 80x60
images, the hierarchical greedy search (paper preset), the tracker starting on the true first pose as in
the paper, seeds for the noise-free targets' start offsets where the study has them. Studies:

- hand: abductions, the four flexions, a global rotation at 5 Hz, fingertip occlusion (2 cameras);
  flexion with 1 vs 2 cameras; flexion at 10 Hz vs 20 Hz; a real Leap Motion grab;
- body: the arms with 1 vs 3 cameras, with the table of the paper's Figure 10 (true and found angles of
  both arms' three shoulder angles and both elbows, with 1 and with 3 cameras); crossing arms; a real
  CMU capture (direct traffic, wave).

Run ``python experiments/paper.py`` (about 3 minutes on 2 cores); it writes ``runs/paper/report.md`` (and
each study's sweep folder beside it), and with ``--figures`` copies the key figures to
``experiments/figures/paper_*.png`` for the README. Studies on real motion are left out, with a note in the
report, when the shared data folder is absent (``SILENV_DATA``).
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path
from typing import Any

import pandas as pd

from silenv.core.data import data_root
from silenv.experiments.sweep import run_sweep, sweep_from_dict
from silenv.experiments.sweep_report import load_table, markdown_table, plot_sweep, summary_table

BASE = {"resolution": "80x60", "renders_per_frame": 150, "optimizer": "hierarchical-greedy", "preset": "paper",
        "frames": None}
FIGURE_10_DOFS = ("left_shoulder_flex", "left_shoulder_abd", "left_shoulder_rot", "left_elbow",
                  "right_shoulder_flex", "right_shoulder_abd", "right_shoulder_rot", "right_elbow")
FIGURE_10_FRAME = 42  # arm-raise at 10 Hz: the arms forward at shoulder height (t = 0.7 of the motion)


def studies(data: Path | None) -> dict[str, dict[str, Any]]:
    """The studies as sweep descriptions, by folder name; real-motion ones only when ``data`` exists."""
    hand = {**BASE, "scene": "hand", "cameras": 2, "fps": 10}
    body = {**BASE, "scene": "body", "fps": 10}
    out: dict[str, dict[str, Any]] = {
        "hand_motions": {"name": "Hand: abductions, four flexions, global rotation at 5 Hz, fingertip occlusion",
                         "base": hand, "grid": {"motion": [
                             {"label": "abduction", "sequence": "abduction"},
                             {"label": "flexion", "sequence": "flexion"},
                             {"label": "rotation at 5 Hz", "sequence": "rotation", "fps": 5},
                             {"label": "occlusion", "sequence": "occlusion"}]}, "seeds": 1},
        "hand_cameras": {"name": "Hand flexion with 1 vs 2 cameras", "base": {**hand, "sequence": "flexion"},
                         "grid": {"cameras": [1, 2]}, "seeds": 1},
        "hand_rate": {"name": "Hand flexion at 10 Hz vs 20 Hz", "base": {**hand, "sequence": "flexion"},
                      "grid": {"fps": [10, 20]}, "seeds": 1},
        "body_cameras": {"name": "Body arms with 1 vs 3 cameras", "base": {**body, "sequence": "arm-raise"},
                         "grid": {"cameras": [1, 3]}, "seeds": 1},
        "body_crossing": {"name": "Body: crossing arms, 1 vs 3 cameras", "base": {**body, "sequence": "arms-cross"},
                          "grid": {"cameras": [1, 3]}, "seeds": 1},
    }
    if data is not None:
        out["hand_real"] = {"name": "Hand: a real Leap Motion grab, 1 vs 2 cameras",
                            "base": {**hand, "sequence": f"leap:{data / 'hand' / 'leap_grab.json'}", "frames": 30},
                            "grid": {"cameras": [1, 2]}, "seeds": 1}
        out["body_real"] = {"name": "Body: a real CMU capture (13_26, direct traffic, wave), 1 vs 3 cameras",
                            "base": {**body, "sequence": f"bvh:{data / 'mocap' / 'cmu_13_26_direct_traffic_wave.bvh'}",
                                     "start_s": 2.0, "frames": 40},
                            "grid": {"cameras": [1, 3]}, "seeds": 1}
    return out


def figure_10(folder: Path) -> pd.DataFrame:
    """The Figure 10 table: true and found arm angles (deg) at :data:`FIGURE_10_FRAME`, 1 and 3 cameras."""
    sweep = json.loads((folder / "sweep.json").read_text())["runs"]
    columns: dict[str, pd.Series] = {}
    for spec in sweep:
        frames = pd.read_csv(folder / "runs" / spec.get("run_dir", spec["run_id"]) / "metrics.csv").set_index("frame")
        row = frames.loc[FIGURE_10_FRAME]
        columns.setdefault("true", pd.Series({d: row[f"true_deg_{d}"] for d in FIGURE_10_DOFS}))
        cams = spec["config"]["cameras"]
        columns[f"found, {cams} camera{'s' if cams != 1 else ''}"] = pd.Series(
            {d: row[f"pose_deg_{d}"] for d in FIGURE_10_DOFS})
    table = pd.DataFrame(columns).round(1)
    table.index.name = "DOF"
    return table.reset_index()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default="runs/paper", help="folder of the report and the studies' sweeps")
    parser.add_argument("--workers", type=int, default=None, help="parallel runs (default: one per core)")
    parser.add_argument("--figures", action="store_true", help="copy the key figures to experiments/figures/")
    args = parser.parse_args(argv)
    out = Path(args.out)
    data = data_root()
    lines = ["# The seed paper's studies, rerun", "",
             "Hierarchical greedy search (paper preset), 150 renders per frame, 80x60 images, the tracker starting "
             "on the true first pose. Regenerate with `python experiments/paper.py`.", ""]
    if data is None:
        lines += ["Real-motion studies left out: no shared data folder (set SILENV_DATA).", ""]
    figures: dict[str, Path] = {}
    for key, description in studies(data).items():
        sweep = sweep_from_dict(description, Path("."), key)
        folder = out / key
        run_sweep(sweep, folder, workers=args.workers, progress=True)
        written = plot_sweep(folder / "results.csv", title=sweep.name)
        table = summary_table(load_table(folder / "results.csv"))
        lines += [f"## {sweep.name}", "", markdown_table(table), ""]
        if key == "body_cameras":
            lines += [f"Figure 10 of the paper: true and found arm angles (deg) at frame {FIGURE_10_FRAME} "
                      "(arms forward at shoulder height).", "", markdown_table(figure_10(folder)), ""]
        for name, path in written.items():
            if path.suffix == ".png":
                lines.append(f"![{key} {name}]({key}/{path.name})\n")
                figures[f"{key}_{name}"] = path
    report = out / "report.md"
    report.write_text("\n".join(lines))
    print(f"wrote {report}")
    if args.figures:
        target = Path(__file__).parent / "figures"
        for name in ("hand_motions_angles_0", "hand_real_angles_0"):  # the README shows these
            if name in figures:
                shutil.copyfile(figures[name], target / f"paper_{name}.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
