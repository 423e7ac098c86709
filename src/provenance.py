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


#: What a run writes into the checkout and is not code: the results (records, shipped
#: models, tables; ``experiments/``) and ``dvc repro``'s lock file. A sweep that writes a
#: record leaves its code as clean as it found it.
RESULTS = ("experiments", "dvc.lock")


@functools.cache
def code_version() -> dict[str, Any]:
    """``{"commit": <sha>, "dirty": <bool>}`` of the checkout (read once per process);
    ``None`` for both where the code is not in a git checkout. Untracked files that git does
    not ignore count as changes: they may be code; changes under :data:`RESULTS` do not."""
    commit = _git("rev-parse", "HEAD")
    if not commit:
        return {"commit": None, "dirty": None}
    status = _git("status", "--porcelain", "--", ".", *(f":(exclude){p}" for p in RESULTS))
    return {"commit": commit, "dirty": None if status is None else bool(status)}


def environment() -> dict[str, Any]:
    """The processor, the instruction sets the numeric libraries compute with (pinned to
    AVX2: :func:`src.runtime.instruction_sets_in_force`) and their versions: what, besides
    code and settings, decides the last bits of a float32 training run. Read afresh on every
    call: the thread count is the caller's."""
    import numpy
    import scipy
    import torch

    from src.runtime import instruction_sets_in_force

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
        "instruction_sets": instruction_sets_in_force(),
        "python": platform.python_version(),
        "torch": torch.__version__,
        "numpy": numpy.__version__,
        "scipy": scipy.__version__,
    }
