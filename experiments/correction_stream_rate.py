"""How fast the engine makes labelled pairs for learning corrections (issue 21's data stream):
``python experiments/correction_stream_rate.py [--scene hand --cameras 2 --resolution 80x60]``.

Draws batches from :class:`silenv.learning.corrections.CorrectionStream` (random motions, 3 steps of
perturbation) for ``--seconds`` at each batch size, idle and then beside ``--load`` busy processes
(``python3 -c "while True: pass"`` each, started and stopped here), after a warm-up, and prints labelled pairs
per second (each pair is two poses rendered into every camera) against the target of 20,000 pairs/s (hand,
2 cameras, 80x60).
"""

from __future__ import annotations

import argparse
import math
import time

import silenv
from silenv.experiments.bench import busy_processes
from silenv.learning.corrections import CorrectionStream

TARGET = 20_000  # labelled pairs per second, hand, 2 cameras, 80x60 (issue 21)


def pairs_per_second(stream: CorrectionStream, seconds: float) -> float:
    """Pairs drawn per second over at least ``seconds`` (after one batch to warm up)."""
    stream.next_batch()
    start, pairs = time.perf_counter(), 0
    while time.perf_counter() - start < seconds:
        pairs += len(stream.next_batch())
    return pairs / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scene", default="hand")
    parser.add_argument("--cameras", type=int, default=2)
    parser.add_argument("--resolution", default="80x60")
    parser.add_argument("--batches", default="64,256,1024", help="batch sizes, comma-separated")
    parser.add_argument("--seconds", type=float, default=3.0)
    parser.add_argument("--load", type=int, default=1, help="busy processes for the loaded measurement")
    args = parser.parse_args()
    try:
        batches = [int(b) for b in args.batches.split(",")]
    except ValueError:
        batches = []
    if not batches or min(batches) < 1:
        parser.error(f"--batches takes batch sizes of at least 1, comma-separated (e.g. 64,256), got {args.batches!r}")
    if not 0 < args.seconds < math.inf or args.load < 0:
        parser.error(f"--seconds must be a positive finite number and --load at least 0, got {args.seconds} and "
                     f"{args.load}")
    renderer = silenv.make_renderer(silenv.load_scene(args.scene, cameras=args.cameras), resolution=args.resolution)
    renderer.warm_up()
    print(f"labelled pairs per second: {args.scene}, {args.cameras} cameras, {args.resolution}, "
          f"{renderer.threads if hasattr(renderer, 'threads') else 1} render threads")
    for batch in batches:
        idle = pairs_per_second(CorrectionStream(renderer, batch=batch, seed=0), args.seconds)
        with busy_processes(args.load):
            loaded = pairs_per_second(CorrectionStream(renderer, batch=batch, seed=0), args.seconds)
        print(f"batch {batch:>5}: {idle:>9,.0f} idle, {loaded:>9,.0f} beside {args.load} busy "
              f"({loaded / idle:.2f}x); target {TARGET:,}: {'yes' if idle >= TARGET else 'no'}")


if __name__ == "__main__":
    main()
