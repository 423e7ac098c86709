"""The dataset cache: solved trajectories on disk, keyed by everything that determines them.

Layout under the cache root::

    <problem>/<split>/seed<seed>-<key>/
        key.json                  what the key hashes (problem, split, seed, solver, version)
        trajectories/000017.npz   one solved trajectory (index 17), written atomically
        ntraj<N>.npz, .json       an assembled set of the first N trajectories + sidecar

A set of ``N`` trajectories is the first ``N`` indices; asking for more solves only the
missing ones. Every file is written to a temporary name and renamed into place, so an
interrupted run leaves either the old file or the new one. A file that cannot be read back
whole (truncated, corrupt, wrong content) is reported, deleted and solved again, never used.
Processes that ask for the same set at once take turns on its lock file (POSIX ``flock``), so
a trajectory is solved once however many sweep jobs need it.
"""

from __future__ import annotations

import fcntl
import hashlib
import json
import logging
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from src.control.lqr import solve_lqr
from src.data.generate import SolvedTrajectory, solve_many
from src.data.solver import SolverSettings
from src.data.trajectory import Trajectory
from src.files import atomic_write
from src.problems.base import OptimalControlProblem

log = logging.getLogger(__name__)

#: Bump when the stored content or its meaning changes: old caches then miss.
FORMAT_VERSION = 1
_TRAJ_ARRAYS = ("x0", "t", "x", "lam", "u", "V")


class CorruptCacheFile(RuntimeError):
    """A cache file exists but cannot be read back whole."""


@dataclass
class Dataset:
    """Samples ``(x, λ, u*, V)`` of open-loop optimal trajectories with their index and time."""

    x: np.ndarray
    lam: np.ndarray
    u: np.ndarray
    V: np.ndarray
    t: np.ndarray
    traj: np.ndarray
    x0: np.ndarray
    metadata: dict[str, Any] = field(default_factory=dict)

    @property
    def n_points(self) -> int:
        return int(self.x.shape[0])

    @property
    def n_trajectories(self) -> int:
        return int(self.x0.shape[0])

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: getattr(self, k) for k in ("x", "lam", "u", "V", "t", "traj", "x0")}


def cache_key(
    problem: OptimalControlProblem,
    split: str,
    seed: int,
    settings: SolverSettings,
    radius: float | None = None,
) -> dict[str, Any]:
    """Everything that determines a set's trajectories (the number of them excepted)."""
    key = {
        "format_version": FORMAT_VERSION,
        "problem": problem.config(),
        "split": split,
        "seed": int(seed),
        "solver": settings.to_dict(),
    }
    if radius is not None:  # only then, so that the keys of ordinary sets stay as they were
        key["radius"] = float(radius)
    return key


def key_digest(key: dict[str, Any]) -> str:
    return hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()[:16]


