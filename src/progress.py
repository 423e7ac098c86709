"""A sweep's progress, printed by the launching process as its jobs finish.

Every job writes ``<sweep dir>/<job>/outcome.json`` when it ends (:mod:`src.run`), whichever
launcher runs it (joblib's processes here, submitit's SLURM jobs on a cluster with the sweep
folder on a shared file system), so a thread of the launching process that counts those
files sees every launcher's progress the same way.
"""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Callable
from pathlib import Path

#: Seconds between two looks at the sweep folder.
POLL_SECONDS = 5.0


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
    """Prints :func:`progress_line` whenever the count of ended jobs changes, from a daemon
    thread, until :meth:`stop`."""

    def __init__(
        self,
        sweep_dir: Path,
        total: int,
        outcome_file: str,
        write: Callable[[str], None] = lambda line: print(line, flush=True),
        poll_seconds: float = POLL_SECONDS,
    ) -> None:
        self.sweep_dir, self.total, self.outcome_file = Path(sweep_dir), total, outcome_file
        self.write, self.poll_seconds = write, poll_seconds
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
        if done != self._seen:
            self._seen = done
            self.write(
                "[sweep] " + progress_line(counts, self.total, time.monotonic() - self._start)
            )
