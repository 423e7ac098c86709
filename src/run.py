"""``python -m src.run [-m] problem=… arch=… ntraj=… seed=…``: one trial per Hydra job.

Each job turns its config into a :class:`~src.trial.TrialSpec` once, runs it
(:func:`~src.trial.run_trial`: data from the cache, training, the closed-loop tests, an MLflow
run) and writes ``outcome.json`` in its output folder. A job whose trial raises is recorded as
a failed run and the sweep goes on; at the end of a multirun :class:`SweepCallback` prints what
finished, was skipped (done before) and failed, writes ``summary.json`` in the sweep folder and
exits non-zero if anything failed. A single run that fails exits with status 1.

A multirun is one MLflow run with a child run per trial (``mlflow.parentRunId``): the sweep's
id hashes its trials' keys, so launching the same sweep again (to resume it) reattaches its
trials to the same parent. While it runs, the launching process prints the trials done and an
ETA (:mod:`src.progress`).
"""

from __future__ import annotations

import atexit
import functools
import hashlib
import json
import logging
import os
import sys
from dataclasses import replace
from pathlib import Path
from typing import Any

from hydra.core.hydra_config import HydraConfig
from hydra.types import RunMode
from hydra.utils import to_absolute_path
from omegaconf import DictConfig

from src.cli import command, exit_invalid
from src.config import (
    CheckJobs,
    check_buildable,
    check_clean_tree,
    check_paths,
    config_dict,
)
from src.data.solver import check_method
from src.files import atomic_write, strict_json
from src.lifetime import ending_error
from src.problems import problem_from_config
from src.progress import SweepProgress, bars_to_log
from src.schema import RunConfig
from src.settings import top_level_settings
from src.tracking import (
    Tracker,
    TrackingSettings,
    check_store,
    flatten,
    tracking_from_config,
    ui_command,
    ui_link,
)
from src.tracking.tags import COMMAND_TAG, PARENT_TAG, SOURCE_ENV, SWEEP_TAG
from src.training import check_device
from src.trial import TrialOutcome, TrialRuntime, TrialSpec, run_trial
from src.trial.pipeline import finished_before
from src.trial.spec import spec_from_params

log = logging.getLogger("src.run")

OUTCOME_FILE = "outcome.json"
#: The sweep's id and parent run, written in the sweep folder for its jobs.
SWEEP_FILE = "sweep.json"
#: The entry point, as MLflow's ``mlflow.source.name`` of every run it makes.
SOURCE = "python -m src.run"
#: The folders of the ``paths`` group a trial uses, and whether it writes there (a read-only
#: cache serves a trial whose sets are all in it).
TRIAL_PATHS = {"cache_dir": False, "models_dir": True, "records_dir": True}
#: What a sweep's summary counts.
STATUSES = ("finished", "skipped", "running", "failed")


def spec_from_config(cfg: DictConfig) -> TrialSpec:
    """The trial a config describes (its ``problem``, ``arch``, ``train``, ``solver`` and
    ``eval`` groups, ``ntraj`` and ``seed``), every setting checked by type and value."""
    return spec_from_params(config_dict(cfg))


def check_config(cfg: DictConfig) -> TrialSpec:
    """The trial ``cfg`` describes, with everything else a job reads checked before any work:
    no unknown top-level key, the checkout clean where the config requires it (the protocol
    experiments), the problem and the architecture buildable from their settings, the folders
    usable, the MLflow store readable. A refused setting is a
    :class:`~src.settings.SettingsError` naming it."""
    params = config_dict(cfg)
    top_level_settings(RunConfig, params)
    spec = spec_from_params(params)
    check_device(spec.train.device)
    check_clean_tree(params)
    check_paths(params, TRIAL_PATHS)
    check_buildable(spec.problem, spec.arch)
    check_method(problem_from_config(spec.problem), spec.solver)
    check_store(tracking_from_config(cfg))
    return spec


def runtime_from_config(cfg: DictConfig) -> TrialRuntime:
    """The job's folders (absolute: Hydra runs a job in its own folder) and resources (its
    Hydra files are added by :func:`run_job`)."""
    paths = cfg.paths
    return TrialRuntime(
        cache_dir=Path(to_absolute_path(paths.cache_dir)),
        models_dir=Path(to_absolute_path(paths.models_dir)),
        records_dir=None
        if paths.records_dir is None
        else Path(to_absolute_path(paths.records_dir)),
        n_jobs=int(cfg.n_jobs),
        threads=int(cfg.threads),
        progress=bool(cfg.progress),
    )


def _job_files() -> tuple[Path, ...]:
    """The Hydra job's composed config, overrides and log, where Hydra wrote them (none
    outside a Hydra app)."""
    if not HydraConfig.initialized():
        return ()
    hydra_cfg = HydraConfig.get()
    output_dir = Path(hydra_cfg.runtime.output_dir)
    names = [f"{hydra_cfg.job.name}.log"]
    if hydra_cfg.output_subdir is not None:
        names += [f"{hydra_cfg.output_subdir}/{n}.yaml" for n in ("config", "overrides")]
    return tuple(output_dir / n for n in names if (output_dir / n).is_file())


