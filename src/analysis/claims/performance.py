"""The claims about what stable controllers cost and take (`sec: numerical results`): extra
cost against LQR and against test error, the effect of more data, optimality kept, training
time."""

from __future__ import annotations

import numpy as np
import pandas as pd
from scipy import stats

from src.analysis.claims.base import (
    EQUILIBRIUM_NETWORKS,
    ERROR,
    OUTPUT_MODELS,
    PAPER_ARCHS,
    PLAIN_NETWORKS,
    VALUE_MODELS,
    Claim,
    ClaimSettings,
    complete_sizes,
    is_stable,
    lqr_figure,
    trials_of,
    undecided,
    verdict_of,
)


def _stable_trained(table: pd.DataFrame, s: ClaimSettings) -> tuple[pd.DataFrame, list[int]]:
    """The Monte Carlo-stable models of the paper's seven architectures, at the sizes where
    all seven are complete."""
    sizes = complete_sizes(table, PAPER_ARCHS, s.min_trials)
    rows = trials_of(table, PAPER_ARCHS, sizes)
    rows = rows[is_stable(rows)].dropna(subset=["mean_percent_extra_cost", ERROR])
    return rows, sizes


def stable_networks_beat_lqr(table: pd.DataFrame, s: ClaimSettings) -> Claim:
    """Stable networks usually cost less than LQR."""
    name, section = "stable_networks_beat_lqr", "sec: numerical suboptimality"
    statement = (
        "stable networks usually perform better than LQR: more than half of them have a lower "
        "mean extra cost over the Monte Carlo set"
    )
    rows, sizes = _stable_trained(table, s)
    lqr = lqr_figure(table, "mean_percent_extra_cost")
    if not sizes or lqr is None or rows.empty:
        why = "no LQR run" if lqr is None else "no size with all trials, or no stable model"
        return undecided(name, section, statement, why)
    fraction = float((rows["mean_percent_extra_cost"] < lqr).mean())
    figures = {
        "sizes": sizes,
        "stable_models": len(rows),
        "lqr_mean_percent_extra_cost": lqr,
        "median_mean_percent_extra_cost": float(rows["mean_percent_extra_cost"].median()),
        "fraction_cheaper_than_lqr": fraction,
    }
    return Claim(name, section, statement, verdict_of(fraction > 0.5), figures)


def extra_cost_falls_with_error(table: pd.DataFrame, s: ClaimSettings) -> Claim:
    """The extra cost of stable networks falls with their test error (a rank correlation)."""
    name, section = "extra_cost_falls_with_error", "sec: numerical suboptimality"
    statement = (
        "higher test accuracy goes with better performance: Spearman's rank correlation of "
        f"test error and mean extra cost over the stable models is positive (p < {s.alpha:g})"
    )
    rows, sizes = _stable_trained(table, s)
    if not sizes or len(rows) < 3:
        return undecided(name, section, statement, "fewer than three stable models")
    rho, p = stats.spearmanr(rows[ERROR], rows["mean_percent_extra_cost"])
    figures = {"sizes": sizes, "stable_models": len(rows), "rho": float(rho), "p_value": float(p)}
    return Claim(name, section, statement, verdict_of(bool(rho > 0 and p < s.alpha)), figures)


def _training_time(rows: pd.DataFrame) -> pd.Series:
    """Training CPU seconds, or wall seconds where a record has no CPU time (older records);
    none where a model was reused, not trained."""
    nothing = pd.Series(np.nan, index=rows.index)
    wall = rows["train_seconds"] if "train_seconds" in rows else nothing
    return rows["train_cpu_seconds"].fillna(wall) if "train_cpu_seconds" in rows else wall


