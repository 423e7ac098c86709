"""One trial run: data → train → evaluate → MLflow run (protocol §2–4).

The seed draws both the training set's initial conditions and the network's weights ("ten
trials each with different random initial conditions (and weight initialisations)", protocol
§2). A rerun of the same spec finds the finished run (or the trial's record) and skips it.
"""

from __future__ import annotations

import functools
import json
import logging
import tempfile
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from src.control import solve_lqr
from src.data.cache import fetch
from src.data.dataset import Dataset, DatasetSpec, MonteCarloSet, digest_arrays
from src.evaluation import EvaluationReport, EvaluationSets, evaluate
from src.evaluation.pictures import loss_figure
from src.files import file_sha256
from src.models import Controller
from src.problems import problem_from_config
from src.provenance import code_version, environment
from src.runtime import limited_threads
from src.tracking import TrackedRun, Tracker, run_metrics
from src.tracking.controller_model import log_controller
from src.tracking.records import find_record, make_record, write_record
from src.tracking.tags import KIND_TAG, PROCESS_TAG
from src.trial.model_store import (
    adaptive_trained_model,
    model_path,
    trained_model,
    verify_kept_model,
)
from src.trial.spec import TrialSpec

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class TrialRuntime:
    """Where a trial reads and writes and how it runs; nothing of it changes a result, so none
    of it is in a key.

    ``cache_dir``: the dataset cache; ``models_dir``: trained models by model key;
    ``records_dir``: trial records (a trial recorded there counts as finished, and a finished
    one writes its record there); ``n_jobs``: BVP workers when a set must be solved first;
    ``threads``: torch and BLAS threads of the whole trial; ``progress``: progress bars;
    ``job_files``: files of the job that runs the trial (its composed config, overrides and
    log), logged under ``job/`` in its run when the trial ends, finished or failed.
    """

    cache_dir: Path
    models_dir: Path
    records_dir: Path | None = None
    n_jobs: int = 1
    threads: int = 1
    progress: bool = True
    job_files: tuple[Path, ...] = ()

    def __post_init__(self) -> None:
        for name in ("cache_dir", "models_dir", "records_dir"):
            value = getattr(self, name)
            object.__setattr__(self, name, None if value is None else Path(value))


@dataclass
class TrialOutcome:
    """``status``: ``finished`` (run now), ``skipped`` (a finished run of the key exists),
    ``running`` (a live process elsewhere runs it) or ``failed`` (recorded as a failed run,
    or finished before but its kept model file damaged beyond repair; ``error`` says why)."""

    name: str
    key: str
    status: str
    run_id: str | None
    metrics: dict[str, float] = field(default_factory=dict)
    error: str | None = None


def run_trial(
    spec: TrialSpec,
    tracker: Tracker,
    runtime: TrialRuntime,
    tags: dict[str, str] | None = None,
) -> TrialOutcome:
    """Run ``spec`` unless a finished run of its key exists, as a run in ``tracker``, with the
    folders and resources of ``runtime``.

    With ``runtime.records_dir``, a trial with a record there (:mod:`src.tracking.records`)
    counts as finished too, and a trial that finishes writes its record there. ``tags``: more
    tags of a new run (a sweep's parent run and id).

    A trial that raises is recorded as a failed run (the error as its tag and ``error.txt``)
    and returned as a ``failed`` outcome; an interrupt propagates (the run is marked killed).
    The trial runs under the store's lock of its key (:meth:`Tracker.trial_lock`), so two
    processes never run it at once: the second waits and finds the finished run; a run of
    the key still ``running`` in a live process elsewhere makes this one a ``running``
    outcome, nothing done.
    """
    with tracker.trial_lock(spec.key()), limited_threads(runtime.threads):
        return _run_unless_done(spec, tracker, runtime, tags or {})


def finished_before(
    spec: TrialSpec, tracker: Tracker, runtime: TrialRuntime
) -> TrialOutcome | None:
    """The ``skipped`` outcome of a trial recorded in ``runtime.records_dir`` or finished in
    ``tracker`` before (``failed`` where its kept model file is damaged beyond repair), or
    ``None``: the trial is still to be run.

    A recorded trial's run left ``RUNNING`` by a process that died after writing the record
    is marked finished (:meth:`Tracker.finish_recorded`); a damaged model file is restored
    from its run's copy. Called by the trial's job, and before launch by the sweeper.
    """
    key, records_dir = spec.key(), runtime.records_dir
    record = None if records_dir is None else find_record(records_dir, spec.name, key)
    if record is not None:
        log.info("%s: recorded before (%s), skipped", spec.name, records_dir)
        tracker.finish_recorded(record["run_id"])
        damage = _damaged_model(spec, tracker, runtime, record["run_id"], record["model"])
        status = "failed" if damage else "skipped"
        return TrialOutcome(spec.name, key, status, record["run_id"], record["metrics"], damage)
    done = tracker.finished_run(key)
    if done is not None:
        log.info("%s: finished before (run %s), skipped", spec.name, done.info.run_id)
        damage = _damaged_model(spec, tracker, runtime, done.info.run_id)
        status = "failed" if damage else "skipped"
        return TrialOutcome(spec.name, key, status, done.info.run_id, run_metrics(done), damage)
    return None


