"""Benchmark the renderers and the loops around them: ``python experiments/bench_renderers.py [--json FILE]``.

The same measurement as ``silenv bench`` (all its options apply; ``--markdown FILE`` writes the README's
speed tables); kept here with the other studies. ``make bench`` runs it into ``runs/``.
"""

import sys

from silenv.cli import main

if __name__ == "__main__":
    raise SystemExit(main(["bench", *sys.argv[1:]]))
