"""How a qrlab process ends when it is told to, or when the process that started it is gone.

:func:`terminate_as_interrupt`: SIGTERM (``kill``, SLURM's ``scancel``) unwinds the process as
Ctrl-C does (:class:`Terminated` is a ``KeyboardInterrupt``), so that a trial's run is marked
``KILLED`` and its lock released on the way out, instead of the process vanishing with its run
left ``RUNNING``. A launcher told to stop stops its workers first (:func:`stop_children`) and
waits for them to unwind; a worker whose job was interrupted takes no further job.

:func:`watch_launcher`: a sweep's joblib workers are the launcher's children. Killed with
SIGKILL, a launcher cannot stop them, and they would go on running every job already handed
to them. A worker watches its parent instead: once it is no longer the launcher (the worker
was reparented), the worker sends itself SIGTERM, so that its trial unwinds as interrupted,
and exits after :data:`GRACE` seconds whatever the trial does; a later job handed to it ends
the worker at once. The launcher names itself to its workers in :data:`LAUNCHER_ENV`
(:func:`mark_launcher`); a process that is not its direct child (a SLURM job, which inherits
the submitting environment on another machine) watches nothing. A BVP solver's pool worker
watches its parent the same way (:func:`watch_parent`) and simply exits.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading
import time
from pathlib import Path

#: The launcher's pid, inherited by the workers it starts.
LAUNCHER_ENV = "QRLAB_LAUNCHER_PID"
#: Seconds between two looks at the parent.
WATCH_PERIOD = 0.5
#: Seconds an orphaned worker's trial has to unwind before the worker exits anyway.
GRACE = 30.0
#: Exit status of a process ended by SIGTERM (128 + 15, as a shell reports it).
EXIT_TERMINATED = 128 + signal.SIGTERM

_orphaned = threading.Event()
_watching = threading.Lock()


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised in the main thread so that the process unwinds as interrupted."""


_terminated = threading.Event()


def _raise_terminated(signum: int, frame: object) -> None:
    if _terminated.is_set():  # a second SIGTERM (the watch's, the launcher's) must not cut
        return  # short the unwinding of the first: the run's status is written last
    _terminated.set()
    if os.environ.get(LAUNCHER_ENV) == str(os.getpid()):
        stop_children()  # a sweep's workers first, so that they mark their runs
    raise Terminated(f"terminated by signal {signum}")


def children(pid: int | None = None) -> list[int]:
    """The children of process ``pid`` (default: this one), from ``/proc`` (Linux)."""
    parent, found = os.getpid() if pid is None else pid, []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        with contextlib.suppress(OSError, ValueError, IndexError):
            if int(stat.read_text().rsplit(")", 1)[1].split()[1]) == parent:
                found.append(int(stat.parent.name))
    return found


def ends_on_sigterm(pid: int) -> bool:
    """Whether process ``pid`` is alive (not a zombie) and does not ignore SIGTERM."""
    try:
        fields = dict(
            line.split(":", 1) for line in Path(f"/proc/{pid}/status").read_text().splitlines()
        )
    except OSError:
        return False
    ignored = int(fields.get("SigIgn", "0").strip(), 16)
    return not fields.get("State", "").strip().startswith("Z") and not (
        ignored >> (signal.SIGTERM - 1) & 1
    )


def stop_children(timeout: float = GRACE) -> None:
    """SIGTERM to every child that would end on it, then wait (up to ``timeout`` seconds)
    until they have: a sweep's workers unwind their trials before the launcher goes."""
    stopping = [pid for pid in children() if ends_on_sigterm(pid)]
    for pid in stopping:
        with contextlib.suppress(ProcessLookupError):
            os.kill(pid, signal.SIGTERM)
    deadline = time.monotonic() + timeout
    while any(ends_on_sigterm(pid) for pid in stopping) and time.monotonic() < deadline:
        time.sleep(0.1)


def ending_error() -> BaseException | None:
    """Why this process is ending, read at exit: :class:`Terminated` after SIGTERM, else the
    exception that escaped the program (``None`` on a normal exit)."""
    if _terminated.is_set():
        return Terminated("terminated by SIGTERM")
    return getattr(sys, "last_value", None)


def terminate_as_interrupt() -> None:
    """Make SIGTERM raise :class:`Terminated` in the main thread (a no-op off it)."""
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _raise_terminated)


def mark_launcher() -> None:
    """Name this process as the launcher of the workers it will start."""
    os.environ[LAUNCHER_ENV] = str(os.getpid())


def in_worker() -> bool:
    """Whether this process runs a launcher's jobs for it (a sweep's joblib worker)."""
    launcher = os.environ.get(LAUNCHER_ENV, "")
    return launcher.isdigit() and int(launcher) != os.getpid()


def watch_launcher() -> None:
    """In a direct child of the launcher, end this process once the launcher is gone (see the
    module docstring); a worker whose launcher is already gone exits at once. One watch per
    process; nothing outside a launcher's direct children."""
    if _orphaned.is_set():
        os._exit(EXIT_TERMINATED)
    launcher = os.environ.get(LAUNCHER_ENV, "")
    if launcher.isdigit() and int(launcher) not in (os.getpid(), 0):
        if os.getppid() == int(launcher):
            _start_watch(unwind=True)


def watch_parent(parent: int | None = None) -> None:
    """In a pool worker that holds nothing of its own (a BVP solver's), exit at once when the
    process that started it is gone, instead of solving on for nobody. One watch per
    process. ``parent``: the pid of the process that started the pool, given by it, so that a
    worker whose parent died before its watch began (it is then another's child) exits at
    once instead of watching its new parent."""
    if parent is not None and os.getppid() != parent:
        os._exit(EXIT_TERMINATED)
    _start_watch(unwind=False, parent=parent)


def _start_watch(unwind: bool, parent: int | None = None) -> None:
    if _watching.acquire(blocking=False):
        parent = os.getppid() if parent is None else parent
        threading.Thread(target=_watch, args=(parent, unwind), daemon=True).start()


def _watch(parent: int, unwind: bool) -> None:
    while os.getppid() == parent:
        time.sleep(WATCH_PERIOD)
    _orphaned.set()
    if unwind:  # the job unwinds as interrupted (its run KILLED), then the process ends
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(GRACE)
    os._exit(EXIT_TERMINATED)
