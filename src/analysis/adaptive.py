"""``python -m src.analysis.adaptive <problem>``: the adaptive arm against the fixed draw
(issue 35), at equal numbers of BVP solves and in CPU seconds.

Reads the adaptive trials' records (``experiments/<problem>/adaptive/trials``) and the
protocol's (``experiments/<problem>/trials``, the ``fixed`` rows) and writes, beside the
former, ``strategies.csv``, ``strategies.md`` and ``strategies.png``.

The cost of a trial is its BVPs' seconds plus its probes' and its training's CPU seconds. A
BVP's seconds are those its worker took (one thread each, so about its CPU time), as the
cache recorded them when the set was solved. A fixed-protocol record does not carry its
data's cost, but the ``uniform`` arm's set of the same seed and size is the fixed set
itself, so a fixed row's BVP seconds are read from that arm's record; without one they are
missing (—).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.figure import Figure
from scipy import stats

from src.analysis.figures import ERROR_AXIS, LABELS, save_figure
from src.tracking.records import read_records
from src.tracking.results import records_table

#: The strategy name of the protocol's own trials in the table.
FIXED = "fixed"


def trial_costs(table: pd.DataFrame, uniform: pd.DataFrame | None = None) -> pd.DataFrame:
    """``table`` with ``bvp_solves`` (every solve tried, the failed ones included) and
    ``cpu_seconds`` (BVPs + probes + training); a fixed trial's BVP seconds come from
    ``uniform``'s record of its seed and size (see the module)."""
    out = table.copy()
    failures = out["train_bvp_failures"] if "train_bvp_failures" in out else 0.0
    out["bvp_solves"] = out["ntraj"] + pd.Series(failures, index=out.index).fillna(0.0)
    bvp = out["train_bvp_seconds"] if "train_bvp_seconds" in out else np.nan
    out["bvp_seconds"] = bvp
    if uniform is not None and len(uniform):
        lookup = uniform.set_index(["ntraj", "seed"])["train_bvp_seconds"]
        lookup = lookup[~lookup.index.duplicated()]
        fixed = out["sampling"] == FIXED
        keys = list(zip(out.loc[fixed, "ntraj"], out.loc[fixed, "seed"], strict=True))
        out.loc[fixed, "bvp_seconds"] = [lookup.get(k, np.nan) for k in keys]
    probe = out["train_probe_cpu_seconds"] if "train_probe_cpu_seconds" in out else 0.0
    out["cpu_seconds"] = (
        out["bvp_seconds"] + pd.Series(probe, index=out.index).fillna(0.0)
        + out["train_cpu_seconds"]
    )  # fmt: skip
    return out


def stable_interval(stable: int, trials: int, confidence: float = 0.95) -> tuple[float, float]:
    """The Clopper–Pearson interval of the stable fraction (exact for a binomial count)."""
    if trials == 0:
        return np.nan, np.nan
    ci = stats.binomtest(stable, trials).proportion_ci(confidence, method="exact")
    return float(ci.low), float(ci.high)


def strategies_table(table: pd.DataFrame) -> pd.DataFrame:
    """Per architecture, budget and strategy: trials, Monte Carlo stable (count, fraction and
    its 95 % interval), median test error with its quartiles, the median mean extra cost over
    the stable ones, median BVP solves and median CPU seconds."""
    rows = []
    for (arch, ntraj, sampling), group in table.groupby(["arch", "ntraj", "sampling"]):
        stable = group[group["mc_stable"] == 1.0]
        low, high = stable_interval(len(stable), len(group))
        error = group[ERROR_AXIS]
        rows.append(
            {
                "arch": arch,
                "ntraj": int(ntraj),
                "sampling": sampling,
                "trials": len(group),
                "mc_stable": len(stable),
                "fraction_mc_stable": len(stable) / len(group),
                "stable_low": low,
                "stable_high": high,
                "median_error": error.median(),
                "error_q25": error.quantile(0.25),
                "error_q75": error.quantile(0.75),
                "median_extra_cost_stable": (
                    stable["mean_percent_extra_cost"].median() if len(stable) else np.nan
                ),
                "median_bvp_solves": group["bvp_solves"].median(),
                "median_cpu_seconds": group["cpu_seconds"].median(),
            }
        )
    return pd.DataFrame(rows)


