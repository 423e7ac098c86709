"""Process settings the numeric hot loops depend on: their thread count and glibc's reuse of
freed memory.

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
from collections.abc import Iterator

_M_TRIM_THRESHOLD = -1
_M_MMAP_THRESHOLD = -3
_THRESHOLD = 1 << 30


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