def _run_unless_done(
    spec: TrialSpec, tracker: Tracker, runtime: TrialRuntime, extra_tags: dict[str, str]
) -> TrialOutcome:
    key, records_dir = spec.key(), runtime.records_dir
    done = finished_before(spec, tracker, runtime)
    if done is not None:
        return done
    live = tracker.running_run(key)
    if live is not None:
        where = live.data.tags.get(PROCESS_TAG, "?")
        log.warning("%s: running in another process (%s), left to it", spec.name, where)
        return TrialOutcome(
            spec.name, key, "running", live.info.run_id, error=f"running in process {where}"
        )
    tags = {
        KIND_TAG: "trial",
        "arch": spec.arch["name"],
        "problem": spec.problem["name"],
        "model_key": spec.model_key(),
        **extra_tags,
    }
    run = None
    try:
        with tracker.start(key, spec.name, tags) as run:
            try:
                result = _execute(spec, run, runtime)
                if records_dir is not None:
                    write_record(records_dir, make_record(result, run.run_id, code_version()))
            finally:
                _log_job_files(run, runtime.job_files)
    except Exception as exc:
        log.exception("%s failed", spec.name)
        run_id = None if run is None else run.run_id
        return TrialOutcome(spec.name, key, "failed", run_id, error=f"{type(exc).__name__}: {exc}")
    return TrialOutcome(spec.name, key, "finished", run.run_id, result["metrics"])


def _log_job_files(run: TrackedRun, files: tuple[Path, ...]) -> None:
    """The job's files as ``job/`` artifacts of ``run``; a file that cannot be logged is a
    warning, never the trial's error."""
    for path in files:
        try:
            run.log_artifact(path, "job")
        except Exception as exc:  # a store's error here must not replace the trial's own
            log.warning("%s not logged to run %s: %s", path, run.run_id, exc)


def _damaged_model(
    spec: TrialSpec,
    tracker: Tracker,
    runtime: TrialRuntime,
    run_id: str | None,
    model: Mapping[str, Any] | None = None,
) -> str | None:
    """Why the finished trial's kept model file is damaged, or ``None`` (intact, absent, or
    restored from its run's copy): checked against the sha256 its record or its run's
    ``result.json`` names."""
    path = model_path(spec, runtime.models_dir)
    if not path.exists() or run_id is None:
        return None
    if model is None:
        with tempfile.TemporaryDirectory() as work:
            result = tracker.download(run_id, "result.json", Path(work))
            model = json.loads(result.read_text()).get("model") if result else None
    if not model or "sha256" not in model:
        return None  # nothing to check it against

    def restore(folder: Path) -> Path | None:
        return tracker.download(run_id, f"model/{path.name}", folder)

    return verify_kept_model(path, model["sha256"], restore)


@functools.lru_cache(maxsize=3)
def _fetch(
    cache_dir: Path, spec: DatasetSpec, ntraj: int, n_jobs: int, progress: bool
) -> tuple[Dataset, Path]:
    """:func:`src.data.cache.fetch`, remembering the last three sets read: a process running
    one trial after another (a sweep's reused worker) reads and verifies the test and Monte
    Carlo sets once, and a training set once for all the architectures trained on it. Cache
    entries never change."""
    return fetch(cache_dir, spec, ntraj, n_jobs, progress)


