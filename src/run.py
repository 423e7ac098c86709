"""``python -m src.run [-m] problem=… arch=… ntraj=… seed=…``: one trial per Hydra job.

Each job turns its config into a :class:`~src.trial.TrialSpec` once, runs it
(:func:`~src.trial.run_trial`: data from the cache, training, the closed-loop tests, an MLflow
run) and writes ``outcome.json`` in its output folder. A job whose trial raises is recorded as
a failed run and the sweep goes on; at the end of a multirun :class:`SweepCallback` prints what
finished, was skipped (done before) and failed, writes ``summary.json`` in the sweep folder and
exits non-zero if anything failed. A single run that fails exits with status 1.
"""

from __future__ import annotations

import json
import logging
import sys
from pathlib import Path
from typing import Any

import hydra
import torch
from hydra.core.hydra_config import HydraConfig
from hydra.types import RunMode
from hydra.utils import to_absolute_path
from omegaconf import DictConfig
from threadpoolctl import threadpool_limits

from src.config import (
    CheckJobs,
    check_buildable,
    check_folder,
    check_jobs,
    check_scalar,
    config_dict,
    exit_invalid,
    hydra_cli,
)
from src.data.solver import solver_settings_from_dict
from src.evaluation.simulate import SimulationSettings
from src.files import atomic_write
from src.settings import SettingsError, check_known, settings_from_dict
from src.tracking import Tracker, check_store, tracking_from_config
from src.training import TrainSettings
from src.trial import EvaluationSpec, TrialOutcome, TrialSpec, run_trial

log = logging.getLogger("src.run")

OUTCOME_FILE = "outcome.json"
#: The settings of ``conf/config.yaml``: its groups and its own keys.
GROUPS = ("problem", "arch", "solver", "train", "eval", "tracking")
RUN_SETTINGS = (
    "ntraj",
    "seed",
    "threads",
    "n_jobs",
    "cache_dir",
    "models_dir",
    "records_dir",
    "progress",
)
#: What a sweep's summary counts.
STATUSES = ("finished", "skipped", "running", "failed")


def spec_from_config(cfg: DictConfig) -> TrialSpec:
    """The trial a config describes (its ``problem``, ``arch``, ``train``, ``solver`` and
    ``eval`` groups, ``ntraj`` and ``seed``), every setting checked by type and value."""
    params = config_dict(cfg)
    evaluation = dict(params["eval"])
    simulation = settings_from_dict(SimulationSettings, evaluation.pop("simulation", {}))
    return TrialSpec(
        problem=params["problem"],
        arch=params["arch"],
        ntraj=params["ntraj"],
        seed=params["seed"],
        train=settings_from_dict(TrainSettings, params["train"]),
        solver=solver_settings_from_dict(params["solver"]),
        evaluation=settings_from_dict(EvaluationSpec, {**evaluation, "simulation": simulation}),
    )


def check_config(cfg: DictConfig) -> TrialSpec:
    """The trial ``cfg`` describes, with everything else a job reads checked before any work:
    no unknown top-level key, the problem and the architecture buildable from their settings,
    the folders usable, the MLflow store readable. A refused setting is a
    :class:`~src.settings.SettingsError` naming it."""
    params = config_dict(cfg)
    check_known(params, (*GROUPS, *RUN_SETTINGS), "top-level")
    spec = spec_from_config(cfg)
    if check_scalar(params, "threads", int) < 1:
        raise SettingsError(f"threads: must be at least 1, got {params['threads']}")
    check_jobs(params)
    check_scalar(params, "progress", bool)
    check_folder("cache_dir", params["cache_dir"], writable=False)  # a read-only cache serves
    check_folder("models_dir", params["models_dir"])
    if params["records_dir"] is not None:
        check_folder("records_dir", params["records_dir"])
    check_buildable(spec.problem, spec.arch)
    check_store(tracking_from_config(cfg))
    return spec


def run_job(cfg: DictConfig, spec: TrialSpec) -> TrialOutcome:
    """Run ``spec`` on ``cfg.threads`` threads; any failure (a trial's, or the store's)
    becomes the outcome."""
    previous = torch.get_num_threads()
    torch.set_num_threads(int(cfg.threads))
    try:
        with threadpool_limits(limits=int(cfg.threads)):
            return run_trial(
                spec,
                Tracker(tracking_from_config(cfg)),
                to_absolute_path(cfg.cache_dir),
                to_absolute_path(cfg.models_dir),
                n_jobs=int(cfg.n_jobs),
                progress=bool(cfg.progress),
                records_dir=None if cfg.records_dir is None else to_absolute_path(cfg.records_dir),
            )
    except Exception as exc:
        log.exception("%s failed", spec.name)
        error = f"{type(exc).__name__}: {exc}"
        return TrialOutcome(spec.name, spec.key(), "failed", None, error=error)
    finally:
        torch.set_num_threads(previous)


