"""Where the real reference data lives (motion capture, Leap Motion recordings, person masks).

``SILENV_DATA`` names the folder; without it, the ``shared/data`` folder beside this repository's
checkout is used when it exists (the layout of the development machines). The data is read from there,
never copied into the repository; see that folder's README for formats and licences.
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["data_root"]


def data_root() -> Path | None:
    """The data folder, or None when there is none."""
    if os.environ.get("SILENV_DATA"):
        return Path(os.environ["SILENV_DATA"])
    beside = Path(__file__).resolve().parents[3] / "shared" / "data"  # silenv/core/data.py -> repository/..
    return beside if beside.is_dir() else None