def output_models_train_faster(table: pd.DataFrame, s: ClaimSettings) -> Claim:
    """Models of λ or u train faster than value models, significantly at every size."""
    name, section = "output_models_train_faster", "sec: burgers description"
    statement = (
        "models that output λ or u train faster than value models (V-NN, QRnet, sQRnet): at "
        "every size the value models' training CPU times are greater (one-sided Mann-Whitney, "
        f"p < {s.alpha:g})"
    )
    sizes = complete_sizes(table, (*VALUE_MODELS, *OUTPUT_MODELS), s.min_trials)
    if not sizes:
        return undecided(name, section, statement, "no size with all trials")
    per_size = {}
    for ntraj in sizes:
        value = _training_time(trials_of(table, VALUE_MODELS, [ntraj])).dropna()
        output = _training_time(trials_of(table, OUTPUT_MODELS, [ntraj])).dropna()
        if value.empty or output.empty:
            return undecided(name, section, statement, f"no training times at {ntraj}")
        p = stats.mannwhitneyu(value, output, alternative="greater").pvalue
        per_size[str(ntraj)] = {
            "median_ratio": float(value.median() / output.median()),
            "p_value": float(p),
        }
    holds = all(v["p_value"] < s.alpha for v in per_size.values())
    clock = (
        "CPU"
        if "train_cpu_seconds" in table and table["train_cpu_seconds"].notna().all()
        else "wall"
    )
    figures = {"clock": clock, "per_size": per_size}
    ours = ", ".join(f"n{k}: ×{v['median_ratio']:.2f}" for k, v in per_size.items())
    paper = "significantly faster (Fig. 2)"
    return Claim(name, section, statement, verdict_of(holds), figures, paper, ours)


def stability_without_sacrificing_optimality(table: pd.DataFrame, s: ClaimSettings) -> Claim:
    """QRnet, λ-QRnet and u-QRnet improve stability without sacrificing optimality."""
    name, section = "stability_without_sacrificing_optimality", "sec: numerical suboptimality"
    statement = (
        "QRnet, λ-QRnet and u-QRnet improve stability without sacrificing optimality: where "
        "plain networks (V-NN, u-NN) have stable models, the stable QRnet-family models' mean "
        f"extra cost is not greater than theirs (one-sided Mann-Whitney, {s.alpha:g})"
    )
    structured_archs = ("qrnet", *EQUILIBRIUM_NETWORKS)
    archs = (*structured_archs, *PLAIN_NETWORKS)
    sizes = complete_sizes(table, archs, s.min_trials)
    rows = trials_of(table, archs, sizes)
    rows = rows[is_stable(rows)].dropna(subset=["mean_percent_extra_cost"])
    plain_sizes = sorted(set(rows.loc[rows["arch"].isin(PLAIN_NETWORKS), "ntraj"]))
    rows = rows[rows["ntraj"].isin(plain_sizes)]
    structured = rows.loc[rows["arch"].isin(structured_archs), "mean_percent_extra_cost"]
    plain = rows.loc[rows["arch"].isin(PLAIN_NETWORKS), "mean_percent_extra_cost"]
    if len(structured) < 2 or len(plain) < 2:
        return undecided(name, section, statement, "fewer than two stable models of a kind")
    p = float(stats.mannwhitneyu(structured, plain, alternative="greater").pvalue)
    figures = {
        "sizes": [int(n) for n in plain_sizes],
        "stable_models": [len(structured), len(plain)],
        "median_mean_percent_extra_cost": [float(structured.median()), float(plain.median())],
        "p_value": p,
    }
    ours = f"median extra cost {structured.median():.2f} % against {plain.median():.2f} %"
    paper = "stability improved without sacrificing optimality"
    return Claim(name, section, statement, verdict_of(p >= s.alpha), figures, paper, ours)


def more_data_better_model(table: pd.DataFrame, s: ClaimSettings) -> Claim:
    """More data gives a more accurate model (`sec: numerical results`)."""
    name, section = "more_data_better_model", "sec: numerical results"
    statement = (
        "more data gives a better model: every architecture's test error falls with the "
        f"training-set size (Spearman, negative, p < {s.alpha:g})"
    )
    sizes = complete_sizes(table, PAPER_ARCHS, s.min_trials)
    if len(sizes) < 2:
        return undecided(name, section, statement, "fewer than two complete sizes")
    per_arch = {}
    for arch in PAPER_ARCHS:
        rows = trials_of(table, (arch,), sizes).dropna(subset=[ERROR])
        rho, p = stats.spearmanr(rows["ntraj"], rows[ERROR])
        per_arch[arch] = {"rho": float(rho), "p_value": float(p)}
    holds = all(v["rho"] < 0 and v["p_value"] < s.alpha for v in per_arch.values())
    figures = {"sizes": sizes, "per_arch": per_arch}
    ours = "ρ " + ", ".join(f"{a} {v['rho']:.2f}" for a, v in per_arch.items())
    paper = "test error falls with more data (Figs. 3-4)"
    return Claim(name, section, statement, verdict_of(holds), figures, paper, ours)
