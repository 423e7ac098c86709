"""Process-level settings that numeric hot loops depend on.

:func:`single_threaded`: the trajectory solvers factor hundreds of small matrices one after
another; a second BLAS/OpenMP thread cannot help them and, beside a busy core, costs several
times over (measured: 0.49 → 1.5 s per Burgers BVP with torch's two default threads).

:func:`reuse_freed_memory`: glibc hands blocks above its ``mmap`` threshold (128 KiB by
default, raised only lazily) straight back to the kernel when they are freed, so a loop that
allocates the same few-MiB activations on every evaluation (L-BFGS on ~20k points: each
``(N, 32)`` layer output is ~6 MiB) page-faults them in afresh each time. Raising the
``mmap`` and trim thresholds keeps freed blocks in the heap for reuse. Measured here: 8–12 %
less time per loss-and-gradient evaluation, ~7 % per BVP solve and per batched simulation.
Training, the trajectory solvers and the simulator call it; the cost is that the process
keeps its peak heap.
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
def single_threaded() -> Iterator[None]:
    """Run the block with one torch thread and one thread in every BLAS/OpenMP pool
    (threadpoolctl), restoring the previous settings afterwards."""
    import torch
    from threadpoolctl import threadpool_limits

    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        with threadpool_limits(limits=1):
            yield
    finally:
        torch.set_num_threads(previous)
