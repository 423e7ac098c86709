"""The code a result was computed with: the git commit of the checkout and whether its tree
had uncommitted changes (recorded in every MLflow run and dataset sidecar; keys leave it out,
see ``TRIAL_VERSION`` in :mod:`src.trial.spec` and ``FORMAT_VERSION`` in
:mod:`src.data.dataset`)."""

from __future__ import annotations

import functools
import subprocess
from pathlib import Path
from typing import Any

#: The checkout the ``src`` package lives in.
REPOSITORY = Path(__file__).resolve().parents[1]


def _git(*args: str) -> str | None:
    try:
        done = subprocess.run(
            ["git", "-C", str(REPOSITORY), *args],
            capture_output=True,
            text=True,
            timeout=30,
            check=True,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return done.stdout.strip()


@functools.cache
def code_version() -> dict[str, Any]:
    """``{"commit": <sha>, "dirty": <bool>}`` of the checkout (read once per process);
    ``None`` for both where the code is not in a git checkout. Untracked files that git does
    not ignore count as changes: they may be code."""
    commit = _git("rev-parse", "HEAD")
    if not commit:
        return {"commit": None, "dirty": None}
    status = _git("status", "--porcelain")
    return {"commit": commit, "dirty": None if status is None else bool(status)}
