"""The MLflow store: experiments, runs, params, metrics and artifacts of trials.

Everything goes through an explicit :class:`mlflow.MlflowClient` (no global active run), so
sweep workers in several processes write to one store independently. A run is tagged with
its trial key; :meth:`Tracker.finished_run` finds a finished run of a key again, which is how
a rerun of a sweep skips the trials already done. A trial that raises is recorded ``FAILED``
with the error, never dropped.
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import sys
import time
import traceback
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import Any
from urllib.parse import urlparse

from mlflow import MlflowClient
from mlflow.entities import Dataset, DatasetInput, InputTag, Metric, Param, Run, RunStatus, RunTag
from mlflow.exceptions import MlflowException
from mlflow.utils.mlflow_tags import (
    MLFLOW_DATASET_CONTEXT,
)

from src.files import exclusive_lock, json_default, strict_json
from src.settings import setting_error
from src.tracking.location import TrackingSettings, check_store
from src.tracking.tags import (
    ERROR_TAG,
    KIND_TAG,
    PROCESS_TAG,
    SWEEP_TAG,
    TRIAL_KEY_TAG,
    experiment_tags,
    on_this_host,
    process_gone,
    run_tags,
)

log = logging.getLogger(__name__)

_PARAM_VALUE_LIMIT = 6000  # MLflow's limit on a param's string value


def flatten(mapping: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested mappings to one level with dotted keys (``{"arch": {"name": …}}`` →
    ``{"arch.name": …}``)."""
    flat: dict[str, Any] = {}
    for key, value in mapping.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            flat.update(flatten(value, f"{name}."))
        else:
            flat[name] = value
    return flat


class TrackedRun:
    """An open MLflow run: batched params and metrics, files and JSON as artifacts.

    ``lock(name)``: the store's lock of that name (:meth:`Tracker._lock`), which serialises
    what MLflow's stores do not make safe between processes. ``model_id``: the run's
    logged model (:func:`src.tracking.controller_model.log_controller`), to which the
    metrics logged after it are linked."""

    def __init__(
        self,
        client: MlflowClient,
        run: Run,
        lock: Callable[[str], contextlib.AbstractContextManager[None]] | None = None,
    ) -> None:
        self.client, self.run_id = client, run.info.run_id
        self.experiment_id = run.info.experiment_id
        self.model_id: str | None = None
        self.lock = lock or (lambda name: contextlib.nullcontext())

    def log_params(self, params: Mapping[str, Any]) -> None:
        entries = [
            Param(key, str(value)[:_PARAM_VALUE_LIMIT]) for key, value in flatten(params).items()
        ]
        for start in range(0, len(entries), 100):  # MLflow's batch limit for params
            self.client.log_batch(self.run_id, params=entries[start : start + 100])

    def log_metrics(self, metrics: Mapping[str, float], step: int = 0) -> None:
        """Scalar metrics, linked to the run's logged model if it has one; NaN (a test that
        does not apply) is stored as NaN."""
        now = int(time.time() * 1000)
        self._log_metric_entries(
            [
                Metric(key, float(value), now, step, model_id=self.model_id)
                for key, value in metrics.items()
            ]
        )

    def log_metric_history(self, key: str, values: Any) -> None:
        """A metric's series, step ``1, 2, …`` (e.g. the loss per L-BFGS iteration)."""
        now = int(time.time() * 1000)
        self._log_metric_entries(
            [Metric(key, float(v), now, step) for step, v in enumerate(values, start=1)]
        )

    def _log_metric_entries(self, entries: list[Metric]) -> None:
        for start in range(0, len(entries), 1000):  # MLflow's batch limit for metrics
            self.client.log_batch(self.run_id, metrics=entries[start : start + 1000])

    def log_tags(self, tags: Mapping[str, Any]) -> None:
        """Tags, values as strings."""
        self.client.log_batch(
            self.run_id, tags=[RunTag(key, str(value)) for key, value in tags.items()]
        )

    def log_artifact(self, path: str | Path, artifact_path: str | None = None) -> None:
        self.client.log_artifact(self.run_id, str(path), artifact_path)

    def log_artifacts(self, directory: str | Path, artifact_path: str | None = None) -> None:
        """The files of ``directory`` under ``artifact_path``."""
        self.client.log_artifacts(self.run_id, str(directory), artifact_path)

    def log_dataset(
        self,
        name: str,
        digest: str,
        context: str,
        source: str,
        profile: Mapping[str, Any] | None = None,
    ) -> None:
        """A data set the run used, as an MLflow dataset input (the runs table's Dataset
        column): ``context`` ``training``, ``test``, …; ``digest`` what identifies its
        content (at most 36 characters, MLflow's limit)."""
        dataset = Dataset(
            name=name,
            digest=digest[:36],
            source_type="local",
            source=json.dumps({"uri": source}),
            profile=json.dumps(dict(profile or {}), default=json_default),
        )
        inputs = [DatasetInput(dataset, [InputTag(MLFLOW_DATASET_CONTEXT, context)])]
        # MLflow's SQL store inserts a data set it has not seen without a lock: two trials
        # logging the same set at once collide on its unique key. Serialised here on one
        # machine; elsewhere the loser retries once, when the set is in the store
        with self.lock("datasets"):
            try:
                self.client.log_inputs(self.run_id, datasets=inputs)
            except MlflowException:
                self.client.log_inputs(self.run_id, datasets=inputs)

    def log_figure(self, figure: Any, name: str) -> None:
        """A matplotlib figure as the PNG artifact ``name``."""
        self.client.log_figure(self.run_id, figure, name)

    def log_json(self, data: Any, name: str) -> None:
        """``data`` as the JSON artifact ``name`` (strict: NaN written as ``null``)."""
        self.client.log_text(self.run_id, strict_json(data), name)


