"""MLflow tracking of trials: one run per trial, found again by its key (resumption)."""

from src.tracking.results import results_table
from src.tracking.store import (
    TrackedRun,
    Tracker,
    TrackingSettings,
    check_store,
    flatten,
    run_metrics,
    tracking_from_config,
)

__all__ = [
    "TrackedRun",
    "Tracker",
    "TrackingSettings",
    "check_store",
    "flatten",
    "results_table",
    "run_metrics",
    "tracking_from_config",
]
