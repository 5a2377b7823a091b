"""Benchmark the silhouette renderers: ``python experiments/bench_renderers.py [--json FILE]``.

The same measurement as ``silenv bench`` (all its options apply); kept here with the other studies.
"""

import sys

from silenv.cli import main

if __name__ == "__main__":
    raise SystemExit(main(["bench", *sys.argv[1:]]))