def strategies_markdown(summary: pd.DataFrame) -> str:
    """:func:`strategies_table` as a Markdown table."""

    def number(value: float, digits: str = ".3g") -> str:
        return "—" if pd.isna(value) else format(value, digits)

    lines = [
        "| model | n | sampling | MC stable [95 % CI] | test error median [q25, q75] "
        "| extra cost % (stable) | BVPs | CPU s |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for _, r in summary.iterrows():
        lines.append(
            f"| {LABELS.get(r['arch'], r['arch'])} | {r['ntraj']} | {r['sampling']} "
            f"| {r['mc_stable']}/{r['trials']} [{number(r['stable_low'], '.2f')}, "
            f"{number(r['stable_high'], '.2f')}] "
            f"| {number(r['median_error'])} [{number(r['error_q25'])}, {number(r['error_q75'])}] "
            f"| {number(r['median_extra_cost_stable'])} | {number(r['median_bvp_solves'], '.0f')} "
            f"| {number(r['median_cpu_seconds'], '.0f')} |"
        )
    return "\n".join(lines) + "\n"


def strategies_figure(summary: pd.DataFrame) -> Figure:
    """Per architecture (columns): the Monte Carlo stable fraction with its interval (top) and
    the median test error with its quartiles (bottom) against the number of BVP solves, one
    line per strategy."""
    archs = [a for a in LABELS if a in set(summary["arch"])]
    fig = Figure(figsize=(3.2 * len(archs), 6.0), layout="constrained")
    axes = fig.subplots(2, len(archs), squeeze=False, sharex=True)
    strategies = sorted(set(summary["sampling"]), key=lambda s: (s != FIXED, s))
    for j, arch in enumerate(archs):
        for i, strategy in enumerate(strategies):
            rows = summary[(summary["arch"] == arch) & (summary["sampling"] == strategy)]
            rows = rows.sort_values("median_bvp_solves")
            style = {"color": f"C{i}", "marker": "os^Dv"[i % 5], "label": strategy}
            x = rows["median_bvp_solves"]
            axes[0, j].plot(x, rows["fraction_mc_stable"], **style)
            axes[0, j].fill_between(
                x, rows["stable_low"], rows["stable_high"], color=f"C{i}", alpha=0.15
            )
            axes[1, j].errorbar(
                x, rows["median_error"],
                yerr=[rows["median_error"] - rows["error_q25"],
                      rows["error_q75"] - rows["median_error"]],
                capsize=3, **style,
            )  # fmt: skip
        axes[0, j].set_title(LABELS.get(arch, arch))
        axes[0, j].set_ylim(-0.05, 1.05)
        axes[1, j].set_xscale("log", base=2)
        axes[1, j].set_yscale("log")
        axes[1, j].set_xlabel("BVPs solved")
    axes[0, 0].set_ylabel("Monte Carlo stable (95 % CI)")
    axes[1, 0].set_ylabel("test error of u (median, quartiles)")
    axes[0, 0].legend(fontsize="small")
    return fig


def adaptive_report(problem: str, experiments: Path) -> pd.DataFrame:
    """Write ``strategies.csv``, ``.md`` and ``.png`` beside the adaptive records of
    ``problem``; the summary table."""
    folder = experiments / problem / "adaptive"
    adaptive = records_table(read_records(folder / "trials"))
    if adaptive.empty:
        raise ValueError(f"no adaptive records in {folder / 'trials'}")
    fixed = records_table(read_records(experiments / problem / "trials"))
    fixed = fixed[fixed["arch"].isin(set(adaptive["arch"]))].assign(sampling=FIXED)
    uniform = adaptive[adaptive["sampling"] == "uniform"]
    table = trial_costs(pd.concat([fixed, adaptive], ignore_index=True), uniform)
    summary = strategies_table(table)
    summary.to_csv(folder / "strategies.csv", index=False)
    (folder / "strategies.md").write_text(strategies_markdown(summary))
    save_figure(strategies_figure(summary), folder / "strategies.png")
    return summary


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m src.analysis.adaptive", description=__doc__)
    parser.add_argument("problem")
    parser.add_argument("--experiments", type=Path, default=Path("experiments"))
    args = parser.parse_args(argv)
    try:
        summary = adaptive_report(args.problem, args.experiments)
    except ValueError as exc:
        print(f"invalid settings: {exc}", file=sys.stderr)
        sys.exit(2)
    print(strategies_markdown(summary))


if __name__ == "__main__":
    main()
