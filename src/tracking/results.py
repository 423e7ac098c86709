"""Finished trials as one table (the input of the analysis): from the MLflow store, from
trial records (:mod:`src.tracking.records`), or both."""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import pandas as pd
from mlflow.entities import RunStatus

from src.provenance import code_state
from src.tracking.location import TrackingSettings
from src.tracking.records import read_records, run_code_version
from src.tracking.store import Tracker, flatten, run_metrics
from src.tracking.tags import TRIAL_KEY_TAG

#: Params read into typed columns of a results table (the rest stay in the record or run).
PARAM_COLUMNS = {
    "arch.name": ("arch", str),
    "problem.name": ("problem", str),
    "ntraj": ("ntraj", int),
    "seed": ("seed", int),
    "train.dtype": ("dtype", str),
    "train.max_iter": ("max_iter", int),
    "sampling.name": ("sampling", str),
}
_ORDER = ["problem", "arch", "ntraj", "seed"]
#: Metrics logged as a series (one value per L-BFGS iteration): not columns of the table.
SERIES = ("train_loss",)
#: What an analysis later logs into a trial's run is named ``<analysis>/<metric>``
#: (``ultimate_bound/ratio``): not a column either, so that a table is the same whichever
#: analyses have run.
ANALYSIS_SEPARATOR = "/"


def table_row(
    run_id: str | None,
    name: str,
    key: str,
    params: Mapping[str, Any],
    metrics: Mapping,
    code: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """A results-table row: identity, the commit and state of the code it was computed with
    (``commit``, ``code``: :func:`src.provenance.code_state`), the typed
    :data:`PARAM_COLUMNS` (``None`` where a param is missing) and the metrics."""
    code = dict(code or {})
    row: dict[str, Any] = {
        "run_id": run_id,
        "name": name,
        "key": key,
        "commit": code.get("commit"),
        "code": code_state(code),
    }
    flat = flatten(params)
    for param, (column, kind) in PARAM_COLUMNS.items():
        value = flat.get(param)
        row[column] = None if value is None else kind(value)
    row.update({k: float(v) for k, v in metrics.items()})
    return row


def records_table(records: Iterable[Mapping[str, Any]]) -> pd.DataFrame:
    """One row per record (the columns of :func:`src.tracking.results_table`)."""
    rows = [
        table_row(r["run_id"], r["name"], r["key"], r["params"], r["metrics"], r.get("code"))
        for r in records
    ]
    return pd.DataFrame(rows)


def results_table(tracker: Tracker) -> pd.DataFrame:
    """One row per trial with a finished run (the newest, if a trial has several): ``run_id``,
    ``name``, ``key``, ``commit``, ``code``, ``arch``, ``problem``, ``ntraj``, ``seed``,
    ``dtype`` (the training precision), ``max_iter`` (the iteration cap; ``None`` where a run
    lacks the param) and every scalar metric (an infinite one read back as infinite)."""
    rows = []
    seen = set()
    for run in tracker.runs(status=RunStatus.to_string(RunStatus.FINISHED)):  # newest first
        key = run.data.tags.get(TRIAL_KEY_TAG)
        if key is None or key in seen:
            continue
        seen.add(key)
        metrics = {
            k: v
            for k, v in run_metrics(run).items()
            if k not in SERIES and ANALYSIS_SEPARATOR not in k
        }
        code = run_code_version(run.data.tags)
        rows.append(
            table_row(run.info.run_id, run.info.run_name, key, run.data.params, metrics, code)
        )
    table = pd.DataFrame(rows)
    if table.empty:
        return table
    return table.sort_values(_ORDER, ignore_index=True)


def trials_table(tracker: Tracker | None, records_dir: str | Path | None) -> pd.DataFrame:
    """The trials of the records under ``records_dir`` and of the finished runs of
    ``tracker`` (either may be ``None``), one row per trial key: a record first, a run of a
    key without a record after it."""
    parts = []
    if records_dir is not None:
        parts.append(records_table(read_records(records_dir)))
    if tracker is not None:
        parts.append(results_table(tracker))
    parts = [p for p in parts if not p.empty]
    if not parts:
        return pd.DataFrame()
    table = pd.concat(parts, ignore_index=True).drop_duplicates("key", keep="first")
    return table.sort_values(_ORDER, ignore_index=True)


def source_table(source: str) -> pd.DataFrame:
    """The trials of one source, ``STORE_OR_FOLDER[@SIZE,SIZE…]``: a tracking URI
    (``sqlite:///panel.db``) or a folder of records, optionally only some training-set sizes
    (``experiments/burgers/trials@128``); the comparisons of ``benchmarks/`` read these."""
    where, _, sizes = source.partition("@")
    if "://" in where:
        table = results_table(Tracker(TrackingSettings(uri=where), create=False))
    else:
        table = records_table(read_records(where))
    if sizes and not table.empty:
        table = table[table["ntraj"].isin([int(n) for n in sizes.split(",")])]
    return table
