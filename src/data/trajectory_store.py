"""One file per solved trajectory, verified when read, and the lock of a set's folder.

A trajectory file holds the arrays of a :class:`~src.data.generate.SolvedTrajectory` and the
sha256 of them; one that cannot be read back whole (truncated, corrupt, of the wrong shape or
index) is reported, deleted and reported as absent, so that it is solved again, never used.
"""

from __future__ import annotations

import errno
import json
import logging
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from src.data.dataset import CorruptCacheFile, digest_arrays, load_npz, save_npz
from src.data.generate import SolvedTrajectory
from src.data.trajectory import Trajectory
from src.files import exclusive_lock
from src.problems.base import OptimalControlProblem

log = logging.getLogger(__name__)

#: Every array of a trajectory file; ``digest`` is the sha256 of these.
_FILE_ARRAYS = ("x0", "t", "x", "lam", "u", "V", "index", "rejected", "seconds", "horizon",
                "failures", "info")  # fmt: skip


class ReadOnlyCache(RuntimeError):
    """The folder cannot be written to (no lock file can be made)."""


def discard(path: Path) -> None:
    """Delete a corrupt file; in a read-only folder it stays, and is not used."""
    try:
        path.unlink(missing_ok=True)
    except OSError as exc:
        log.warning("cannot delete %s: %s", path, exc)


class TrajectoryStore:
    """The solved trajectories of one set, ``<directory>/<index:06d>.npz``, of ``problem``'s
    shapes."""

    def __init__(self, directory: Path, problem: OptimalControlProblem) -> None:
        self.directory = Path(directory)
        self.problem = problem

    def path(self, index: int) -> Path:
        return self.directory / f"{index:06d}.npz"

    def save(self, solved: SolvedTrajectory) -> None:
        """Write trajectory ``solved.index`` atomically, with its digest."""
        traj = solved.trajectory
        arrays = {
            "x0": solved.x0,
            "t": traj.t,
            "x": traj.x,
            "lam": traj.lam,
            "u": traj.u,
            "V": traj.V,
            "index": np.array(solved.index),
            "rejected": np.array(solved.rejected),
            "seconds": np.array(solved.seconds),
            "horizon": np.array(traj.horizon),
            "failures": np.array(json.dumps(solved.failures)),
            "info": np.array(json.dumps(traj.info)),
        }
        arrays["digest"] = np.array(digest_arrays(arrays))
        save_npz(self.path(solved.index), arrays)

    def load(self, index: int) -> SolvedTrajectory | None:
        """Trajectory ``index``, or ``None`` if absent or corrupt (then deleted)."""
        path = self.path(index)
        if not path.exists():
            return None
        try:
            return self._read(path, index)
        except CorruptCacheFile as exc:
            log.warning("corrupt cache file, solving it again: %s", exc)
            discard(path)
            return None

    def _read(self, path: Path, index: int) -> SolvedTrajectory:
        """Trajectory ``index`` from ``path``, every array present, of the right shape and
        matching its digest; raise :class:`CorruptCacheFile` otherwise."""
        a = load_npz(path, (*_FILE_ARRAYS, "digest"))
        digest = str(a.pop("digest"))
        if set(a) != set(_FILE_ARRAYS) or digest != digest_arrays(a):
            raise CorruptCacheFile(f"{path}: content does not match its digest")
        n, m = self.problem.n_states, self.problem.n_controls
        M = a["t"].shape[0]
        shapes_ok = (
            a["index"].shape == ()
            and int(a["index"]) == index
            and a["x0"].shape == (n,)
            and a["t"].shape == (M,)
            and a["x"].shape == (M, n)
            and a["lam"].shape == (M, n)
            and a["u"].shape == (M, m)
            and a["V"].shape == (M,)
        )
        if not shapes_ok:
            raise CorruptCacheFile(f"{path}: arrays of the wrong shape or index")
        try:
            traj = Trajectory(
                t=a["t"],
                x=a["x"],
                lam=a["lam"],
                u=a["u"],
                V=a["V"],
                horizon=float(a["horizon"]),
                info=json.loads(str(a["info"])),
            )
            return SolvedTrajectory(
                index,
                a["x0"],
                traj,
                int(a["rejected"]),
                float(a["seconds"]),
                json.loads(str(a["failures"])),
            )
        except (TypeError, ValueError) as exc:
            raise CorruptCacheFile(f"{path}: unreadable metadata ({exc})") from exc


@contextmanager
def folder_lock(directory: Path) -> Iterator[None]:
    """Hold the lock file ``<directory>/.lock``: processes asking for the same set at once
    (parallel sweep jobs) take turns, so each missing trajectory is solved once and the second
    finds the first's on disk. Raises :class:`ReadOnlyCache` where it cannot be created."""
    lock = Path(directory) / ".lock"
    try:
        lock.parent.mkdir(parents=True, exist_ok=True)
        lock.touch()
    except OSError as exc:
        if exc.errno in (errno.EACCES, errno.EPERM, errno.EROFS):
            raise ReadOnlyCache(str(exc)) from exc
        raise
    with exclusive_lock(lock, f"solving {directory}"):
        yield