def metric_value(value: float) -> float:
    """A metric as logged: MLflow's SQL stores keep ``±inf`` as ``±1.797e308`` (the largest
    double), which no figure of merit reaches, so that reads back as ``±inf``."""
    return math.copysign(math.inf, value) if abs(value) >= sys.float_info.max else value


def run_metrics(run: Run) -> dict[str, float]:
    """The metrics of ``run``, infinities restored (:func:`metric_value`)."""
    return {k: metric_value(v) for k, v in run.data.metrics.items()}


class Tracker:
    """Runs of one experiment in one store.

    ``create``: make the store and the experiment if missing (the trial runner); without it
    (readers such as the analysis) a missing store or experiment is an error and nothing is
    written. An SQLite store that exists but is empty or unreadable is refused either way, so
    that a damaged file is never silently replaced by an empty store. Processes serialise on
    the store's lock files (``tracking.lock_dir``, by default ``<db>.locks/`` beside an SQLite
    store): creating the store (MLflow's schema migration is not safe to run twice at once)
    and each trial (:meth:`trial_lock`). Locks in a folder every node shares make the
    trial's lock cluster-wide: its holder is the only live process of its key anywhere.
    """

    def __init__(self, settings: TrackingSettings, create: bool = True) -> None:
        self.settings = settings
        self.create = create
        check_store(settings, create)
        with self._lock("store"):  # the client makes a missing store's tables
            self.client = MlflowClient(tracking_uri=settings.uri)
            self.experiment_id = self._experiment_id()
        if create:
            experiment = self.client.get_experiment(self.experiment_id)
            for tag, value in experiment_tags(experiment.tags).items():
                self.client.set_experiment_tag(self.experiment_id, tag, value)
            # MLflow makes a local artifact root only with the first artifact; a sweep whose
            # trials are all recorded before logs none, and its output folder must exist
            root = urlparse(experiment.artifact_location)
            if root.scheme == "file":
                Path(root.path).mkdir(parents=True, exist_ok=True)

    @property
    def lock_dir(self) -> Path | None:
        """Where this store's lock files live: ``tracking.lock_dir``, else beside an SQLite
        file; ``None`` for a reader of a store without either."""
        if self.settings.lock_dir is not None:
            return Path(self.settings.lock_dir)
        path = self.settings.sqlite_path
        return None if path is None else path.with_name(path.name + ".locks")

    @contextmanager
    def _lock(self, name: str) -> Iterator[None]:
        """Hold the lock file ``name`` of this store (a no-op for stores without one)."""
        if self.lock_dir is None or not self.create:
            yield
            return
        self.lock_dir.mkdir(parents=True, exist_ok=True)
        with exclusive_lock(self.lock_dir / f"{name}.lock", f"holding the store's {name} lock"):
            yield

    def trial_lock(self, key: str) -> contextlib.AbstractContextManager[None]:
        """Exclusive to one process while it runs trial ``key`` (on this machine; on every
        node sharing ``tracking.lock_dir``): a second waits, then finds the first's finished
        run."""
        return self._lock(f"trial-{self.experiment_id}-{key}")

    def _experiment_id(self) -> str:
        name = self.settings.experiment
        experiment = self.client.get_experiment_by_name(name)
        if experiment is not None:
            return experiment.experiment_id
        if not self.create:
            names = [e.name for e in self.client.search_experiments()]
            raise setting_error(
                "tracking.experiment",
                f"no experiment {name!r} in {self.settings.uri} "
                f"(experiments: {', '.join(names) or 'none'})",
            )
        try:
            return self.client.create_experiment(
                name, artifact_location=self.settings.artifact_location
            )
        except MlflowException:
            # another process created it in between (a store without lock files)
            experiment = self.client.get_experiment_by_name(name)
            if experiment is None:
                raise
            return experiment.experiment_id

    def runs(self, key: str | None = None, status: str | None = None) -> list[Run]:
        """Trial runs of the experiment (of trial ``key`` and/or with ``status``), newest
        first; sweep and analysis runs, which have no trial key, are not among them."""
        filters = []
        if key is not None:
            filters.append(f"tags.`{TRIAL_KEY_TAG}` = '{key}'")
        if status is not None:
            filters.append(f"attributes.status = '{status}'")
        runs = self.client.search_runs(
            [self.experiment_id],
            filter_string=" and ".join(filters),
            order_by=["attributes.start_time DESC"],
            max_results=50_000,
        )
        return [run for run in runs if TRIAL_KEY_TAG in run.data.tags]

    def runs_of_kind(self, kind: str) -> list[Run]:
        """The experiment's runs of :data:`KIND_TAG` ``kind`` (``sweep``, ``analysis``),
        newest first."""
        return list(
            self.client.search_runs(
                [self.experiment_id],
                filter_string=f"tags.`{KIND_TAG}` = '{kind}'",
                order_by=["attributes.start_time DESC"],
                max_results=50_000,
            )
        )

    def finished_run(self, key: str) -> Run | None:
        """The newest finished run of trial ``key``, if any."""
        runs = self.runs(key, RunStatus.to_string(RunStatus.FINISHED))
        return runs[0] if runs else None

    def running_run(self, key: str) -> Run | None:
        """A run of trial ``key`` still running in a live process, if any; runs marked
        ``RUNNING`` whose process has ended are marked ``KILLED`` (so the store tells the
        truth). Called under :meth:`trial_lock`: with ``tracking.lock_dir`` shared by every
        node, a run of another host is known dead (its process would hold the lock); otherwise
        only this host's processes can be told dead."""
        live = None
        shared = self.settings.lock_dir is not None
        for run in self.runs(key, RunStatus.to_string(RunStatus.RUNNING)):
            process = run.data.tags.get(PROCESS_TAG, "")
            if process_gone(process) or (shared and not on_this_host(process)):
                self.client.set_terminated(run.info.run_id, RunStatus.to_string(RunStatus.KILLED))
            else:
                live = live or run
        return live

    @contextmanager
    def start(
        self, key: str | None, run_name: str, tags: Mapping[str, Any] | None = None
    ) -> Iterator[TrackedRun]:
        """A new run (of trial ``key``, if given): ``FINISHED`` when the block ends, ``FAILED``
        with the error (tag and ``error.txt``) when it raises; the exception propagates. The
        run carries :func:`standard_tags` and this process (:data:`PROCESS_TAG`)."""
        all_tags = run_tags({TRIAL_KEY_TAG: key} if key is not None else {}, tags or {})
        run = self.client.create_run(self.experiment_id, tags=all_tags, run_name=run_name)
        tracked = TrackedRun(self.client, run, self._lock)
        try:
            yield tracked
        except BaseException as exc:
            message = f"{type(exc).__name__}: {exc}"
            try:
                self.client.set_tag(run.info.run_id, ERROR_TAG, message[:5000])
                self.client.log_text(run.info.run_id, traceback.format_exc(), "error.txt")
            finally:
                status = (
                    RunStatus.KILLED if isinstance(exc, KeyboardInterrupt) else RunStatus.FAILED
                )
                self.client.set_terminated(run.info.run_id, RunStatus.to_string(status))
            raise
        self.client.set_terminated(run.info.run_id, RunStatus.to_string(RunStatus.FINISHED))

    def finish_recorded(self, run_id: str | None) -> None:
        """Mark ``FINISHED`` the run of a trial whose record (its last step) was written by a
        process that died before it could mark the run; a live one is left alone."""
        if run_id is None:
            return
        try:
            run = self.client.get_run(run_id)
        except MlflowException:  # a record made beside another store
            return
        running = run.info.status == RunStatus.to_string(RunStatus.RUNNING)
        if running and process_gone(run.data.tags.get(PROCESS_TAG, "")):
            self.client.set_terminated(run_id, RunStatus.to_string(RunStatus.FINISHED))

    def download(self, run_id: str, artifact: str, folder: Path) -> Path | None:
        """The artifact ``artifact`` of run ``run_id`` copied into ``folder``; ``None`` where
        the store has no such run or artifact."""
        try:
            return Path(self.client.download_artifacts(run_id, artifact, str(folder)))
        except (MlflowException, OSError) as exc:
            log.info("no artifact %s of run %s here: %s", artifact, run_id, exc)
            return None

    def attach(self, run_id: str) -> TrackedRun | None:
        """An existing run (finished or not), to log more to it: an analysis of the run's
        model logs its figures there. ``None`` where this store has no such run (a trial
        record written beside another store)."""
        try:
            run = self.client.get_run(run_id)
        except MlflowException as exc:
            if exc.error_code == "RESOURCE_DOES_NOT_EXIST":
                return None
            raise
        return TrackedRun(self.client, run, self._lock)

    def open_sweep(self, sweep_id: str, run_name: str, tags: Mapping[str, Any]) -> TrackedRun:
        """The parent run of sweep ``sweep_id``, marked running: the one a previous launch
        of the same sweep made (a resumed sweep reattaches to it), else a new one. Close it
        with :meth:`close`."""
        with self._lock(f"sweep-{self.experiment_id}-{sweep_id}"):
            found = self.client.search_runs(
                [self.experiment_id],
                filter_string=f"tags.`{SWEEP_TAG}` = '{sweep_id}' and tags.`{KIND_TAG}` = 'sweep'",
                order_by=["attributes.start_time ASC"],
                max_results=1,
            )
            all_tags = run_tags({KIND_TAG: "sweep", SWEEP_TAG: sweep_id}, tags)
            if found:
                run = found[0]
                self.client.update_run(run.info.run_id, RunStatus.to_string(RunStatus.RUNNING))
                tracked = TrackedRun(self.client, run, self._lock)
                tracked.log_tags(all_tags)
                return tracked
            run = self.client.create_run(self.experiment_id, tags=all_tags, run_name=run_name)
            return TrackedRun(self.client, run, self._lock)

    def close(self, run: TrackedRun, failed: bool) -> None:
        """End ``run``: ``FAILED`` or ``FINISHED``."""
        status = RunStatus.FAILED if failed else RunStatus.FINISHED
        self.client.set_terminated(run.run_id, RunStatus.to_string(status))

    def abandon(self, run: TrackedRun, error: BaseException | None) -> None:
        """End ``run`` that its process could not finish: ``KILLED`` after an interrupt or
        SIGTERM, else ``FAILED``, with the error as its tag."""
        killed = isinstance(error, KeyboardInterrupt)
        message = f"{type(error).__name__}: {error}" if error is not None else "the process ended"
        self.client.set_tag(run.run_id, ERROR_TAG, message[:5000])
        status = RunStatus.KILLED if killed else RunStatus.FAILED
        self.client.set_terminated(run.run_id, RunStatus.to_string(status))