# ------------------------------------------------------------------ atomic file helpers
def save_npz(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """Write ``arrays`` to ``path`` atomically."""
    atomic_write(path, lambda f: np.savez(f, **arrays))


def save_json(path: Path, payload: dict[str, Any]) -> None:
    """Write ``payload`` to ``path`` atomically."""
    atomic_write(path, lambda f: f.write(json.dumps(payload, indent=2, sort_keys=True).encode()))


def load_npz(path: Path, required: tuple[str, ...]) -> dict[str, np.ndarray]:
    """Read every array of ``path`` (the zip CRCs are checked); raise :class:`CorruptCacheFile`."""
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
    except Exception as exc:  # truncated zips, bad CRCs, garbage: all mean "corrupt"
        raise CorruptCacheFile(f"{path}: {type(exc).__name__}: {exc}") from exc
    missing = [k for k in required if k not in arrays]
    if missing:
        raise CorruptCacheFile(f"{path}: missing arrays {missing}")
    return arrays


def _digest_arrays(arrays: dict[str, np.ndarray]) -> str:
    h = hashlib.sha256()
    for k in sorted(arrays):
        h.update(k.encode())
        h.update(np.ascontiguousarray(arrays[k]).tobytes())
    return h.hexdigest()


# --------------------------------------------------------------------------- the cache
class DatasetCache:
    """Solved trajectories of one ``(problem, split, seed, solver settings)`` on disk.

    ``radius`` draws the initial conditions at ``‖x0 - x_f‖ = radius`` (the Monte Carlo set)
    instead of from the problem's distribution.
    """

    def __init__(
        self,
        root: str | Path,
        problem: OptimalControlProblem,
        split: str,
        seed: int,
        settings: SolverSettings,
        radius: float | None = None,
    ) -> None:
        if radius is not None and not radius > 0:
            raise ValueError(f"radius must be positive, got {radius}")
        self.problem = problem
        self.split = split
        self.seed = int(seed)
        self.settings = settings
        self.radius = None if radius is None else float(radius)
        self.key = cache_key(problem, split, seed, settings, self.radius)
        self.directory = (
            Path(root) / problem.name / split / f"seed{self.seed}-{key_digest(self.key)}"
        )
        self.trajectory_dir = self.directory / "trajectories"

    def trajectory_path(self, index: int) -> Path:
        return self.trajectory_dir / f"{index:06d}.npz"

    def dataset_path(self, ntraj: int) -> Path:
        return self.directory / f"ntraj{ntraj}.npz"

    # --------------------------------------------------------------- one trajectory
    def save_trajectory(self, solved: SolvedTrajectory) -> None:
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
        save_npz(self.trajectory_path(solved.index), arrays)

    def load_trajectory(self, index: int) -> SolvedTrajectory | None:
        """The cached trajectory ``index``, or ``None`` if absent or corrupt (then deleted)."""
        path = self.trajectory_path(index)
        if not path.exists():
            return None
        try:
            a = load_npz(path, (*_TRAJ_ARRAYS, "index", "rejected", "seconds"))
            n, m = self.problem.n_states, self.problem.n_controls
            M = a["t"].shape[0]
            shapes_ok = (
                int(a["index"]) == index
                and a["x0"].shape == (n,)
                and a["x"].shape == (M, n)
                and a["lam"].shape == (M, n)
                and a["u"].shape == (M, m)
                and a["V"].shape == (M,)
            )
            if not shapes_ok:
                raise CorruptCacheFile(f"{path}: arrays of the wrong shape or index")
        except CorruptCacheFile as exc:
            log.warning("corrupt cache file, solving it again: %s", exc)
            path.unlink(missing_ok=True)
            return None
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

    # ----------------------------------------------------------------------- a set
    def get(self, ntraj: int, n_jobs: int = 1, progress: bool = True) -> tuple[Dataset, Path]:
        """The set of the first ``ntraj`` trajectories, solving only those not cached.

        Returns the dataset and the path of its assembled ``.npz`` (sidecar beside it).
        """
        if int(ntraj) <= 0:
            raise ValueError(f"ntraj must be a positive integer, got {ntraj}")
        ntraj = int(ntraj)
        path = self.dataset_path(ntraj)
        # read without the lock (a process solving another size must not block readers),
        # then again under it: another process may have assembled the set meanwhile
        dataset = _load_assembled(path)
        if dataset is None:
            with self._exclusive():
                dataset = _load_assembled(path)
                if dataset is None:
                    return self._solve_and_assemble(ntraj, path, n_jobs, progress)
        return dataset, path

    @contextmanager
    def _exclusive(self) -> Iterator[None]:
        """Hold this set's lock file: processes asking for the same set at once (parallel
        sweep jobs) take turns, so each missing trajectory is solved once; the second finds
        the first's trajectories on disk."""
        self.directory.mkdir(parents=True, exist_ok=True)
        with open(self.directory / ".lock", "a") as lock:
            try:
                fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                log.info("waiting for another process solving %s", self.directory)
                fcntl.flock(lock, fcntl.LOCK_EX)
            try:
                yield
            finally:
                fcntl.flock(lock, fcntl.LOCK_UN)

    def _solve_and_assemble(
        self, ntraj: int, path: Path, n_jobs: int, progress: bool
    ) -> tuple[Dataset, Path]:
        save_json(self.directory / "key.json", self.key)
        solved: dict[int, SolvedTrajectory] = {}
        for i in range(ntraj):
            cached = self.load_trajectory(i)
            if cached is not None:
                solved[i] = cached
        missing = [i for i in range(ntraj) if i not in solved]
        start = time.perf_counter()
        if missing:
            lqr = solve_lqr(self.problem)
            results = solve_many(
                self.problem,
                lqr,
                self.settings,
                self.seed,
                self.split,
                missing,
                n_jobs,
                radius=self.radius,
            )
            if progress:
                from tqdm import tqdm

                results = tqdm(
                    results,
                    total=len(missing),
                    unit="traj",
                    desc=f"{self.problem.name}/{self.split} seed {self.seed}",
                )
            for result in results:
                self.save_trajectory(result)  # saved as it arrives: an interrupted run resumes
                solved[result.index] = result
        wall = time.perf_counter() - start
        dataset = assemble(self.problem, [solved[i] for i in range(ntraj)])
        dataset.metadata.update(
            {
                "key": self.key,
                "ntraj": ntraj,
                "newly_solved": len(missing),
                "wall_seconds_new": wall,
                "n_jobs": n_jobs,
                "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
            }
        )
        save_dataset(path, dataset)
        return dataset, path


def _load_assembled(path: Path) -> Dataset | None:
    """The assembled set at ``path``, or ``None`` if there is none; a corrupt one is reported
    and deleted, never used."""
    if not path.exists():
        return None
    try:
        return load_dataset(path)
    except CorruptCacheFile as exc:
        log.warning("corrupt dataset file, assembling it again: %s", exc)
        path.unlink(missing_ok=True)
        return None


def assemble(problem: OptimalControlProblem, solved: list[SolvedTrajectory]) -> Dataset:
    """Concatenate solved trajectories into one :class:`Dataset` (in index order)."""
    parts = [s.trajectory for s in solved]
    seconds = [s.seconds for s in solved]
    metadata = {
        "problem": problem.config(),
        "n_trajectories": len(parts),
        "n_points": int(sum(len(p) for p in parts)),
        "rejected": int(sum(s.rejected for s in solved)),
        "solve_seconds_total": float(np.sum(seconds)),
        "seconds_per_trajectory_median": float(np.median(seconds)),
        "points_per_trajectory": [len(p) for p in parts],
        "horizons": [float(p.horizon) for p in parts],
    }
    return Dataset(
        x=np.concatenate([p.x for p in parts]),
        lam=np.concatenate([p.lam for p in parts]),
        u=np.concatenate([p.u for p in parts]),
        V=np.concatenate([p.V for p in parts]),
        t=np.concatenate([p.t for p in parts]),
        traj=np.concatenate([np.full(len(p), s.index) for p, s in zip(parts, solved, strict=True)]),
        x0=np.stack([s.x0 for s in solved]),
        metadata=metadata,
    )


def save_dataset(path: Path, dataset: Dataset) -> None:
    """Write the arrays and a JSON sidecar (``.json`` beside) holding metadata and a checksum.

    The sidecar is written first, so a set whose ``.npz`` exists always has its sidecar.
    """
    arrays = dataset.arrays()
    meta = dict(dataset.metadata, sha256=_digest_arrays(arrays))
    save_json(path.with_suffix(".json"), meta)
    save_npz(path, arrays)


def load_dataset(path: str | Path) -> Dataset:
    """Load a set written by :func:`save_dataset`, verifying its checksum."""
    path = Path(path)
    arrays = load_npz(path, ("x", "lam", "u", "V", "t", "traj", "x0"))
    sidecar = path.with_suffix(".json")
    try:
        meta = json.loads(sidecar.read_text())
    except (OSError, ValueError) as exc:
        raise CorruptCacheFile(f"{sidecar}: unreadable sidecar ({exc})") from exc
    if meta.get("sha256") != _digest_arrays(arrays):
        raise CorruptCacheFile(f"{path}: checksum does not match its sidecar")
    return Dataset(**arrays, metadata=meta)