def run_job(cfg: DictConfig, spec: TrialSpec) -> TrialOutcome:
    """Run ``spec`` (on ``cfg.threads`` threads: the runtime's); any failure (a trial's, or
    the store's) becomes the outcome."""
    runtime = replace(runtime_from_config(cfg), job_files=_job_files())
    if HydraConfig.get().mode == RunMode.MULTIRUN:  # the sweep's jobs share one terminal
        bars_to_log(spec.name)
    try:
        return run_trial(spec, Tracker(tracking_from_config(cfg)), runtime, _sweep_tags())
    except Exception as exc:
        log.exception("%s failed", spec.name)
        error = f"{type(exc).__name__}: {exc}"
        return TrialOutcome(spec.name, spec.key(), "failed", None, error=error)


def finished_before_job(cfg: DictConfig) -> dict[str, Any] | None:
    """A sweep job's outcome where its trial was finished (or recorded) before, else ``None``:
    the sweeper (``conf/hydra/sweeper/resuming.yaml``) launches only the jobs with ``None``.
    Run in the launching process on each job's config, after the jobs' check."""
    spec = spec_from_config(cfg)
    outcome = finished_before(spec, _tracker(tracking_from_config(cfg)), runtime_from_config(cfg))
    return None if outcome is None else vars(outcome)


@functools.cache
def _tracker(settings: TrackingSettings) -> Tracker:
    return Tracker(settings)


def _sweep_tags() -> dict[str, str]:
    """A multirun job's tags naming its sweep and parent run (from the sweep folder's
    :data:`SWEEP_FILE`); none for a single run."""
    hydra_cfg = HydraConfig.get()
    if hydra_cfg.mode != RunMode.MULTIRUN:
        return {}
    path = Path(to_absolute_path(hydra_cfg.sweep.dir)) / SWEEP_FILE
    if not path.exists():
        return {}
    sweep = json.loads(path.read_text())
    return {PARENT_TAG: sweep["parent_run_id"], SWEEP_TAG: sweep["sweep_id"]}


def sweep_name(specs: list[TrialSpec], overrides: list[str]) -> str:
    """A sweep's run name: its experiment (or problem) and the axes it sweeps, e.g.
    ``sweep paper_burgers: v_nn,qrnet × n8,16 × s0-9`` (the command's overrides where the jobs
    are not known before launch)."""
    if not specs:
        return "sweep " + " ".join(overrides)[:200]
    label = next((o.split("=", 1)[1] for o in overrides if o.startswith("experiment=")), None)
    problems = dict.fromkeys(s.problem["name"] for s in specs)
    archs = ",".join(dict.fromkeys(s.arch["name"] for s in specs))
    sizes = ",".join(str(n) for n in sorted({s.ntraj for s in specs}))
    seeds = sorted({s.seed for s in specs})
    span = f"{seeds[0]}-{seeds[-1]}" if seeds == list(range(seeds[0], seeds[-1] + 1)) else None
    seed_text = span if span and len(seeds) > 2 else ",".join(map(str, seeds))
    name = f"sweep {label or ','.join(problems)}: {archs} × n{sizes} × s{seed_text}"
    return name if len(name) <= 250 else name[:249] + "…"


def shared_params(specs: list[TrialSpec]) -> dict[str, Any]:
    """The params every trial of a sweep shares (the sweep run's params)."""
    flat = [flatten(spec.params()) for spec in specs]
    if not flat:
        return {}
    return {k: v for k, v in flat[0].items() if all(f.get(k) == v for f in flat[1:])}


def sweep_id(keys: list[str], overrides: list[str]) -> str:
    """A sweep's id: the hash of its trials' keys (the same trials, the same sweep, whatever
    the order or the spelling of the command), or of its overrides where the jobs are not
    known before launch (another sweeper than Hydra's basic one)."""
    content = sorted(keys) if keys else sorted(overrides)
    return hashlib.sha256(json.dumps(content).encode()).hexdigest()[:16]


@command("config")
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
    text = strict_json(record).encode()
    atomic_write(output_dir / OUTCOME_FILE, lambda f: f.write(text))
    if multirun:
        headline = _headline(outcome)
        log.info("%s: %s (run %s)%s", outcome.name, outcome.status, outcome.run_id, headline)
    else:
        _print_where(cfg, outcome)
        if outcome.status == "failed":
            sys.exit(1)
    return record


def _print_where(cfg: DictConfig, outcome: TrialOutcome) -> None:
    """A single run's figures of merit, and how to look at its run in the MLflow UI."""
    headline = _headline(outcome).removeprefix(": ")
    print(f"{outcome.name}: {outcome.status}" + (f"\n  {headline}" if headline else ""))
    if outcome.run_id:
        _print_ui(tracking_from_config(cfg), outcome.run_id)


