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

import errno
import hashlib
import json
import logging
import re
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from src.control.lqr import solve_lqr
from src.data.generate import SolvedTrajectory, solve_many
from src.data.solver import SolverSettings
from src.data.trajectory import Trajectory
from src.files import atomic_write, exclusive_lock
from src.problems.base import OptimalControlProblem
from src.provenance import code_version
from src.settings import setting_error

log = logging.getLogger(__name__)

#: Bump when the stored content or its meaning changes (a code change that changes what the
#: solvers return included): old caches then miss.
FORMAT_VERSION = 2
_TRAJ_ARRAYS = ("x0", "t", "x", "lam", "u", "V")
#: Every array of a trajectory file; ``digest`` is the sha256 of the others.
_TRAJ_FILE_ARRAYS = (*_TRAJ_ARRAYS, "index", "rejected", "seconds", "horizon", "failures", "info")
#: A split names a folder of the cache: letters, digits, ``_``, ``-``, ``.`` (not leading).
_SPLIT_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]*")


class CorruptCacheFile(RuntimeError):
    """A cache file exists but cannot be read back whole."""


class ReadOnlyCache(RuntimeError):
    """The cache folder cannot be written to (no lock file can be made)."""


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

    #: The arrays of a set, in file order.
    ARRAYS: ClassVar[tuple[str, ...]] = ("x", "lam", "u", "V", "t", "traj", "x0")

    @property
    def n_points(self) -> int:
        return int(self.x.shape[0])

    @property
    def n_trajectories(self) -> int:
        return int(self.x0.shape[0])

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: getattr(self, k) for k in self.ARRAYS}

    @property
    def digest(self) -> str:
        """What identifies the set's content: its cache key's digest and its number of
        trajectories (a set of ``N`` is its key's first ``N``); ``""`` outside the cache."""
        return self.digest_of(self.metadata)

    @staticmethod
    def digest_of(metadata: dict[str, Any]) -> str:
        """:attr:`digest` from a set's ``metadata``."""
        if "key" not in metadata or "ntraj" not in metadata:
            return ""
        return f"{key_digest(metadata['key'])}-n{metadata['ntraj']}"


def cache_key(
    problem: OptimalControlProblem,
    split: str,
    seed: int,
    settings: SolverSettings,
    radius: float | None = None,
) -> dict[str, Any]:
    """Everything that determines a set's trajectories (the number of them excepted): the
    problem's parameters, the split, the seed, every setting of the solver's method and the
    format version."""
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
    with open(path, "rb") as f:
        if f.read(4) != b"PK\x03\x04":
            raise CorruptCacheFile(f"{path}: not an .npz (zip) archive")
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
    except Exception as exc:  # truncated zips, bad CRCs, garbage: all mean "corrupt"
        raise CorruptCacheFile(f"{path}: {type(exc).__name__}: {exc}") from exc
    missing = [k for k in required if k not in arrays]
    if missing:
        raise CorruptCacheFile(f"{path}: missing arrays {missing}")
    return arrays