def _execute(spec: TrialSpec, run: TrackedRun, runtime: TrialRuntime) -> dict[str, Any]:
    """Data, training, the closed-loop tests and what ``run`` logs of them; the trial's
    result (``result.json``: params, metrics, training summary, eigenvalues, Monte Carlo)."""
    run.log_params(spec.params())
    problem = problem_from_config(spec.problem)
    lqr = solve_lqr(problem)
    ev = spec.evaluation

    requests = {
        "training": (DatasetSpec(problem, "train", spec.seed, spec.solver), spec.ntraj),
        "test": (DatasetSpec(problem, "test", ev.test_seed, spec.solver), ev.test_ntraj),
        "monte_carlo": (
            DatasetSpec.monte_carlo(problem, ev.mc_seed, spec.solver, ev.mc_radius),
            ev.mc_count,
        ),
    }
    if spec.sampling is not None:  # made by the sampler's rounds, below
        del requests["training"]
    start = time.perf_counter()
    sets = {
        context: _fetch(runtime.cache_dir.resolve(), data, ntraj, runtime.n_jobs, runtime.progress)
        for context, (data, ntraj) in requests.items()
    }
    seconds_data = time.perf_counter() - start
    if spec.sampling is None:
        train_set = sets["training"][0]
        model, training, model_path, reused = trained_model(
            spec, problem, lqr, train_set, runtime.models_dir, runtime.progress
        )
    else:
        train_set, model, training, model_path, reused = adaptive_trained_model(
            spec, problem, lqr, runtime.cache_dir.resolve(), runtime.models_dir,
            runtime.n_jobs, runtime.progress,
        )  # fmt: skip
        sets["training"] = (train_set, model_path)
    for context, (dataset, path) in sets.items():
        _log_dataset(run, context, dataset, path)
    test_set = sets["test"][0]
    mc_set = MonteCarloSet.from_dataset(sets["monte_carlo"][0])
    run.log_tags({"model_reused": reused})
    eval_sets = EvaluationSets(test_set, mc_set)
    tests = ev.closed_loop_tests()
    report = evaluate(problem, model, eval_sets, ev.simulation, tests, progress=runtime.progress)
    history = training.pop("loss_history")
    run.log_metric_history("train_loss", history)
    run.log_artifact(model_path, "model")
    trained_history = history if training.get("iterations") else []  # LQR is not trained
    seconds_pictures, seconds_controller = _log_pictures_and_controller(
        run, spec, model, report, trained_history
    )
    metrics = {
        **{f"train_{k}": float(v) for k, v in training.items() if _is_number(v)},
        **report.metrics(),
        "seconds_data": seconds_data,
        "seconds_pictures": seconds_pictures,
        "seconds_controller_export": seconds_controller,
    }
    run.log_metrics(metrics)
    result = {
        "name": spec.name,
        "key": spec.key(),
        "params": spec.params(),
        "environment": environment(),
        "model": {
            "key": spec.model_key(),
            "file": model_path.name,
            "sha256": file_sha256(model_path),
            "reused": reused,
        },
        "data": {context: digest_arrays(data.arrays()) for context, (data, _) in sets.items()},
        "metrics": metrics,
        "training": training,
        **report.record(),
    }
    run.log_json(result, "result.json")
    return result


def _log_dataset(run: TrackedRun, context: str, dataset: Dataset, path: Path) -> None:
    """One of the trial's sets as an MLflow dataset input, named by its split, seed and size
    (:attr:`Dataset.name`) and identified by its key's digest and size (:attr:`Dataset.digest`)."""
    key = dataset.metadata["key"]
    profile = {"trajectories": dataset.n_trajectories, "points": dataset.n_points}
    if "radius" in key:
        profile = {"initial_conditions": dataset.n_trajectories, "radius": key["radius"]}
    run.log_dataset(dataset.name, dataset.digest, context, str(path), profile)


def _log_pictures_and_controller(
    run: TrackedRun, spec: TrialSpec, model: Controller, report: EvaluationReport, history: list
) -> tuple[float, float]:
    """The trial's pictures (``figures/``: the tests' and the training loss) and its
    controller as the run's MLflow logged model (:mod:`src.tracking.controller_model`); the
    seconds each took."""
    start = time.perf_counter()
    figures = report.pictures(spec.name)
    if len(history):
        figures["training_loss.png"] = loss_figure(history, spec.name)
    for name, figure in figures.items():
        run.log_figure(figure, f"figures/{name}")
    pictures = time.perf_counter() - start
    params = {"arch": spec.arch["name"], "problem": spec.problem["name"]}
    params |= {"ntraj": str(spec.ntraj), "seed": str(spec.seed), "model_key": spec.model_key()}
    registered = f"{spec.problem['name']}-{spec.arch['name']}-n{spec.ntraj}-s{spec.seed}"
    if spec.sampling is not None:
        registered += f"-{spec.sampling.name}"
    log_controller(run, model, report.bench.sets.test.x[:3], params, registered)
    return pictures, time.perf_counter() - start - pictures


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float | np.floating | np.integer) and not isinstance(value, str)
