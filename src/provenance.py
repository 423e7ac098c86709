"""What a result was computed with: the git commit of the checkout and whether its tree had
uncommitted changes (recorded in every MLflow run and dataset sidecar), and the machine (in
every trial record and run). Keys leave both out, see ``TRIAL_VERSION`` in
:mod:`src.trial.spec` and ``FORMAT_VERSION`` in :mod:`src.data.dataset`: float32 training is
bitwise reproducible across x86 processors only with their kernels pinned to one instruction
set (:mod:`src.runtime`, docs/reproducibility.md)."""

from __future__ import annotations

import platform
import subprocess
from pathlib import Path
from typing import Any

#: The checkout the ``src`` package lives in.
REPOSITORY = Path(__file__).resolve().parents[1]


def _git(*args: str, strip: bool = True) -> str | None:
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
    return done.stdout.strip() if strip else done.stdout


#: What a run writes into the checkout and is not code: the results (records, shipped
#: models, tables; ``experiments/``) and ``dvc repro``'s lock file. A sweep that writes a
#: record leaves its code as clean as it found it.
RESULTS = ("experiments", "dvc.lock")

#: What is settings, not code: every value a trial reads from these is in its record's
#: params, so a record made with only these edited is still described by its commit and its
#: params (``dvc exp run -S`` edits them).
SETTINGS = ("conf", "params.yaml")

#: The edited paths a code version lists at most (the count says how many there were).
MAX_LISTED = 20


_clean_reading: dict[str, Any] | None = None


def code_version() -> dict[str, Any]:
    """``{"commit": <sha>, "dirty": <bool>, "edited": [<path>, …]}`` of the checkout: the
    commit, whether the tree had uncommitted changes and the first
    :data:`MAX_LISTED` of the paths changed (``"… and <n> more"`` after them); ``None`` for
    commit and dirty, and no list, where the code is not in a git checkout. Untracked files
    that git does not ignore count as changes: they may be code; changes under
    :data:`RESULTS` do not.

    A clean reading is kept for the process (a sweep's worker runs many trials); any other
    is read again at the next call, so that a file that is there for a moment only fails
    the one trial that saw it, not every later trial of that worker."""
    global _clean_reading
    if _clean_reading is None:
        reading = _read_code_version()
        if reading["dirty"] is not False:
            return reading
        _clean_reading = reading
    return {**_clean_reading, "edited": []}  # a copy: the kept reading is not the caller's


def _read_code_version() -> dict[str, Any]:
    commit = _git("rev-parse", "HEAD")
    if not commit:
        return {"commit": None, "dirty": None, "edited": []}
    excluded = (f":(exclude){p}" for p in RESULTS)
    status = _git("status", "--porcelain", "-z", "--no-renames", "--", ".", *excluded, strip=False)
    if status is None:
        return {"commit": commit, "dirty": None, "edited": []}
    paths = sorted(entry[3:] for entry in status.split("\0") if entry)  # "XY path"
    listed = paths[:MAX_LISTED]
    if len(paths) > MAX_LISTED:
        listed.append(f"… and {len(paths) - MAX_LISTED} more")
    return {"commit": commit, "dirty": bool(paths), "edited": listed}


def code_state(code: Any) -> str:
    """What a result's code version (:func:`code_version`, as recorded) says of its code:
    ``"clean"`` (a commit, nothing edited), ``"settings"`` (a commit with only
    :data:`SETTINGS` edited), ``"edited"`` (code edited, or edits an older record does not
    list) or ``"uncommitted"`` (no commit known)."""
    code = code if isinstance(code, dict) else {}
    if not code.get("commit") or code.get("dirty") is None:
        return "uncommitted"
    if code["dirty"] is False:
        return "clean"
    edited = code.get("edited") or []
    settings = all(
        any(path == s or path.startswith(s.rstrip("/") + "/") for s in SETTINGS) for path in edited
    )
    return "settings" if edited and settings else "edited"


def environment() -> dict[str, Any]:
    """The processor, the instruction sets the numeric libraries compute with (pinned to
    AVX2: :func:`src.runtime.instruction_sets_in_force`) and their versions: what, besides
    code and settings, decides the last bits of a float32 training run. Read afresh on every
    call: the thread count is the caller's."""
    import numpy
    import scipy
    import torch

    from src.runtime import cpuinfo, instruction_sets_in_force

    cpu = cpuinfo("model name") or platform.processor() or platform.machine()
    return {
        "cpu": cpu,
        "cpu_capability": torch.backends.cpu.get_cpu_capability(),
        "instruction_sets": instruction_sets_in_force(),
        "python": platform.python_version(),
        "torch": torch.__version__,
        "numpy": numpy.__version__,
        "scipy": scipy.__version__,
    }
