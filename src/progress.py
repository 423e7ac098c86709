"""Progress: the bars of long steps (:func:`bar`), and a sweep's progress, printed by the
launching process as its jobs finish (:class:`SweepProgress`).

Every job writes ``<sweep dir>/<job>/outcome.json`` when it ends (:mod:`src.run`), whichever
launcher runs it (joblib's processes here, submitit's SLURM jobs on a cluster with the sweep
folder on a shared file system), so a thread of the launching process that counts those
files sees every launcher's progress the same way.

A single command draws its bars on the terminal. The jobs of a sweep share one terminal, so
there each job's bars are lines of its log instead (:func:`bars_to_log`: one line per
:data:`LOG_SECONDS`, prefixed by the trial), and the launcher prints the sweep's line when a
job ends and at least every :data:`HEARTBEAT_SECONDS`.
"""

from __future__ import annotations

import json
import logging
import threading
import time
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

#: Seconds between two looks at the sweep folder.
POLL_SECONDS = 5.0
#: Seconds between two progress lines of a job's bar in its log.
LOG_SECONDS = 30.0
#: Seconds after which the launcher repeats the sweep's line though no job has ended.
HEARTBEAT_SECONDS = 60.0

_log_bars: tuple[logging.Logger, str] | None = None


def bars_to_log(prefix: str, logger: str = "src.progress") -> None:
    """From now on, this process's bars are lines of the log ``logger``, each starting with
    ``prefix`` (the trial's name), one per :data:`LOG_SECONDS` and one when a bar ends."""
    global _log_bars
    _log_bars = (logging.getLogger(logger), prefix)


class _LogLines:
    """A file for tqdm that logs each redraw of a bar as one line."""

    def __init__(self, logger: logging.Logger, prefix: str) -> None:
        self.logger, self.prefix = logger, prefix

    def write(self, text: str) -> None:
        line = text.replace("\r", "").strip()
        if line:
            self.logger.info("[%s] %s", self.prefix, line)

    def flush(self) -> None:
        pass


def bar(iterable: Iterable[Any] | None = None, **kwargs: Any) -> Any:
    """A tqdm progress bar (``tqdm(iterable, **kwargs)``): on the terminal (a notebook's
    widget where ipywidgets is installed), or as log lines after :func:`bars_to_log`."""
    if _log_bars is None:
        from tqdm.auto import tqdm

        return tqdm(iterable, **kwargs)
    from tqdm import tqdm

    logger, prefix = _log_bars
    return tqdm(
        iterable,
        file=_LogLines(logger, prefix),
        mininterval=LOG_SECONDS,
        maxinterval=LOG_SECONDS,
        ascii=True,
        ncols=100,
        **kwargs,
    )


def format_seconds(seconds: float) -> str:
    """``1h 02m``, ``3m 05s``, ``42s``."""
    seconds = round(seconds)
    hours, rest = divmod(seconds, 3600)
    minutes, secs = divmod(rest, 60)
    if hours:
        return f"{hours}h {minutes:02d}m"
    return f"{minutes}m {secs:02d}s" if minutes else f"{secs}s"


def progress_line(counts: dict[str, int], total: int, elapsed: float) -> str:
    """``12/50 trials done (9 run, 3 skipped, 0 failed), 10m 02s elapsed, ETA 31m 40s``.

    The ETA assumes the remaining jobs run at the pace of the jobs that ran here (a skipped
    job, finished before, takes no time and does not count towards the pace)."""
    done = sum(counts.values())
    ran = counts.get("finished", 0) + counts.get("failed", 0)
    parts = [f"{done}/{total} trials done"]
    parts[0] += (
        f" ({counts.get('finished', 0)} run, {counts.get('skipped', 0)} skipped, "
        f"{counts.get('failed', 0)} failed"
        + (f", {counts['running']} running elsewhere" if counts.get("running") else "")
        + ")"
    )
    parts.append(f"{format_seconds(elapsed)} elapsed")
    if ran and done < total:
        parts.append(f"ETA {format_seconds(elapsed / ran * (total - done))}")
    return ", ".join(parts)


def count_outcomes(sweep_dir: Path, outcome_file: str) -> dict[str, int]:
    """Jobs of the sweep folder that have ended, by status (an outcome being written is
    counted on the next look)."""
    counts: dict[str, int] = {}
    for path in sweep_dir.glob(f"*/{outcome_file}"):
        try:
            status = json.loads(path.read_text())["status"]
        except (OSError, ValueError, KeyError):
            continue
        counts[status] = counts.get(status, 0) + 1
    return counts


class SweepProgress:
    """Prints :func:`progress_line` whenever the count of ended jobs changes, and at least
    every ``heartbeat_seconds``, from a daemon thread, until :meth:`stop`."""

    def __init__(
        self,
        sweep_dir: Path,
        total: int,
        outcome_file: str,
        write: Callable[[str], None] = lambda line: print(line, flush=True),
        poll_seconds: float = POLL_SECONDS,
        heartbeat_seconds: float = HEARTBEAT_SECONDS,
    ) -> None:
        self.sweep_dir, self.total, self.outcome_file = Path(sweep_dir), total, outcome_file
        self.write, self.poll_seconds = write, poll_seconds
        self.heartbeat_seconds = heartbeat_seconds
        self._written = time.monotonic()
        self._stop = threading.Event()
        self._start = time.monotonic()
        self._seen = -1
        self._thread = threading.Thread(target=self._watch, name="sweep-progress", daemon=True)

    def start(self) -> SweepProgress:
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop watching, after a last look."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join()
        self._report()

    def _watch(self) -> None:
        while not self._stop.wait(self.poll_seconds):
            self._report()

    def _report(self) -> None:
        counts = count_outcomes(self.sweep_dir, self.outcome_file)
        done = sum(counts.values())
        quiet = time.monotonic() - self._written
        if done != self._seen or quiet >= self.heartbeat_seconds:
            self._seen, self._written = done, time.monotonic()
            self.write(
                "[sweep] " + progress_line(counts, self.total, time.monotonic() - self._start)
            )
