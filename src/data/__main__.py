"""``python -m src.data problem=burgers split=train seed=3 ntraj=128``: generate a named set.

``split=montecarlo radius=1.2 ntraj=100`` generates the Monte Carlo set into the cache entry
that :func:`src.data.cache.monte_carlo_set` reads.

A Hydra app (config ``conf/data.yaml``), so ``-m seed=0,1,2`` generates many sets in one
multirun, which Hydra's launchers can spread over processes or a cluster.

``python -m src.data experiment=paper_burgers`` generates every set the experiment's sweep
reads (``conf/experiment/``): its test and Monte Carlo sets (``eval``) and, for every seed of
its sweep, the training set of every size, largest first (a smaller one is the first
trajectories of a larger one, so only the largest is solved). ``split``, ``seed``, ``ntraj``
and ``radius`` are then the experiment's, and giving them too is refused.

``manifest=<file>`` writes, once every set is there, the list of the sets by key digest and
size: the data's identity, a small file that DVC's later stages depend on in place of the
cache folder, which a fresh clone does not have (``dvc repro --dry`` fails on a missing
dependency). ``solve=false`` solves nothing: it lists the sets and whether each is in the
cache, and writes the manifest all the same (a set's key is known before it is solved).
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from hydra.core.hydra_config import HydraConfig
from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.utils import to_absolute_path
from omegaconf import DictConfig

from src.cli import command
from src.config import check_paths, config_dict
from src.data.cache import DatasetCache
from src.data.dataset import MONTE_CARLO_SPLIT, DatasetSpec
from src.data.solver import check_method, solver_settings_from_dict
from src.files import atomic_write, check_folder, strict_json
from src.problems import problem_from_config
from src.schema import DataConfig, ExperimentDataConfig
from src.settings import (
    SettingsError,
    check_value,
    top_level_settings,
)

log = logging.getLogger("src.data")


#: The settings an experiment decides for itself.
SET_SETTINGS = ("split", "seed", "ntraj", "radius")
#: The integer settings of ``eval`` that name the test and Monte Carlo sets.
SET_EVAL = ("test_seed", "test_ntraj", "mc_seed", "mc_count")


def check_config(cfg: DictConfig) -> list[tuple[DatasetCache, int]]:
    """The cache entries ``cfg`` names and the number of trajectories of each, every setting
    checked."""
    params = config_dict(cfg)
    hydra_node = _hydra_node(cfg)
    experiment = hydra_node.runtime.choices.get("experiment")
    top = top_level_settings(ExperimentDataConfig if experiment else DataConfig, params)
    problem = problem_from_config(params["problem"])
    settings = solver_settings_from_dict(params["solver"])
    check_method(problem, settings)
    root = to_absolute_path(check_paths(params, {"cache_dir": False})["cache_dir"])
    if top.manifest is not None:
        path = Path(to_absolute_path(check_value(top.manifest, str, "manifest")))
        if path.is_dir():
            raise SettingsError(f"manifest: {path} is a folder, not a file")
        check_folder("manifest", str(path.parent))
    if experiment is None:
        requests = [_set_request(top)]
    else:
        requests = _experiment_requests(experiment, params, hydra_node)
    return [
        (DatasetCache(root, DatasetSpec(problem, split, seed, settings, radius)), ntraj)
        for split, seed, ntraj, radius in requests
    ]


def _set_request(top: DataConfig) -> tuple[str, int, int, float | None]:
    """The one set of ``split``, ``seed``, ``ntraj`` and ``radius``."""
    if top.ntraj < 1:
        raise SettingsError(f"ntraj: must be a positive integer, got {top.ntraj}")
    return top.split, top.seed, top.ntraj, top.radius


def _hydra_node(cfg: DictConfig) -> DictConfig:
    """Hydra's own settings of ``cfg``'s job: in ``cfg`` where a multirun's pre-launch check
    composed it (:class:`~src.config.CheckJobs`), else those of the running job."""
    return cfg.hydra if "hydra" in cfg else HydraConfig.get()


def _experiment_requests(
    experiment: str, params: Mapping[str, Any], hydra_node: DictConfig
) -> list[tuple]:
    """The sets the sweep of ``experiment`` reads: test, Monte Carlo, then every training set
    (seeds and sizes from its ``hydra.sweeper.params``)."""
    given = [o.split("=", 1)[0].lstrip("+~") for o in hydra_node.overrides.task]
    for name in SET_SETTINGS:
        if name in given:
            raise SettingsError(
                f"{name}: experiment={experiment} names its own sets; leave out "
                + ", ".join(SET_SETTINGS)
            )
    evaluation = params.get("eval")
    if not isinstance(evaluation, Mapping):
        raise SettingsError(f"eval: experiment={experiment} names no evaluation sets")
    e = {name: check_value(evaluation.get(name), int, f"eval.{name}") for name in SET_EVAL}
    e["mc_radius"] = check_value(evaluation.get("mc_radius"), float, "eval.mc_radius")
    sweep = hydra_node.sweeper.params or {}
    seeds, sizes = (_sweep_values(sweep, name, experiment) for name in ("seed", "ntraj"))
    requests = [
        ("test", e["test_seed"], e["test_ntraj"], None),
        (MONTE_CARLO_SPLIT, e["mc_seed"], e["mc_count"], e["mc_radius"]),
    ]
    for seed in seeds:
        requests += [("train", seed, n, None) for n in sorted(sizes, reverse=True)]
    return requests


def _sweep_values(sweep: Mapping[str, Any], name: str, experiment: str) -> list[int]:
    """The integers an experiment's sweep gives ``name`` (a list, a range or one value)."""
    if name not in sweep:
        raise SettingsError(f"hydra.sweeper.params.{name}: experiment={experiment} has none")
    override = OverridesParser.create().parse_override(f"{name}={sweep[name]}")
    values = list(override.sweep_iterator()) if override.is_sweep_override() else [override.value()]
    for value in values:
        check_value(value, int, f"hydra.sweeper.params.{name}")
        if value < (1 if name == "ntraj" else 0):
            raise SettingsError(f"hydra.sweeper.params.{name}: {value} is out of range")
    return values


