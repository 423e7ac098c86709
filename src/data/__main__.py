"""``python -m src.data problem=burgers split=train seed=3 ntraj=128``: generate a named set.

``split=montecarlo radius=1.2 ntraj=100`` generates the Monte Carlo set into the cache entry
that :func:`src.data.cache.monte_carlo_set` reads.

A Hydra app (config ``conf/data.yaml``), so ``-m seed=0,1,2`` generates many sets in one
multirun, which Hydra's launchers can spread over processes or a cluster.
"""

from __future__ import annotations

import logging

import hydra
from hydra.utils import to_absolute_path
from omegaconf import DictConfig

from src.config import (
    check_folder,
    check_jobs,
    check_scalar,
    config_dict,
    exit_invalid,
    hydra_cli,
)
from src.data.cache import DatasetCache
from src.data.dataset import DatasetSpec
from src.data.solver import solver_settings_from_dict
from src.problems import make_problem
from src.runtime import reuse_freed_memory
from src.settings import SettingsError, check_known

log = logging.getLogger("src.data")

#: The settings of ``conf/data.yaml``.
SETTINGS = (
    "problem",
    "solver",
    "split",
    "seed",
    "ntraj",
    "radius",
    "n_jobs",
    "cache_dir",
    "progress",
)


def check_config(cfg: DictConfig) -> tuple[DatasetCache, dict]:
    """The cache entry ``cfg`` names and its plain settings, every setting checked."""
    params = config_dict(cfg)
    check_known(params, SETTINGS, "top-level")
    problem_params = dict(params["problem"])
    problem = make_problem(problem_params.pop("name"), **problem_params)
    settings = solver_settings_from_dict(params["solver"])
    check_scalar(params, "ntraj", int)
    if params["ntraj"] < 1:
        raise SettingsError(f"ntraj: must be a positive integer, got {params['ntraj']}")
    check_scalar(params, "radius", float | None)
    check_scalar(params, "progress", bool)
    check_jobs(params)
    check_folder("cache_dir", params["cache_dir"], writable=False)
    spec = DatasetSpec(problem, params["split"], params["seed"], settings, params["radius"])
    cache = DatasetCache(to_absolute_path(params["cache_dir"]), spec)
    return cache, params


def generate(cache: DatasetCache, params: dict) -> str:
    """Generate (or load from the cache) the set ``check_config`` gave; return its path."""
    dataset, path = cache.get(params["ntraj"], n_jobs=params["n_jobs"], progress=params["progress"])
    meta = dataset.metadata
    summary = (
        f"{path}\n"
        f"  {cache.spec.problem.name} {cache.spec.split} seed {cache.spec.seed}: "
        f"{dataset.n_trajectories} "
        f"trajectories, {dataset.n_points} points, {meta['rejected']} rejected, "
        f"{meta['seconds_per_trajectory_median']:.3f} s per trajectory (median), "
        f"{meta.get('newly_solved', 0)} newly solved in {meta.get('wall_seconds_new', 0.0):.1f} s"
    )
    print(summary)
    return str(path)


@hydra.main(config_path="../../conf", config_name="data", version_base="1.3")
def main(cfg: DictConfig) -> str | None:
    try:
        cache, params = check_config(cfg)
    except (ValueError, TypeError) as exc:  # nothing solved, nothing written
        exit_invalid(exc)
    reuse_freed_memory()
    try:
        return generate(cache, params)
    except SettingsError as exc:  # e.g. a read-only cache that lacks trajectories
        exit_invalid(exc)


if __name__ == "__main__":
    hydra_cli(main)
