"""What a result was computed with: the git commit of the checkout and whether its tree had
uncommitted changes (recorded in every MLflow run and dataset sidecar), and the machine (in
every trial record and run). Keys leave both out, see ``TRIAL_VERSION`` in
:mod:`src.trial.spec` and ``FORMAT_VERSION`` in :mod:`src.data.dataset`: float32 training is
bitwise reproducible on one machine, not across processors, whose kernels round differently
(README, "Reproducibility")."""

from __future__ import annotations

import functools
import platform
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


@functools.cache
def environment() -> dict[str, Any]:
    """The processor (its model name and the instruction set torch's kernels use) and the
    versions of the numeric libraries: what, besides code and settings, decides the last bits
    of a float32 training run."""
    import numpy
    import scipy
    import torch

    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {
        "cpu": cpu,
        "cpu_capability": torch.backends.cpu.get_cpu_capability(),
        "python": platform.python_version(),
        "torch": torch.__version__,
        "numpy": numpy.__version__,
        "scipy": scipy.__version__,
    }