def manifest(requests: list[tuple[DatasetCache, int]]) -> dict[str, Any]:
    """The sets of ``requests`` by name, key digest and size (the ``manifest`` file)."""
    sets = []
    for cache, ntraj in requests:
        spec = cache.spec
        name = f"{spec.problem.name}/{spec.split} seed {spec.seed}"
        sets.append({"set": name, "key": spec.digest, "ntraj": ntraj})
    return {"sets": sets}


def generate(cache: DatasetCache, ntraj: int, params: Mapping[str, Any]) -> str:
    """Generate (or load from the cache) one set ``check_config`` gave; return its path."""
    dataset, path = cache.get(ntraj, n_jobs=params["n_jobs"], progress=params["progress"])
    meta = dataset.metadata
    summary = (
        f"{path}\n"
        f"  {cache.spec.problem.name} {cache.spec.split} seed {cache.spec.seed}: "
        f"{dataset.n_trajectories} "
        f"trajectories, {dataset.n_points} points, {meta['rejected']} rejected, "
        f"{meta['seconds_per_trajectory_median']:.3f} s per trajectory (median), "
        f"assembled {meta.get('created', '?')} ({meta.get('newly_solved', 0)} solved for it, "
        f"in {meta.get('wall_seconds_new', 0.0):.1f} s)"
    )
    print(summary)
    return str(path)


@command("data", check=check_config)
def main(cfg: DictConfig, requests: list) -> str | None:
    """Solve and assemble every requested set (a read-only cache that lacks trajectories is
    a refused setting)."""
    params = config_dict(cfg)
    if params["solve"]:
        paths = [generate(cache, ntraj, params) for cache, ntraj in requests]
    else:
        for cache, ntraj in requests:
            there = "in the cache" if cache.cached(ntraj) is not None else "missing"
            print(f"{cache.spec.problem.name} {cache.spec.split} seed {cache.spec.seed}, "
                  f"{ntraj} trajectories: {there}")  # fmt: skip
        paths = []
    if params["manifest"] is not None:
        path = Path(to_absolute_path(params["manifest"]))
        text = strict_json(manifest(requests)) + "\n"
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write(path, lambda f: f.write(text.encode()))
    return paths[0] if len(paths) == 1 else None


if __name__ == "__main__":
    main()
