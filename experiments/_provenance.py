"""Where a benchmark's figures came from: the repository's commit (for the results rows of
``experiments/*.py``)."""

from __future__ import annotations

import subprocess
from pathlib import Path


def commit() -> str:
    """The repository's commit, with ``+dirty`` when tracked files outside
    ``experiments/results/`` are modified (``unknown`` outside a git checkout)."""
    here = Path(__file__).parent
    git = ["git", "-C", str(here)]
    try:
        rev = subprocess.run([*git, "rev-parse", "--short", "HEAD"], capture_output=True,
                             text=True, check=True).stdout.strip()  # fmt: skip
        dirty = subprocess.run([*git, "status", "--porcelain", "--untracked-files=no", "--",
                                ":(top)", ":(top,exclude)experiments/results"],
                               capture_output=True, text=True).stdout.strip()  # fmt: skip
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return rev + ("+dirty" if dirty else "")
