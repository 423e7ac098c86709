"""The claims about what stable controllers cost and take (`sec: numerical results`): extra
cost against LQR and against test error, the effect of more data, optimality kept, training
time."""

from __future__ import annotations

import pandas as pd
from scipy import stats

from src.analysis.aggregate import training_clock
from src.analysis.claims.base import (
    EQUILIBRIUM_NETWORKS,
    ERROR,
    OUTPUT_MODELS,
    PAPER_ARCHS,
    PLAIN_NETWORKS,
    VALUE_MODELS,
    ClaimSettings,
    Judgement,
    Undecided,
    claim,
    is_stable,
    lqr_figure,
    trials_of,
)

SUBOPTIMALITY = "sec: numerical suboptimality"


def _stable_trained(table: pd.DataFrame, sizes: list[int]) -> pd.DataFrame:
    """The Monte Carlo-stable models of the paper's seven architectures at ``sizes``."""
    rows = trials_of(table, PAPER_ARCHS, sizes)
    return rows[is_stable(rows)].dropna(subset=["mean_percent_extra_cost", ERROR])


@claim(
    SUBOPTIMALITY,
    "stable networks usually perform better than LQR: more than half of them have a lower "
    "mean extra cost over the Monte Carlo set",
    PAPER_ARCHS,
    "no size with all trials",
)
def stable_networks_beat_lqr(table: pd.DataFrame, sizes: list[int], s: ClaimSettings):
    """Stable networks usually cost less than LQR."""
    rows = _stable_trained(table, sizes)
    lqr = lqr_figure(table, "mean_percent_extra_cost")
    if lqr is None or rows.empty:
        return Undecided("no LQR run" if lqr is None else "no stable model")
    fraction = float((rows["mean_percent_extra_cost"] < lqr).mean())
    figures = {
        "sizes": sizes,
        "stable_models": len(rows),
        "lqr_mean_percent_extra_cost": lqr,
        "median_mean_percent_extra_cost": float(rows["mean_percent_extra_cost"].median()),
        "fraction_cheaper_than_lqr": fraction,
    }
    return Judgement(fraction > 0.5, figures)


@claim(
    SUBOPTIMALITY,
    "higher test accuracy goes with better performance: Spearman's rank correlation of test "
    "error and mean extra cost over the stable models is positive (p < {s.alpha:g})",
    PAPER_ARCHS,
    "no size with all trials",
)
def extra_cost_falls_with_error(table: pd.DataFrame, sizes: list[int], s: ClaimSettings):
    """The extra cost of stable networks falls with their test error (a rank correlation)."""
    rows = _stable_trained(table, sizes)
    if len(rows) < 3:
        return Undecided("fewer than three stable models")
    rho, p = stats.spearmanr(rows[ERROR], rows["mean_percent_extra_cost"])
    figures = {"sizes": sizes, "stable_models": len(rows), "rho": float(rho), "p_value": float(p)}
    return Judgement(bool(rho > 0 and p < s.alpha), figures)


@claim(
    "sec: burgers description",
    "models that output λ or u train faster than value models (V-NN, QRnet, sQRnet): at every "
    "size the value models' training CPU times are greater (one-sided Mann-Whitney, "
    "p < {s.alpha:g})",
    (*VALUE_MODELS, *OUTPUT_MODELS),
    "no size with all trials",
)
def output_models_train_faster(table: pd.DataFrame, sizes: list[int], s: ClaimSettings):
    """Models of λ or u train faster than value models, significantly at every size."""
    clock = training_clock(trials_of(table, (*VALUE_MODELS, *OUTPUT_MODELS), sizes))
    if clock is None:
        return Undecided("no training times")
    per_size = {}
    for ntraj in sizes:
        value = trials_of(table, VALUE_MODELS, [ntraj])[clock].dropna()
        output = trials_of(table, OUTPUT_MODELS, [ntraj])[clock].dropna()
        if value.empty or output.empty:
            return Undecided(f"no training times at {ntraj}")
        p = stats.mannwhitneyu(value, output, alternative="greater").pvalue
        per_size[str(ntraj)] = {
            "median_ratio": float(value.median() / output.median()),
            "p_value": float(p),
        }
    holds = all(v["p_value"] < s.alpha for v in per_size.values())
    figures = {"clock": "CPU" if clock == "train_cpu_seconds" else "wall", "per_size": per_size}
    ours = ", ".join(f"n{k}: ×{v['median_ratio']:.2f}" for k, v in per_size.items())
    return Judgement(holds, figures, "significantly faster (Fig. 2)", ours)


STRUCTURED = ("qrnet", *EQUILIBRIUM_NETWORKS)


@claim(
    SUBOPTIMALITY,
    "QRnet, λ-QRnet and u-QRnet improve stability without sacrificing optimality: where plain "
    "networks (V-NN, u-NN) have stable models, the stable QRnet-family models' mean extra "
    "cost is not greater than theirs (one-sided Mann-Whitney, {s.alpha:g})",
    (*STRUCTURED, *PLAIN_NETWORKS),
    "no size with all trials",
    min_sizes=0,
)
def stability_without_sacrificing_optimality(
    table: pd.DataFrame, sizes: list[int], s: ClaimSettings
):
    """QRnet, λ-QRnet and u-QRnet improve stability without sacrificing optimality."""
    rows = trials_of(table, (*STRUCTURED, *PLAIN_NETWORKS), sizes)
    rows = rows[is_stable(rows)].dropna(subset=["mean_percent_extra_cost"])
    plain_sizes = sorted(set(rows.loc[rows["arch"].isin(PLAIN_NETWORKS), "ntraj"]))
    rows = rows[rows["ntraj"].isin(plain_sizes)]
    structured = rows.loc[rows["arch"].isin(STRUCTURED), "mean_percent_extra_cost"]
    plain = rows.loc[rows["arch"].isin(PLAIN_NETWORKS), "mean_percent_extra_cost"]
    if len(structured) < 2 or len(plain) < 2:
        return Undecided("fewer than two stable models of a kind")
    p = float(stats.mannwhitneyu(structured, plain, alternative="greater").pvalue)
    figures = {
        "sizes": [int(n) for n in plain_sizes],
        "stable_models": [len(structured), len(plain)],
        "median_mean_percent_extra_cost": [float(structured.median()), float(plain.median())],
        "p_value": p,
    }
    ours = f"median extra cost {structured.median():.2f} % against {plain.median():.2f} %"
    return Judgement(
        p >= s.alpha, figures, "stability improved without sacrificing optimality", ours
    )


@claim(
    "sec: numerical results",
    "more data gives a better model: every architecture's test error falls with the "
    "training-set size (Spearman, negative, p < {s.alpha:g})",
    PAPER_ARCHS,
    "fewer than two complete sizes",
    min_sizes=2,
)
def more_data_better_model(table: pd.DataFrame, sizes: list[int], s: ClaimSettings):
    """More data gives a more accurate model (`sec: numerical results`)."""
    per_arch = {}
    for arch in PAPER_ARCHS:
        rows = trials_of(table, (arch,), sizes).dropna(subset=[ERROR])
        rho, p = stats.spearmanr(rows["ntraj"], rows[ERROR])
        per_arch[arch] = {"rho": float(rho), "p_value": float(p)}
    holds = all(v["rho"] < 0 and v["p_value"] < s.alpha for v in per_arch.values())
    figures = {"sizes": sizes, "per_arch": per_arch}
    ours = "ρ " + ", ".join(f"{a} {v['rho']:.2f}" for a, v in per_arch.items())
    return Judgement(holds, figures, "test error falls with more data (Figs. 3-4)", ours)
