"""Statistics over the trials of each architecture and training-set size (protocol §5)."""

from __future__ import annotations

from collections.abc import Sequence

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