@hydra.main(config_path="../conf", config_name="config", version_base="1.3")
def main(cfg: DictConfig) -> dict[str, Any]:
    hydra_cfg = HydraConfig.get()
    multirun = hydra_cfg.mode == RunMode.MULTIRUN
    try:
        spec = check_config(cfg)
    except (ValueError, TypeError) as exc:  # settings that describe no trial: nothing recorded
        if not multirun:
            exit_invalid(exc)
        log.error("invalid settings: %s", exc)
        name = " ".join(hydra_cfg.overrides.task)
        outcome = TrialOutcome(name, "", "failed", None, error=f"invalid settings: {exc}")
    else:
        outcome = run_job(cfg, spec)
    record = vars(outcome)
    output_dir = Path(hydra_cfg.runtime.output_dir)
    text = json.dumps(record, indent=2).encode()
    atomic_write(output_dir / OUTCOME_FILE, lambda f: f.write(text))
    log.info("%s: %s (run %s)%s", outcome.name, outcome.status, outcome.run_id, _headline(outcome))
    if not multirun:
        _print_where(cfg, outcome)
        if outcome.status == "failed":
            sys.exit(1)
    return record


def _print_where(cfg: DictConfig, outcome: TrialOutcome) -> None:
    """A single run's figures of merit, and how to look at its run in the MLflow UI."""
    headline = _headline(outcome).removeprefix(": ")
    print(f"{outcome.name}: {outcome.status}" + (f"\n  {headline}" if headline else ""))
    uri = tracking_from_config(cfg).uri
    if outcome.run_id:
        print(f"  MLflow run {outcome.run_id}: mlflow ui --backend-store-uri {uri}")


def _headline(outcome: TrialOutcome) -> str:
    """The paper's four figures of merit of a trial, for the log line."""
    m = outcome.metrics
    if not m or "u_relative_mean_l2" not in m:
        return f": {outcome.error}" if outcome.error else ""
    return (
        f": relative error {m['u_relative_mean_l2']:.3g}, max Re λ "
        f"{m['max_real_eigenvalue']:+.3g}, worst final norm {m['worst_final_norm']:.3g}, "
        f"mean extra cost {m['mean_percent_extra_cost']:.3g} %"
    )


class SweepCallback(CheckJobs):
    """A multirun's bookkeeping in the launching process. Before any job starts, every job's
    config is checked (:class:`~src.config.CheckJobs` with :func:`check_config`): one invalid
    job stops the sweep with status 2, nothing run or recorded. Then the MLflow store is
    created (parallel workers would otherwise race to create its tables). At the end what
    each job did is summarised from the jobs' ``outcome.json``."""

    def __init__(self) -> None:
        super().__init__(check="src.run.check_config")

    def on_multirun_start(self, config: DictConfig, **kwargs: Any) -> None:
        super().on_multirun_start(config, **kwargs)
        Tracker(tracking_from_config(config))

    def on_multirun_end(self, config: DictConfig, **kwargs: Any) -> None:
        sweep_dir = Path(config.hydra.sweep.dir)
        outcomes = []
        for path in sorted(sweep_dir.glob(f"*/{OUTCOME_FILE}")):
            outcomes.append(json.loads(path.read_text()))
        jobs = [p for p in sweep_dir.iterdir() if p.is_dir() and (p / ".hydra").exists()]
        missing = len(jobs) - len(outcomes)
        counts = {s: sum(o["status"] == s for o in outcomes) for s in STATUSES}
        summary = {"counts": counts, "missing_outcomes": missing, "outcomes": outcomes}
        atomic_write(
            sweep_dir / "summary.json", lambda f: f.write(json.dumps(summary, indent=2).encode())
        )
        print(
            f"sweep {sweep_dir}: {counts['finished']} finished, {counts['skipped']} skipped "
            f"(finished before), {counts['failed']} failed"
            + (f", {counts['running']} running elsewhere" if counts["running"] else "")
            + (f", {missing} without an outcome" if missing else "")
        )
        for o in outcomes:
            if o["status"] == "failed":
                print(f"  FAILED {o['name']}: {o['error']}")
        if counts["failed"] or missing:
            sys.exit(1)


if __name__ == "__main__":
    hydra_cli(main)
