"""MLflow tracking of trials: one run per trial, found again by its key (resumption)."""

from src.tracking.results import results_table
from src.tracking.store import (
    TrackedRun,
    Tracker,
    TrackingSettings,
    flatten,
    tracking_from_config,
)

__all__ = [
    "TrackedRun",
    "Tracker",
    "TrackingSettings",
    "flatten",
    "results_table",
    "tracking_from_config",
]