def _digest_arrays(arrays: dict[str, np.ndarray], metadata: dict[str, Any] | None = None) -> str:
    """sha256 of the arrays (names, dtypes, shapes, bytes) and of ``metadata`` as JSON."""
    h = hashlib.sha256()
    for k in sorted(arrays):
        a = np.ascontiguousarray(arrays[k])
        h.update(f"{k}:{a.dtype.str}:{a.shape}".encode())
        h.update(a.tobytes())
    if metadata is not None:
        h.update(json.dumps(metadata, sort_keys=True).encode())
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
        if not isinstance(split, str) or not _SPLIT_NAME.fullmatch(split):
            raise setting_error(
                "split",
                f"must be a name of letters, digits, '_', '-' and '.' (a folder of the cache), "
                f"got {split!r}",
            )
        if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
            raise setting_error("seed", f"must be a non-negative integer, got {seed!r}")
        if radius is not None and (
            isinstance(radius, bool) or not isinstance(radius, int | float) or not radius > 0
        ):
            raise setting_error("radius", f"must be a positive number or null, got {radius!r}")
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
        arrays["digest"] = np.array(_digest_arrays(arrays))
        save_npz(self.trajectory_path(solved.index), arrays)

    def load_trajectory(self, index: int) -> SolvedTrajectory | None:
        """The cached trajectory ``index``, or ``None`` if absent or corrupt (then deleted)."""
        path = self.trajectory_path(index)
        if not path.exists():
            return None
        try:
            return self._read_trajectory(path, index)
        except CorruptCacheFile as exc:
            log.warning("corrupt cache file, solving it again: %s", exc)
            self._discard(path)
            return None

    def _read_trajectory(self, path: Path, index: int) -> SolvedTrajectory:
        """Trajectory ``index`` from ``path``, every array present, of the right shape and
        matching its digest; raise :class:`CorruptCacheFile` otherwise."""
        a = load_npz(path, (*_TRAJ_FILE_ARRAYS, "digest"))
        digest = str(a.pop("digest"))
        if set(a) != set(_TRAJ_FILE_ARRAYS) or digest != _digest_arrays(a):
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

    @staticmethod
    def _discard(path: Path) -> None:
        """Delete a corrupt file; in a read-only cache it stays, and is not used."""
        try:
            path.unlink(missing_ok=True)
        except OSError as exc:
            log.warning("cannot delete %s: %s", path, exc)

    # ----------------------------------------------------------------------- a set
    def get(self, ntraj: int, n_jobs: int = 1, progress: bool = True) -> tuple[Dataset, Path]:
        """The set of the first ``ntraj`` trajectories, solving only those not cached.

        Returns the dataset and the path of its assembled ``.npz`` (sidecar beside it).
        """
        if isinstance(ntraj, bool) or not isinstance(ntraj, int | np.integer) or ntraj <= 0:
            raise setting_error("ntraj", f"must be a positive integer, got {ntraj!r}")
        ntraj = int(ntraj)
        path = self.dataset_path(ntraj)
        # read without the lock (a process solving another size must not block readers),
        # then again under it: another process may have assembled the set meanwhile
        dataset = self._load_assembled(path, ntraj)
        if dataset is None:
            try:
                with self._exclusive():
                    dataset = self._load_assembled(path, ntraj)
                    if dataset is None:
                        return self._solve_and_assemble(ntraj, path, n_jobs, progress)
            except ReadOnlyCache:
                return self._assemble_read_only(ntraj), path
        return dataset, path

    def _assemble_read_only(self, ntraj: int) -> Dataset:
        """The set from the trajectories of a cache this process cannot write to, assembled in
        memory; a clear error if any is missing (it cannot be solved into that cache)."""
        solved = [self.load_trajectory(i) for i in range(ntraj)]
        missing = [i for i, s in enumerate(solved) if s is None]
        if missing:
            raise setting_error(
                "cache_dir",
                f"{self.directory} is read-only and lacks {len(missing)} of the {ntraj} "
                "trajectories asked for",
            )
        log.info("read-only cache %s: set of %d assembled in memory", self.directory, ntraj)
        dataset = assemble(self.problem, solved)
        dataset.metadata.update({"key": self.key, "ntraj": ntraj})
        return dataset

    def _load_assembled(self, path: Path, ntraj: int) -> Dataset | None:
        """The assembled set at ``path``, or ``None`` if there is none; one that is corrupt or
        whose sidecar names another key or size is reported and deleted, never used."""
        if not path.exists():
            return None
        try:
            dataset = load_dataset(path)
            meta = dataset.metadata
            if meta.get("key") != self.key or meta.get("ntraj") != ntraj:
                raise CorruptCacheFile(f"{path}: sidecar of another set (key or size)")
            if dataset.n_trajectories != ntraj:
                raise CorruptCacheFile(
                    f"{path}: {dataset.n_trajectories} trajectories, not {ntraj}"
                )
        except CorruptCacheFile as exc:
            log.warning("corrupt dataset file, assembling it again: %s", exc)
            self._discard(path)
            return None
        return dataset

    @contextmanager
    def _exclusive(self) -> Iterator[None]:
        """Hold this set's lock file: processes asking for the same set at once (parallel
        sweep jobs) take turns, so each missing trajectory is solved once; the second finds
        the first's trajectories on disk. Raises :class:`ReadOnlyCache` where the lock file
        cannot be created."""
        lock = self.directory / ".lock"
        try:
            self.directory.mkdir(parents=True, exist_ok=True)
            lock.touch()
        except OSError as exc:
            if exc.errno in (errno.EACCES, errno.EPERM, errno.EROFS):
                raise ReadOnlyCache(str(exc)) from exc
            raise
        with exclusive_lock(lock, f"solving {self.directory}"):
            yield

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
                "code": code_version(),
            }
        )
        save_dataset(path, dataset)
        return dataset, path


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
    """Write the arrays and a JSON sidecar (``.json`` beside) holding the metadata and a
    checksum of both.

    The sidecar is written first, so a set whose ``.npz`` exists always has its sidecar.
    """
    arrays = dataset.arrays()
    meta = dict(dataset.metadata, sha256=_digest_arrays(arrays, dataset.metadata))
    save_json(path.with_suffix(".json"), meta)
    save_npz(path, arrays)


def load_dataset(path: str | Path) -> Dataset:
    """Load a set written by :func:`save_dataset`, verifying its checksum (arrays and
    metadata)."""
    path = Path(path)
    arrays = load_npz(path, tuple(Dataset.ARRAYS))
    sidecar = path.with_suffix(".json")
    try:
        meta = json.loads(sidecar.read_text())
    except (OSError, ValueError) as exc:
        raise CorruptCacheFile(f"{sidecar}: unreadable sidecar ({exc})") from exc
    if not isinstance(meta, dict):
        raise CorruptCacheFile(f"{sidecar}: not a sidecar")
    checksum = meta.pop("sha256", None)
    if set(arrays) != set(Dataset.ARRAYS) or checksum != _digest_arrays(arrays, meta):
        raise CorruptCacheFile(f"{path}: checksum does not match its sidecar")
    return Dataset(**arrays, metadata=dict(meta, sha256=checksum))
