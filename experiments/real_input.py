"""Track the real person masks of DAVIS 2016 with the body model through one uncalibrated camera.

    .venv/bin/python experiments/real_input.py [--out runs/real_input] [--gif experiments/figures/davis_lucia.gif]

For each sequence of ``silhouettes/davis2016`` in the shared data (see silenv.core.data): ``silenv track --masks
DIR --scene body --cameras 1 --init auto --frames all --fps 24`` at 80x60 and at 160x120, with and
without loss recovery; prints the Markdown table of the README (IoU reached; there is no ground truth)
and writes the side-by-side video of one run as a small GIF for the README. About 1 minute on 2 cores.

The DAVIS masks are CC BY-NC 4.0 (Perazzi et al., CVPR 2016): the GIF is a derivative of them and carries
that licence, as the README says beside it.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import imageio.v3 as iio
import numpy as np
import pandas as pd

from silenv.cli import main as silenv_main
from silenv.core.data import data_root
from silenv.experiments.sweep_report import markdown_table

SEQUENCES = ("lucia", "dance-twirl", "tennis")
GIF_RUN = ("lucia", "160x120", "off")


def _track(folder: Path, resolution: str, recovery: str, out: Path) -> dict:
    args = ["track", "--masks", str(folder), "--scene", "body", "--cameras", "1", "--init", "auto", "--frames",
            "all", "--fps", "24", "--resolution", resolution, "--recovery", recovery, "--quiet", "--overwrite",
            "--out", str(out)]
    if (folder.name, resolution, recovery) != GIF_RUN:
        args.append("--no-video")
    if silenv_main(args) != 0:
        raise SystemExit(f"silenv track failed on {folder}")
    return json.loads((out / "summary.json").read_text())


def _gif(video: Path, gif: Path, every: int = 3, width: int = 520) -> None:
    frames = iio.imread(video)[::every]
    step = max(1, frames.shape[2] // width)
    gif.parent.mkdir(parents=True, exist_ok=True)
    iio.imwrite(gif, np.ascontiguousarray(frames[:, ::step, ::step]), duration=1000 * every / 24, loop=0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="runs/real_input", help="folder of the runs")
    parser.add_argument("--gif", default="experiments/figures/davis_lucia.gif", help="the README's GIF")
    args = parser.parse_args()
    root = data_root()
    davis = None if root is None else root / "silhouettes" / "davis2016"
    if davis is None or not davis.is_dir():
        raise SystemExit("the shared data's silhouettes/davis2016 is not on this machine (set SILENV_DATA)")
    rows = []
    for name in SEQUENCES:
        for resolution in ("80x60", "160x120"):
            for recovery in ("off", "on"):
                out = Path(args.out) / f"{name}_{resolution}_{recovery}"
                s = _track(davis / name, resolution, recovery, out)
                rows.append({"sequence": name, "frames": s["frames"], "resolution": resolution, "recovery": recovery,
                             "IoU after init": f"{s['init_iou']:.3f}", "mean IoU": f"{s['mean_iou']:.3f}",
                             "min IoU": f"{s['min_iou']:.3f}", "init (s)": f"{s['init_seconds']:.1f}",
                             "frames/s": f"{s['frames_per_second']:.0f}"})
    name, resolution, recovery = GIF_RUN
    _gif(Path(args.out) / f"{name}_{resolution}_{recovery}" / "video.mp4", Path(args.gif))
    print(markdown_table(pd.DataFrame(rows)))
    print(f"wrote {args.gif}")


if __name__ == "__main__":
    main()
