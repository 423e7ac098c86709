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


def training_clock(table: pd.DataFrame) -> str | None:
    """The column training time is read from: the training process's CPU seconds where every
    model with a training time has them (the release's records), its wall seconds otherwise;
    ``None`` where no trial has a training time. A model reused from an earlier trial (a
    trial stopped after training, or the robustness experiments reusing the protocol's) has
    neither, and is left out of the choice and of the medians."""
    trained = table[table["arch"] != REFERENCE_ARCH]
    cpu, wall = "train_cpu_seconds", "train_seconds"
    timed = pd.Series(False, index=trained.index)
    for column in (cpu, wall):
        if column in trained:
            timed |= trained[column].notna()
    if not timed.any():
        return None
    if cpu in trained and trained.loc[timed, cpu].notna().all():
        return cpu
    return wall


def architecture_summary(table: pd.DataFrame) -> pd.DataFrame:
    """Per architecture and size: trials, median relative test error and training time, the
    fractions locally and Monte Carlo stable, and the median of the mean percent extra cost
    over the stable models."""
    rows, clock = [], training_clock(table)
    for (arch, ntraj), group in table.groupby(["arch", "ntraj"]):
        stable = group[group["mc_stable"] == 1.0]
        rows.append(
            {
                "arch": arch,
                "ntraj": ntraj,
                "trials": len(group),
                "median_relative_error": group["u_relative_mean_l2"].median(),
                "median_train_seconds": np.nan if clock is None else group[clock].median(),
                "fraction_locally_stable": group["locally_stable"].mean(),
                "fraction_mc_stable": group["mc_stable"].mean(),
                "median_mean_extra_cost_stable": (
                    stable["mean_percent_extra_cost"].median() if len(stable) else np.nan
                ),
            }
        )
    return pd.DataFrame(rows)


def dvc_metrics(
    summary: pd.DataFrame, verdicts: Sequence[str], archs: Sequence[str]
) -> dict[str, dict[str, Any]]:
    """The files of ``metrics/`` that ``dvc metrics show`` prints as a table, one row each:
    ``<arch>.json`` as ``{"n<size>": {"mc_stable": fraction, "test_error": median}}`` for
    every one of ``archs`` (empty without trials: DVC wants every metrics file it is told of)
    and ``claims.json`` as the count of claims per verdict. No key is named ``error``: DVC
    takes one of that name for a file it failed to read."""
    files: dict[str, dict[str, Any]] = {f"{arch}.json": {} for arch in archs}
    for row in summary.itertuples(index=False):
        error, stable = float(row.median_relative_error), float(row.fraction_mc_stable)
        files.setdefault(f"{row.arch}.json", {})[f"n{int(row.ntraj)}"] = {
            "mc_stable": None if math.isnan(stable) else stable,
            "test_error": None if math.isnan(error) else error,
        }
    files["claims.json"] = {v: sum(x == v for x in verdicts) for v in sorted(set(verdicts))}
    return files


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


#: The sampled loop's margins, first in :func:`margin_summary`; the parameters' follow.
TIMING_MARGINS = ("margin_delay", "margin_period", "margin_noise")
#: What :func:`margin_summary` reports besides the ``margin_*`` columns, over the stable trials.
MARGIN_COMPANIONS = ("linear_delay_margin", "stabilisation_time_median")
#: The margins' cost, which :func:`margin_summary` reports over every trial.
MARGIN_COST = "seconds_robustness"


def margin_summary(table: pd.DataFrame) -> pd.DataFrame:
    """Per architecture and size, of the trials with robustness margins: how many there are
    and how many are Monte Carlo stable, each margin's median, min and max over the stable
    ones (an unstable model's margins are 0: its nominal loop fails) with the linear delay
    margin and the median stabilisation time, and the margins' seconds over every trial;
    empty when no trial has margins. Columns ``<value>``, ``<value>_min``, ``<value>_max``."""
    margins = sorted(
        (c for c in table.columns if c.startswith("margin_")),
        key=lambda c: (TIMING_MARGINS.index(c) if c in TIMING_MARGINS else len(TIMING_MARGINS), c),
    )
    if not margins or table[margins].isna().all().all():
        return pd.DataFrame()
    over_stable = [*margins, *(c for c in MARGIN_COMPANIONS if c in table)]
    rows = []
    with_margins = table.dropna(subset=margins, how="all")
    for (arch, ntraj), group in with_margins.groupby(["arch", "ntraj"]):
        stable = group[group["mc_stable"] == 1.0]
        row = {"arch": arch, "ntraj": ntraj, "trials": len(group), "mc_stable": len(stable)}
        for column, rows_of in [(c, stable) for c in over_stable] + [(MARGIN_COST, group)]:
            if column in rows_of:
                values = rows_of[column]
                row[column] = values.median()
                row[f"{column}_min"], row[f"{column}_max"] = values.min(), values.max()
        rows.append(row)
    return pd.DataFrame(rows)


def margin_markdown(summary: pd.DataFrame) -> str:
    """:func:`margin_summary` as a Markdown table: median [min, max] (one value where they
    agree to three digits; — where no trial is stable)."""
    columns = [c for c in summary.columns if f"{c}_min" in summary.columns]

    def number(value: float) -> str:
        return f"{value:.3g}" if abs(value) < 1000 else f"{value:.0f}"

    def cell(row: Any, column: str) -> str:
        median, low, high = (row[column], row[f"{column}_min"], row[f"{column}_max"])
        if pd.isna(median):
            return "—"
        if number(low) == number(high):
            return number(median)
        return f"{number(median)} [{number(low)}, {number(high)}]"

    names = [c.removeprefix("margin_") for c in columns]
    lines = [
        "| model | trials | MC stable | " + " | ".join(names) + " |",
        "|---" * (3 + len(columns)) + "|",
    ]
    for _, row in summary.iterrows():
        cells = [cell(row, c) for c in columns]
        lines.append(
            f"| {row['arch']} n{int(row['ntraj'])} | {int(row['trials'])} | "
            f"{int(row['mc_stable'])} | " + " | ".join(cells) + " |"
        )
    return "\n".join(lines) + "\n"