def _print_ui(settings: TrackingSettings, run_id: str | None) -> None:
    """How to open run ``run_id`` (``None``: the runs table) in the MLflow UI."""
    experiment_id = Tracker(settings, create=False).experiment_id
    command = ui_command(settings)
    if command is not None:
        print(f"  see it: {command}")
    print(f"  then open {ui_link(settings, experiment_id, run_id)}")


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
    created (parallel workers would otherwise race to create its tables) and the sweep's
    parent run opened (:meth:`~src.tracking.Tracker.open_sweep`), its id and run written in
    the sweep folder for the jobs; progress is printed as jobs end. At the end what each job
    did is summarised from the jobs' ``outcome.json``, and the parent run closed with the
    counts (``FAILED`` if any job failed)."""

    def __init__(self) -> None:
        super().__init__(check="src.run.check_config")
        self.tracker: Tracker | None = None
        self.parent = None
        self.progress: SweepProgress | None = None

    def __getstate__(self) -> dict[str, Any]:
        # launchers send the callbacks to their workers, which need none of this state (a
        # store client and a thread do not pickle)
        return {
            "check": self.check,
            "checked": [],
            "tracker": None,
            "parent": None,
            "progress": None,
        }

    def on_multirun_start(self, config: DictConfig, **kwargs: Any) -> None:
        super().on_multirun_start(config, **kwargs)
        os.environ.setdefault(SOURCE_ENV, SOURCE)  # the workers' runs name this entry point
        self.tracker = Tracker(tracking_from_config(config))
        overrides = list(config.hydra.overrides.task)
        identity = sweep_id([spec.key() for spec in self.checked], overrides)
        command = " ".join([SOURCE, "-m", *overrides])
        jobs = len(self.checked)
        self.parent = self.tracker.open_sweep(
            identity,
            sweep_name(self.checked, overrides),
            {COMMAND_TAG: command, "jobs": jobs or "?"},
        )
        self.parent.log_params(shared_params(self.checked))
        atexit.register(self._abandon_parent)  # a launch that raises or is stopped
        sweep_dir = Path(config.hydra.sweep.dir)
        sweep_dir.mkdir(parents=True, exist_ok=True)
        sweep = {"sweep_id": identity, "parent_run_id": self.parent.run_id, "command": command}
        text = strict_json(sweep).encode()
        atomic_write(sweep_dir / SWEEP_FILE, lambda f: f.write(text))
        print(f"sweep {identity} (MLflow run {self.parent.run_id}): {jobs or '?'} trials")
        if jobs:
            self.progress = SweepProgress(sweep_dir, jobs, OUTCOME_FILE).start()

    def on_multirun_end(self, config: DictConfig, **kwargs: Any) -> None:
        if self.progress is not None:
            self.progress.stop()
        sweep_dir = Path(config.hydra.sweep.dir)
        outcomes = []
        for path in sorted(sweep_dir.glob(f"*/{OUTCOME_FILE}")):
            outcomes.append(json.loads(path.read_text()))
        # the launched jobs' folders, and those of the jobs done before (the sweeper's)
        jobs = [
            p
            for p in sweep_dir.iterdir()
            if p.is_dir() and ((p / ".hydra").exists() or (p / OUTCOME_FILE).exists())
        ]
        missing = len(jobs) - len(outcomes)
        counts = {s: sum(o["status"] == s for o in outcomes) for s in STATUSES}
        summary = {"counts": counts, "missing_outcomes": missing, "outcomes": outcomes}
        atomic_write(sweep_dir / "summary.json", lambda f: f.write(strict_json(summary).encode()))
        print(
            f"sweep {sweep_dir}: {counts['finished']} finished, {counts['skipped']} skipped "
            f"(finished before), {counts['failed']} failed"
            + (f", {counts['running']} running elsewhere" if counts["running"] else "")
            + (f", {missing} without an outcome" if missing else "")
        )
        for o in outcomes:
            if o["status"] == "failed":
                print(f"  FAILED {o['name']}: {o['error']}")
        failed = bool(counts["failed"] or missing)
        if self.tracker is not None and self.parent is not None:
            totals = {f"trials_{status}": count for status, count in counts.items()}
            totals |= {"trials_done": counts["finished"] + counts["skipped"], "jobs": len(jobs)}
            self.parent.log_metrics(totals)
            self.parent.log_json(summary, "summary.json")
            self.tracker.close(self.parent, failed)
            _print_ui(self.tracker.settings, None)  # the table: the sweep's trials under it
            self.parent = None
        if failed:
            sys.exit(1)

    def _abandon_parent(self) -> None:
        """At exit, a parent run still open ends ``KILLED`` (SIGTERM, Ctrl-C) or ``FAILED``
        (the launcher raised: an unusable launcher setting, a full disk), with the error."""
        if self.tracker is not None and self.parent is not None:
            self.tracker.abandon(self.parent, ending_error())
            self.parent = None


if __name__ == "__main__":
    main()
