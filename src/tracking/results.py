"""Finished trials read back from the store as one table (the input of the analysis)."""

from __future__ import annotations

import pandas as pd
from mlflow.entities import RunStatus

from src.tracking.store import TRIAL_KEY_TAG, Tracker, run_metrics

#: Params read into typed columns of the table (the rest stay in MLflow).
_PARAM_COLUMNS = {
    "arch.name": ("arch", str),
    "problem.name": ("problem", str),
    "ntraj": ("ntraj", int),
    "seed": ("seed", int),
    "train.dtype": ("dtype", str),
}


def results_table(tracker: Tracker) -> pd.DataFrame:
    """One row per trial with a finished run (the newest, if a trial has several): ``run_id``,
    ``name``, ``key``, ``arch``, ``problem``, ``ntraj``, ``seed``, ``dtype`` (the training
    precision; ``None`` for runs from before it was a setting) and every metric (an infinite
    one read back as infinite)."""
    rows = []
    seen = set()
    for run in tracker.runs(status=RunStatus.to_string(RunStatus.FINISHED)):  # newest first
        key = run.data.tags.get(TRIAL_KEY_TAG)
        if key is None or key in seen:
            continue
        seen.add(key)
        row = {"run_id": run.info.run_id, "name": run.info.run_name, "key": key}
        for param, (column, kind) in _PARAM_COLUMNS.items():
            value = run.data.params.get(param)
            row[column] = None if value is None else kind(value)
        row.update(run_metrics(run))
        rows.append(row)
    table = pd.DataFrame(rows)
    if table.empty:
        return table
    return table.sort_values(["problem", "arch", "ntraj", "seed"], ignore_index=True)
