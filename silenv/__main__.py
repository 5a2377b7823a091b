"""``python -m silenv``: the same command line as ``silenv``."""

from silenv.cli import main

raise SystemExit(main())
