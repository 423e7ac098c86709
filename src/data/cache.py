"""The dataset cache: the sets a :class:`~src.data.dataset.DatasetSpec` names, solved once.

Layout under the cache root::

    <problem>/<split>/seed<seed>-<digest>/
        key.json                  what the digest hashes (DatasetSpec.key)
        trajectories/000017.npz   one solved trajectory (index 17), written atomically
        ntraj<N>.npz, .json       an assembled set of the first N trajectories + sidecar

A set of ``N`` trajectories is the first ``N`` indices; asking for more solves only the
missing ones. Every file is written to a temporary name and renamed into place, so an
interrupted run leaves either the old file or the new one. A file that cannot be read back
whole is reported, deleted and solved again, never used. Processes that ask for the same set
at once take turns on its lock file (POSIX ``flock``), so a trajectory is solved once however
many sweep jobs need it.
"""

from __future__ import annotations

import json
import logging
import time
from pathlib import Path

import numpy as np

from src.control.lqr import solve_lqr
from src.data.dataset import (
    CorruptCacheFile,
    Dataset,
    DatasetSpec,
    MonteCarloSet,
    load_dataset,
    save_dataset,
    save_json,
)
from src.data.generate import SolvedTrajectory, solve_many
from src.data.trajectory_store import ReadOnlyCache, TrajectoryStore, discard, folder_lock
from src.problems import problem_identity
from src.problems.base import OptimalControlProblem
from src.progress import bar as progress_bar
from src.provenance import code_version
from src.settings import setting_error

log = logging.getLogger(__name__)


class DatasetCache:
    """The set ``spec`` names, on disk under ``root``."""

    def __init__(self, root: str | Path, spec: DatasetSpec) -> None:
        if not isinstance(spec, DatasetSpec):
            raise TypeError(f"DatasetCache needs a DatasetSpec, got {type(spec).__name__}")
        self.spec = spec
        self.key = spec.key()
        self.directory = (
            Path(root) / spec.problem.name / spec.split / f"seed{spec.seed}-{spec.digest}"
        )
        self.trajectories = TrajectoryStore(self.directory / "trajectories", spec.problem)

    def dataset_path(self, ntraj: int) -> Path:
        return self.directory / f"ntraj{ntraj}.npz"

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
                with folder_lock(self.directory):
                    dataset = self._load_assembled(path, ntraj)
                    if dataset is None:
                        return self._solve_and_assemble(ntraj, path, n_jobs, progress)
            except ReadOnlyCache:
                return self._assemble_read_only(ntraj), path
        return dataset, path

    def cached(self, ntraj: int) -> Dataset | None:
        """The assembled set of the first ``ntraj`` trajectories if the cache holds it
        (verified), ``None`` otherwise; nothing is solved."""
        return self._load_assembled(self.dataset_path(int(ntraj)), int(ntraj))

    def _assemble_read_only(self, ntraj: int) -> Dataset:
        """The set from the trajectories of a cache this process cannot write to, assembled in
        memory; a clear error if any is missing (it cannot be solved into that cache)."""
        solved = [self.trajectories.load(i) for i in range(ntraj)]
        missing = [i for i, s in enumerate(solved) if s is None]
        if missing:
            raise setting_error(
                "paths.cache_dir",
                f"{self.directory} is read-only and lacks {len(missing)} of the {ntraj} "
                "trajectories asked for",
            )
        log.info("read-only cache %s: set of %d assembled in memory", self.directory, ntraj)
        dataset = assemble(self.spec.problem, solved)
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
            discard(path)
            return None
        return dataset

    def _check_key_file(self) -> None:
        """``key.json`` (for people reading the cache: the folder's digest is what the code
        goes by) written where missing; one that is unreadable or names another set is
        reported and written again."""
        path = self.directory / "key.json"
        expected = json.loads(json.dumps(self.key))  # as JSON reads it back
        try:
            if json.loads(path.read_text()) == expected:
                return
            log.warning("%s names another set than its folder's; written again", path)
        except FileNotFoundError:
            pass
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            log.warning("%s is unreadable (%s); written again", path, exc)
        save_json(path, self.key)

    def _solve_and_assemble(
        self, ntraj: int, path: Path, n_jobs: int, progress: bool
    ) -> tuple[Dataset, Path]:
        spec = self.spec
        self._check_key_file()
        solved: dict[int, SolvedTrajectory] = {}
        for i in range(ntraj):
            cached = self.trajectories.load(i)
            if cached is not None:
                solved[i] = cached
        missing = [i for i in range(ntraj) if i not in solved]
        start = time.perf_counter()
        if missing:
            results = solve_many(spec, solve_lqr(spec.problem), missing, n_jobs)
            if progress:
                results = progress_bar(
                    results,
                    total=len(missing),
                    unit="traj",
                    desc=f"{spec.problem.name}/{spec.split} seed {spec.seed}",
                )
            for result in results:
                self.trajectories.save(result)  # saved as it arrives: a rerun resumes
                solved[result.index] = result
        wall = time.perf_counter() - start
        dataset = assemble(spec.problem, [solved[i] for i in range(ntraj)])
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
        "problem": problem_identity(problem.config()),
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


def fetch(
    root: str | Path, spec: DatasetSpec, ntraj: int, n_jobs: int = 1, progress: bool = True
) -> tuple[Dataset, Path]:
    """The first ``ntraj`` trajectories of ``spec`` from the cache under ``root``, solved
    where missing, and the path of the assembled set."""
    return DatasetCache(root, spec).get(ntraj, n_jobs=n_jobs, progress=progress)


def monte_carlo_set(
    root: str | Path, spec: DatasetSpec, count: int, n_jobs: int = 1, progress: bool = True
) -> MonteCarloSet:
    """The ``count`` initial conditions of the Monte Carlo set ``spec`` (one with a radius,
    :meth:`DatasetSpec.monte_carlo`) and their optimal costs, solved where missing."""
    if spec.radius is None:
        raise setting_error("radius", "the Monte Carlo set needs a radius")
    dataset, _ = fetch(root, spec, count, n_jobs, progress)
    return MonteCarloSet.from_dataset(dataset)
