"""The MLflow store: experiments, runs, params, metrics and artifacts of trials.

Everything goes through an explicit :class:`mlflow.MlflowClient` (no global active run), so
sweep workers in several processes write to one store independently. A run is tagged with
its trial key; :meth:`Tracker.finished_run` finds a finished run of a key again, which is how
a rerun of a sweep skips the trials already done. A trial that raises is recorded ``FAILED``
with the error, never dropped.
"""

from __future__ import annotations

import json
import os
import time
import traceback
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

os.environ.setdefault("MLFLOW_DISABLE_TELEMETRY", "true")

from mlflow import MlflowClient
from mlflow.entities import Metric, Param, Run, RunStatus, RunTag
from mlflow.exceptions import MlflowException

from src.settings import settings_from_dict

#: The tag holding a run's trial key.
TRIAL_KEY_TAG = "qrlab.trial_key"
#: The tag holding the error of a failed run.
ERROR_TAG = "qrlab.error"
_PARAM_VALUE_LIMIT = 6000  # MLflow's limit on a param's string value


def tracking_from_config(cfg: Any) -> TrackingSettings:
    """The Hydra ``tracking`` group of ``cfg``, relative paths taken from where the command
    was run."""
    from hydra.utils import to_absolute_path
    from omegaconf import OmegaConf

    params = OmegaConf.to_container(cfg.tracking, resolve=True)
    return TrackingSettings.from_dict(params, to_absolute_path("."))


@dataclass(frozen=True)
class TrackingSettings:
    """Where runs go: ``uri`` (e.g. ``sqlite:///mlflow.db``), the experiment name, and the
    artifact root of a new experiment (``None``: MLflow's default)."""

    uri: str
    experiment: str = "qrlab"
    artifact_location: str | None = None

    @classmethod
    def from_dict(cls, params: Mapping[str, Any], base_dir: str | Path) -> TrackingSettings:
        """From a config mapping (the Hydra ``tracking`` group), a relative SQLite file and
        artifact folder taken relative to ``base_dir`` (where the command was run)."""
        settings = settings_from_dict(cls, params, "tracking")
        uri, artifacts = settings.uri, settings.artifact_location
        prefix = "sqlite:///"
        if uri.startswith(prefix) and not uri[len(prefix) :].startswith("/"):
            uri = prefix + str(Path(base_dir, uri[len(prefix) :]).resolve())
        if artifacts and "://" not in artifacts:
            artifacts = Path(base_dir, artifacts).resolve().as_uri()
        return cls(uri, settings.experiment, artifacts)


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
    """An open MLflow run: batched params and metrics, files and JSON as artifacts."""

    def __init__(self, client: MlflowClient, run: Run) -> None:
        self.client, self.run_id = client, run.info.run_id

    def log_params(self, params: Mapping[str, Any]) -> None:
        entries = [
            Param(key, str(value)[:_PARAM_VALUE_LIMIT]) for key, value in flatten(params).items()
        ]
        for start in range(0, len(entries), 100):  # MLflow's batch limit for params
            self.client.log_batch(self.run_id, params=entries[start : start + 100])

    def log_metrics(self, metrics: Mapping[str, float], step: int = 0) -> None:
        """Scalar metrics; NaN (a test that does not apply) is stored as NaN."""
        now = int(time.time() * 1000)
        self._log_metric_entries(
            [Metric(key, float(value), now, step) for key, value in metrics.items()]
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
        self.client.log_batch(
            self.run_id, tags=[RunTag(key, str(value)) for key, value in tags.items()]
        )

    def log_artifact(self, path: str | Path, artifact_path: str | None = None) -> None:
        self.client.log_artifact(self.run_id, str(path), artifact_path)

    def log_json(self, data: Any, name: str) -> None:
        """``data`` as the JSON artifact ``name`` (NaN written as ``NaN``, as Python reads)."""
        self.client.log_text(self.run_id, json.dumps(data, indent=2, default=_jsonable), name)


def _jsonable(value: Any) -> Any:
    if hasattr(value, "tolist"):
        return value.tolist()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")


class Tracker:
    """Runs of one experiment in one store, created on first use."""

    def __init__(self, settings: TrackingSettings) -> None:
        self.settings = settings
        self.client = MlflowClient(tracking_uri=settings.uri)
        self.experiment_id = self._experiment_id()

    def _experiment_id(self) -> str:
        name = self.settings.experiment
        experiment = self.client.get_experiment_by_name(name)
        if experiment is not None:
            return experiment.experiment_id
        try:
            return self.client.create_experiment(
                name, artifact_location=self.settings.artifact_location
            )
        except MlflowException:
            # another sweep worker created it in between
            experiment = self.client.get_experiment_by_name(name)
            if experiment is None:
                raise
            return experiment.experiment_id

    def runs(self, key: str | None = None, status: str | None = None) -> list[Run]:
        """Runs of the experiment (of trial ``key`` and/or with ``status``), newest first."""
        filters = []
        if key is not None:
            filters.append(f"tags.`{TRIAL_KEY_TAG}` = '{key}'")
        if status is not None:
            filters.append(f"attributes.status = '{status}'")
        return list(
            self.client.search_runs(
                [self.experiment_id],
                filter_string=" and ".join(filters),
                order_by=["attributes.start_time DESC"],
                max_results=50_000,
            )
        )

    def finished_run(self, key: str) -> Run | None:
        """The newest finished run of trial ``key``, if any."""
        runs = self.runs(key, RunStatus.to_string(RunStatus.FINISHED))
        return runs[0] if runs else None

    @contextmanager
    def start(
        self, key: str, run_name: str, tags: Mapping[str, Any] | None = None
    ) -> Iterator[TrackedRun]:
        """A new run of trial ``key``: ``FINISHED`` when the block ends, ``FAILED`` with the
        error (tag and ``error.txt``) when it raises; the exception propagates.

        A run of ``key`` still marked ``RUNNING`` is from a process that died (a sweep runs
        a trial once at a time): it is marked ``KILLED`` first, so the store tells the truth.
        """
        for stale in self.runs(key, RunStatus.to_string(RunStatus.RUNNING)):
            self.client.set_terminated(stale.info.run_id, RunStatus.to_string(RunStatus.KILLED))
        all_tags = {TRIAL_KEY_TAG: key, **{k: str(v) for k, v in (tags or {}).items()}}
        run = self.client.create_run(self.experiment_id, tags=all_tags, run_name=run_name)
        tracked = TrackedRun(self.client, run)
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
