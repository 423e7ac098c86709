"""Process settings the numeric results and hot loops depend on: the instruction set of every
numeric library, their thread count and glibc's reuse of freed memory.

:func:`pin_instruction_sets`: torch's CPU wheel computes with MKL (BLAS), oneDNN and its own
vectorised kernels, and numpy/scipy with OpenBLAS and numpy's own SIMD loops; each picks its
code path from the processor, so an AVX-512 machine rounds float32 sums differently from an
AVX2 one, and thousands of L-BFGS steps turn a last bit into another model. Every library
is pinned to one code path (:data:`PINNED_INSTRUCTION_SETS`: AVX2, which every x86 machine
this platform runs on has, and MKL's branch by processor vendor, :func:`mkl_branch`). The
variables are read when each library loads or first computes, so ``import src`` sets them
(``src/__init__.py``) before any numeric library is imported, and every child process (the
joblib, submitit and BVP workers) inherits them. ``QRLAB_UNPINNED=1`` leaves a process's
libraries to choose (``benchmarks/train.py --pinning`` measures what the pinning costs).
:func:`instruction_sets_in_force` reads back what is in force; every trial record keeps it
(:func:`src.provenance.environment`; docs/reproducibility.md).

:func:`limited_threads`: the trajectory solvers factor hundreds of small matrices one after
another and training is one full-batch loss after another; extra BLAS/OpenMP threads cannot
help them, and an idle OpenBLAS thread spins on a second core that a sweep's other job needs.
The parallelism of the platform is across processes (trajectories, trials), each on its own
threads' budget.

:func:`reuse_freed_memory`: glibc hands blocks above its ``mmap`` threshold (128 KiB by
default, raised only lazily) straight back to the kernel when they are freed, so a loop that
allocates the same few-MiB arrays on every iteration page-faults them in afresh each time.
Raising the ``mmap`` and trim thresholds keeps freed blocks in the heap for reuse, at the cost
of the process keeping its peak heap. It changes the whole process, so the entry points call
it (``src.run``'s jobs, ``src.data``, ``src.analysis``, the data workers, the benchmarks),
never a library function a notebook calls.
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import functools
import logging
import os
import sys
from collections.abc import Iterator
from typing import Any

log = logging.getLogger(__name__)


def cpuinfo(field: str) -> str:
    """The first ``field`` of ``/proc/cpuinfo`` (``vendor_id``, ``model name``); empty where
    it does not say (another OS)."""
    try:
        with open("/proc/cpuinfo") as info:
            for line in info:
                if line.startswith(field):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return ""


def processor_vendor() -> str:
    """The x86 vendor string of this machine (``GenuineIntel``, ``AuthenticAMD``; empty if
    ``/proc/cpuinfo`` does not say)."""
    return cpuinfo("vendor_id")


def mkl_branch(vendor: str) -> str:
    """MKL's conditional numerical reproducibility branch for a processor of ``vendor``.

    MKL takes a branch other than ``AUTO`` and ``COMPATIBLE`` on Intel processors only: on
    others it runs its ``AUTO`` branch whatever is asked. ``AVX2,STRICT`` is therefore AUTO
    on an AMD processor, and there it computes the BVP solves' small LU factorisations as
    ``COMPATIBLE`` (SSE2) does on an Intel one; Intel's own AVX2 branch computes them
    otherwise (docs/reproducibility.md). So Intel processors run ``COMPATIBLE`` and the
    others keep the value release 1 ran with: the data are the same bits on both.
    """
    return "COMPATIBLE" if vendor == "GenuineIntel" else "AVX2,STRICT"


#: The environment variables that pin each numeric library's code path: MKL's conditional
#: numerical reproducibility branch (:func:`mkl_branch`), ATen's vectorised kernels,
#: oneDNN's (which torch uses for some float32 matrix products), OpenBLAS's kernels
#: (numpy's and scipy's: the BVP solves and L-BFGS-B's vector updates; ``Haswell`` is its
#: name for the AVX2 kernels) and numpy's own SIMD loops (its transcendental ufuncs and
#: reductions, which round otherwise in their AVX-512 versions: Burgers' data on an
#: AVX-512 processor were not release 1's bits), kept to their AVX2 level ``X86_V3``.
PINNED_INSTRUCTION_SETS = {
    "MKL_CBWR": mkl_branch(processor_vendor()),
    "ATEN_CPU_CAPABILITY": "avx2",
    "ONEDNN_MAX_CPU_ISA": "AVX2",
    "OPENBLAS_CORETYPE": "Haswell",
    "NPY_DISABLE_CPU_FEATURES": "X86_V4 AVX512_ICL AVX512_SPR",
}
#: numpy's SIMD levels up to the pinned one (its dispatch targets above ``X86_V3`` are off).
NUMPY_PINNED_LEVELS = ("X86_V3",)
#: ``QRLAB_UNPINNED=1``: leave every library to choose its instruction set.
UNPINNED_ENV = "QRLAB_UNPINNED"

_M_TRIM_THRESHOLD = -1
_M_MMAP_THRESHOLD = -3
_THRESHOLD = 1 << 30


def pinning_requested() -> bool:
    """Whether this process pins its instruction sets (``QRLAB_UNPINNED`` unset or not 1)."""
    return os.environ.get(UNPINNED_ENV, "").strip() != "1"


def pin_instruction_sets() -> dict[str, str]:
    """Set :data:`PINNED_INSTRUCTION_SETS` in the process's environment (overriding any
    other value) unless ``QRLAB_UNPINNED=1``; return what was set.

    ATen, MKL and oneDNN read their variables on first use, OpenBLAS and numpy's SIMD
    dispatch when numpy loads: numpy imported before ``src`` (a notebook's first line) keeps
    the code paths they chose, which is warned about where they are not the pinned ones; the
    record's ``environment`` shows what is in force either way."""
    if not pinning_requested():
        return {}
    os.environ.update(PINNED_INSTRUCTION_SETS)
    if "numpy" in sys.modules:
        chosen = [c for c in _openblas_cores() if c.lower() != "haswell"]
        chosen += [
            f"numpy's {level}" for level in _numpy_simd() if level not in NUMPY_PINNED_LEVELS
        ]
        if chosen:
            log.warning(
                "numpy was imported before src: it computes with %s, not the pinned AVX2 "
                "code paths (import src first; see src/runtime.py)",
                ", ".join(chosen),
            )
    return dict(PINNED_INSTRUCTION_SETS)


def _numpy_simd() -> list[str]:
    """The SIMD levels numpy dispatches to in this process (``X86_V3``: AVX2; ``X86_V4``
    and later: AVX-512), as ``numpy.show_runtime`` reports them; empty where numpy does not
    say (its private module moved: the record then shows no level)."""
    try:
        from numpy._core import _multiarray_umath as umath

        return [t for t in umath.__cpu_dispatch__ if umath.__cpu_features__.get(t)]
    except (ImportError, AttributeError):
        return []


def _openblas_cores() -> list[str]:
    """The kernel family of each OpenBLAS loaded in the process (threadpoolctl)."""
    from threadpoolctl import threadpool_info

    libraries = threadpool_info()
    return sorted(
        {str(i.get("architecture")) for i in libraries if i["internal_api"] == "openblas"}
    )


def instruction_sets_in_force() -> dict[str, Any]:
    """What each numeric library computes with in this process: the pinning variables as
    set, ATen's kernel capability, each OpenBLAS's kernel family (threadpoolctl) and numpy's
    SIMD levels, with ``pinned`` true when all of them are the pinned AVX2 paths."""
    import torch

    capability = torch.backends.cpu.get_cpu_capability()
    openblas = _openblas_cores()
    simd = _numpy_simd()
    variables = {k: os.environ.get(k) for k in PINNED_INSTRUCTION_SETS}
    pinned = (
        variables == PINNED_INSTRUCTION_SETS
        and capability.lower() == "avx2"
        and all(a.lower() == "haswell" for a in openblas)
        and set(simd) <= set(NUMPY_PINNED_LEVELS)
    )
    return {
        "pinned": pinned,
        "variables": variables,
        "aten_cpu_capability": capability,
        "openblas_cores": openblas,
        "numpy_simd": simd,
        "torch_threads": torch.get_num_threads(),
    }


@functools.cache
def reuse_freed_memory() -> bool:
    """Raise glibc's ``mmap`` and trim thresholds to 1 GiB (once per process).

    Returns whether it took effect; a no-op returning ``False`` where the C library is not
    glibc (macOS, musl).
    """
    name = ctypes.util.find_library("c")
    try:
        libc = ctypes.CDLL(name)
        mallopt = libc.mallopt
    except (OSError, AttributeError, TypeError):
        return False
    mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    return bool(mallopt(_M_MMAP_THRESHOLD, _THRESHOLD) and mallopt(_M_TRIM_THRESHOLD, _THRESHOLD))


@contextlib.contextmanager
def limited_threads(threads: int = 1) -> Iterator[None]:
    """Run the block with ``threads`` torch threads and as many in every BLAS/OpenMP pool
    (numpy's and scipy's included, through threadpoolctl), restoring the previous settings
    afterwards."""
    import torch
    from threadpoolctl import threadpool_limits

    previous = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        with threadpool_limits(limits=threads):
            yield
    finally:
        torch.set_num_threads(previous)
