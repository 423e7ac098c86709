"""MLflow tracking of trials: one run per trial, found again by its key (resumption).

Importing it sets MLflow's environment before MLflow is first imported: no telemetry, and
no progress bars of artifact transfers (a sweep worker's log is read line by line)."""

import os

os.environ.setdefault("MLFLOW_DISABLE_TELEMETRY", "true")
os.environ.setdefault("MLFLOW_ENABLE_ARTIFACTS_PROGRESS_BAR", "false")

from src.tracking.location import (
    TrackingSettings,
    check_store,
    tracking_from_config,
    ui_command,
    ui_link,
)
from src.tracking.results import results_table
from src.tracking.store import TrackedRun, Tracker, flatten, run_metrics

__all__ = [
    "TrackedRun",
    "Tracker",
    "TrackingSettings",
    "check_store",
    "flatten",
    "results_table",
    "run_metrics",
    "tracking_from_config",
    "ui_command",
    "ui_link",
]
