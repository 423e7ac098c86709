"""``python -m src.data problem=burgers split=train seed=3 ntraj=128``: generate a named set.

``split=montecarlo radius=1.2 ntraj=100`` generates the Monte Carlo set into the cache entry
that :func:`src.evaluation.monte_carlo_set` reads.

A Hydra app (config ``conf/data.yaml``), so ``-m seed=0,1,2`` generates many sets in one
multirun, which Hydra's launchers can spread over processes or a cluster.
"""

from __future__ import annotations

import logging
import sys

import hydra
from hydra.utils import to_absolute_path
from omegaconf import DictConfig, OmegaConf

from src.data.cache import DatasetCache
from src.data.solver import SolverSettings
from src.problems import make_problem

log = logging.getLogger("src.data")


def generate(cfg: DictConfig) -> str:
    """Generate (or load from the cache) the set ``cfg`` names; return its path."""
    problem_cfg = OmegaConf.to_container(cfg.problem, resolve=True)
    problem = make_problem(problem_cfg.pop("name"), **problem_cfg)
    settings = SolverSettings.from_dict(OmegaConf.to_container(cfg.solver, resolve=True))
    cache = DatasetCache(
        to_absolute_path(cfg.cache_dir),
        problem,
        cfg.split,
        cfg.seed,
        settings,
        radius=cfg.get("radius"),
    )
    dataset, path = cache.get(cfg.ntraj, n_jobs=cfg.n_jobs, progress=cfg.progress)
    meta = dataset.metadata
    summary = (
        f"{path}\n"
        f"  {problem.name} {cfg.split} seed {cfg.seed}: {dataset.n_trajectories} trajectories, "
        f"{dataset.n_points} points, {meta['rejected']} rejected, "
        f"{meta['seconds_per_trajectory_median']:.3f} s per trajectory (median), "
        f"{meta['newly_solved']} newly solved in {meta['wall_seconds_new']:.1f} s"
    )
    print(summary)
    return str(path)


@hydra.main(config_path="../../conf", config_name="data", version_base="1.3")
def main(cfg: DictConfig) -> str:
    try:
        return generate(cfg)
    except ValueError as exc:
        log.error("%s", exc)
        sys.exit(2)


if __name__ == "__main__":
    main()
