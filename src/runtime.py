"""Process-level settings that numeric hot loops depend on.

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

import ctypes
import ctypes.util
import functools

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
