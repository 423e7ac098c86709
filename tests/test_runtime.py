"""The process settings of src/runtime.py: the pinned instruction sets are in force in every
process a trial can run in, and the knobs act."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import joblib
import pytest
import submitit

from src.runtime import (
    NUMPY_PINNED_LEVELS,
    PINNED_INSTRUCTION_SETS,
    UNPINNED_ENV,
    instruction_sets_in_force,
)

ROOT = Path(__file__).resolve().parents[1]


def _in_a_fresh_python(code: str, **env: str) -> dict:
    """What ``code`` prints (JSON) in a new interpreter, with ``env`` as its only pinning
    variables."""
    clean = {k: v for k, v in os.environ.items() if k not in PINNED_INSTRUCTION_SETS}
    clean.pop(UNPINNED_ENV, None)
    done = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        cwd=ROOT,
        env={**clean, **env},
        check=True,
    )
    return {"stdout": json.loads(done.stdout.strip().splitlines()[-1]), "stderr": done.stderr}


PRINT_IN_FORCE = (
    "import json, src; from src.runtime import instruction_sets_in_force as f; "
    "print(json.dumps(f()))"
)


def test_importing_src_pins_every_library_and_says_so():
    here = instruction_sets_in_force()
    assert here["pinned"] and here["variables"] == PINNED_INSTRUCTION_SETS
    fresh = _in_a_fresh_python(PRINT_IN_FORCE)["stdout"]
    assert fresh["pinned"] and fresh["aten_cpu_capability"] == "AVX2"
    assert fresh["openblas_cores"] and set(fresh["openblas_cores"]) == {"Haswell"}


def test_the_variables_act_and_the_opt_out_is_recorded():
    """ATen reads its variable: with the pinning off and ``default`` asked for, its kernels
    are the scalar ones, and the record says unpinned."""
    off = _in_a_fresh_python(PRINT_IN_FORCE, QRLAB_UNPINNED="1", ATEN_CPU_CAPABILITY="default")
    assert off["stdout"]["aten_cpu_capability"] == "DEFAULT"
    assert not off["stdout"]["pinned"]
    # a stray value is overridden: the pinning wins unless it is switched off
    on = _in_a_fresh_python(PRINT_IN_FORCE, ATEN_CPU_CAPABILITY="default")["stdout"]
    assert on["pinned"] and on["aten_cpu_capability"] == "AVX2"


def test_a_library_loaded_before_src_is_reported():
    """OpenBLAS picks its kernels when numpy loads: numpy imported first keeps another core
    type, which is warned about and recorded (ATen reads its variable later, on first use);
    numpy loaded first with the pinned kernels anyway is no cause for a warning."""
    late = _in_a_fresh_python("import numpy; " + PRINT_IN_FORCE, OPENBLAS_CORETYPE="Sandybridge")
    assert "numpy was imported before src" in late["stderr"]
    assert late["stdout"]["openblas_cores"] == ["Sandybridge"]
    assert not late["stdout"]["pinned"]
    harmless = _in_a_fresh_python("import numpy; " + PRINT_IN_FORCE, **PINNED_INSTRUCTION_SETS)
    assert "imported before src" not in harmless["stderr"] and harmless["stdout"]["pinned"]


def test_numpy_runs_its_avx2_loops_and_its_avx512_ones_are_reported():
    """numpy's SIMD dispatch is kept to ``X86_V3`` (AVX2) by ``import src``; numpy imported
    first on an AVX-512 processor dispatches higher, which is warned about and recorded."""
    assert set(instruction_sets_in_force()["numpy_simd"]) <= set(NUMPY_PINNED_LEVELS)
    fresh = _in_a_fresh_python(PRINT_IN_FORCE)["stdout"]
    assert fresh["numpy_simd"] and set(fresh["numpy_simd"]) <= set(NUMPY_PINNED_LEVELS)
    env = {k: v for k, v in PINNED_INSTRUCTION_SETS.items() if k != "NPY_DISABLE_CPU_FEATURES"}
    late = _in_a_fresh_python("import numpy; " + PRINT_IN_FORCE, **env)
    if set(late["stdout"]["numpy_simd"]) <= set(NUMPY_PINNED_LEVELS):
        pytest.skip("this processor has no SIMD level above AVX2 for numpy to dispatch to")
    assert "numpy's X86_V4" in late["stderr"] and not late["stdout"]["pinned"]


def test_joblib_and_submitit_workers_compute_pinned(tmp_path):
    """The sweep's two launchers: loky's worker processes (Hydra's joblib launcher) and a
    submitit job (its local executor: the process a SLURM job runs)."""
    probe = joblib.delayed(instruction_sets_in_force)
    workers = joblib.Parallel(n_jobs=2, backend="loky")(probe() for _ in "ab")
    assert all(w["pinned"] for w in workers)
    executor = submitit.LocalExecutor(folder=tmp_path)
    executor.update_parameters(timeout_min=5)
    job = executor.submit(instruction_sets_in_force)
    assert job.result()["pinned"]
