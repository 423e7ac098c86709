"""Statistics over the trials of each architecture and training-set size (protocol §5)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import pandas as pd

#: The controller that is the reference line, not a trained model.
REFERENCE_ARCH = "lqr"


def trial_statistics(
    table: pd.DataFrame, value: str, by: Sequence[str] = ("arch", "ntraj")
) -> pd.DataFrame:
    """Median, 25th and 75th percentiles, min, max and count of ``value`` over the trials of
    each group (Fig. 2: bars, error bars, triangles). NaN values are left out of a group."""
    if value not in table:
        raise ValueError(f"the results have no column {value!r}")
    groups = table.dropna(subset=[value]).groupby(list(by))[value]
    stats = pd.DataFrame(
        {
            "median": groups.median(),
            "q25": groups.quantile(0.25),
            "q75": groups.quantile(0.75),
            "min": groups.min(),
            "max": groups.max(),
            "trials": groups.count(),
        }
    )
    return stats.reset_index()


def architecture_summary(table: pd.DataFrame) -> pd.DataFrame:
    """Per architecture and size: trials, median relative test error and training time, the
    fractions locally and Monte Carlo stable, and the median of the mean percent extra cost
    over the stable models."""
    rows = []
    for (arch, ntraj), group in table.groupby(["arch", "ntraj"]):
        stable = group[group["mc_stable"] == 1.0]
        rows.append(
            {
                "arch": arch,
                "ntraj": ntraj,
                "trials": len(group),
                "median_relative_error": group["u_relative_mean_l2"].median(),
                "median_train_seconds": group["train_seconds"].median(),
                "fraction_locally_stable": group["locally_stable"].mean(),
                "fraction_mc_stable": group["mc_stable"].mean(),
                "median_mean_extra_cost_stable": (
                    stable["mean_percent_extra_cost"].median() if len(stable) else np.nan
                ),
            }
        )
    return pd.DataFrame(rows)


#: The columns of :func:`architecture_summary` that are headline metrics.
HEADLINE = (
    "trials",
    "median_relative_error",
    "median_train_seconds",
    "fraction_locally_stable",
    "fraction_mc_stable",
    "median_mean_extra_cost_stable",
)


def headline_metrics(summary: pd.DataFrame, verdicts: Sequence[str] = ()) -> dict[str, Any]:
    """The summary's headline numbers as ``{arch: {"n<size>": {column: value}}}`` (NaN as
    ``None``), with the count of claims per verdict under ``"claims"``: the ``metrics.json``
    that ``dvc metrics show`` and ``dvc metrics diff`` read."""
    metrics: dict[str, Any] = {}
    for row in summary.itertuples(index=False):
        values = {}
        for column in HEADLINE:
            value = float(getattr(row, column))
            values[column] = None if math.isnan(value) else value
        values["trials"] = int(row.trials)
        metrics.setdefault(str(row.arch), {})[f"n{int(row.ntraj)}"] = values
    if verdicts:
        metrics["claims"] = {v: sum(x == v for x in verdicts) for v in sorted(set(verdicts))}
    return metrics
