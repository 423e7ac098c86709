"""The claims about which controllers are stable (`sec: numerical results`, `sec: QRnet`):
equilibrium networks always, QRnet mostly and with non-zero steady states, plain networks only
with data and not for their accuracy, and the jac variants as LQR."""

from __future__ import annotations

from typing import Any

import pandas as pd
from scipy import stats

from src.analysis.claims.base import (
    EQUILIBRIUM_NETWORKS,
    ERROR,
    JAC_NETWORKS,
    PLAIN_NETWORKS,
    ClaimSettings,
    Judgement,
    Undecided,
    claim,
    fractions_text,
    is_stable,
    lqr_figure,
    stable_counts,
    trials_of,
)

STABILITY = "sec: numerical semi-global stability"


@claim(
    STABILITY,
    "every λ-QRnet and u-QRnet model is locally and Monte Carlo stable, at every size",
    EQUILIBRIUM_NETWORKS,
    "no size with all λ-/u-QRnet trials",
)
def equilibrium_networks_stable(table: pd.DataFrame, sizes: list[int], s: ClaimSettings):
    """λ-QRnet and u-QRnet: every model locally and Monte Carlo stable, at every size."""
    rows = trials_of(table, EQUILIBRIUM_NETWORKS, sizes)
    stable = is_stable(rows)
    figures = {
        "sizes": sizes,
        "models": len(rows),
        "locally_stable": int((rows["locally_stable"] == 1.0).sum()),
        "mc_stable": int((rows["mc_stable"] == 1.0).sum()),
        "unstable": sorted(rows.loc[~stable, "name"].tolist()),
    }
    return Judgement(bool(stable.all()), figures)


@claim(
    STABILITY,
    "every QRnet model is locally stable, and all but about {s.qrnet_paper_failures:g} of 50 "
    "are Monte Carlo stable (failures per 50 models within {s.qrnet_failure_tolerance:g} of "
    "{s.qrnet_paper_failures:g})",
    ("qrnet",),
    "no size with all QRnet trials",
)
def qrnet_mostly_stable(table: pd.DataFrame, sizes: list[int], s: ClaimSettings):
    """QRnet: every model locally stable; Monte Carlo stable in all but about 2 of 50."""
    rows = trials_of(table, ("qrnet",), sizes)
    local, total = stable_counts(rows, "locally_stable")
    mc, _ = stable_counts(rows, "mc_stable")
    per_50 = 50 * (total - mc) / total
    close = abs(per_50 - s.qrnet_paper_failures) <= s.qrnet_failure_tolerance
    figures = {
        "sizes": sizes,
        "models": total,
        "locally_stable": local,
        "mc_failures": total - mc,
        "mc_failures_per_50": per_50,
        "against_the_paper": "as many"
        if close
        else ("fewer" if per_50 < s.qrnet_paper_failures else "more"),
    }
    paper = f"about {s.qrnet_paper_failures:g} of 50 fail the Monte Carlo test"
    return Judgement(local == total and close, figures, paper, f"{total - mc} of {total} fail")


@claim(
    STABILITY,
    "stable QRnet models settle at non-zero equilibria: their median worst final norm is at "
    "least {s.well_above:g}× that of the stable λ-/u-QRnet models",
    ("qrnet", *EQUILIBRIUM_NETWORKS),
    "no size with all QRnet, λ-/u-QRnet trials",
)
def qrnet_nonzero_steady_states(table: pd.DataFrame, sizes: list[int], s: ClaimSettings):
    """QRnet's steady states are non-zero: its worst final norms well above λ-/u-QRnet's."""
    rows = trials_of(table, ("qrnet", *EQUILIBRIUM_NETWORKS), sizes)
    rows = rows[is_stable(rows)]
    qrnet = rows[rows["arch"] == "qrnet"]["worst_final_norm"]
    others = rows[rows["arch"] != "qrnet"]["worst_final_norm"]
    if qrnet.empty or others.empty:
        return Undecided("no stable models to compare")
    ratio = float(qrnet.median() / others.median())
    figures = {
        "sizes": sizes,
        "median_worst_final_norm_qrnet": float(qrnet.median()),
        "median_worst_final_norm_lambda_u_qrnet": float(others.median()),
        "ratio": ratio,
    }
    return Judgement(ratio >= s.well_above, figures)


@claim(
    STABILITY,
    "the steady states of λ-/u-QRnet are zero up to integration tolerance: every worst final "
    "norm at most {s.zero_factor:g}× LQR's",
    EQUILIBRIUM_NETWORKS,
    "no size with all λ-/u-QRnet trials",
)
def equilibrium_networks_reach_zero(table: pd.DataFrame, sizes: list[int], s: ClaimSettings):
    """λ-/u-QRnet steady states are zero up to integration tolerance."""
    lqr = lqr_figure(table, "worst_final_norm")
    if lqr is None:
        return Undecided("no LQR run")
    rows = trials_of(table, EQUILIBRIUM_NETWORKS, sizes)
    rows = rows[is_stable(rows)]
    if rows.empty:
        return Undecided("no stable λ-/u-QRnet model")
    worst = float(rows["worst_final_norm"].max())
    figures = {"sizes": sizes, "max_worst_final_norm": worst, "lqr_worst_final_norm": lqr}
    return Judgement(worst <= s.zero_factor * lqr, figures)


@claim(
    "sec: local stability",
    "V-NN and u-NN must be trained on more data before they are stable: for each, the "
    "fractions locally and Monte Carlo stable are higher at the largest size than at the "
    "smallest",
    PLAIN_NETWORKS,
    "fewer than two sizes with all trials",
    min_sizes=2,
)
def plain_networks_need_data(table: pd.DataFrame, sizes: list[int], s: ClaimSettings):
    """V-NN and u-NN: the fractions locally and Monte Carlo stable rise with the data size."""
    smallest, largest = sizes[0], sizes[-1]
    figures: dict[str, Any] = {"sizes": sizes}
    holds = True
    for arch in PLAIN_NETWORKS:
        for test in ("locally_stable", "mc_stable"):
            low, high = (
                float(table[(table["arch"] == arch) & (table["ntraj"] == n)][test].mean())
                for n in (smallest, largest)
            )
            figures[f"{arch}_{test}"] = {str(smallest): low, str(largest): high}
            holds &= high > low
    return Judgement(holds, figures)


@claim(
    STABILITY,
    "some accurate plain networks still fail the Monte Carlo test: a V-NN or u-NN model "
    "locally stable and with a test error at most its architecture's median fails it",
    PLAIN_NETWORKS,
    "no size with all V-NN and u-NN trials",
)
def accurate_plain_networks_fail(table: pd.DataFrame, sizes: list[int], s: ClaimSettings):
    """Some accurate plain networks still fail the Monte Carlo test."""
    rows = trials_of(table, PLAIN_NETWORKS, sizes)
    median = rows.groupby("arch")[ERROR].transform("median")
    accurate = rows[(rows["locally_stable"] == 1.0) & (rows[ERROR] <= median)]
    failing = accurate[accurate["mc_stable"] != 1.0]
    figures = {
        "sizes": sizes,
        "accurate_locally_stable": len(accurate),
        "failing_monte_carlo": sorted(failing["name"].tolist()),
    }
    return Judgement(len(failing) > 0, figures)


def _fisher(a: pd.DataFrame, b: pd.DataFrame, column: str, alternative: str) -> dict[str, Any]:
    (sa, na), (sb, nb) = stable_counts(a, column), stable_counts(b, column)
    _, p = stats.fisher_exact([[sa, na - sa], [sb, nb - sb]], alternative=alternative)
    return {"fractions": [sa / na, sb / nb], "p_value": float(p)}


@claim(
    STABILITY,
    "u-NN is as likely to be unstable as V-NN (the benefit comes from the LQR structure, not "
    "from modelling u): Fisher's exact test finds no difference at {s.alpha:g}, locally or in "
    "the Monte Carlo test",
    PLAIN_NETWORKS,
    "no size with all V-NN and u-NN trials",
)
def u_nn_as_unstable_as_v_nn(table: pd.DataFrame, sizes: list[int], s: ClaimSettings):
    """u-NN is as likely to be unstable as V-NN: the benefit comes from the LQR structure."""
    u, v = (trials_of(table, (a,), sizes) for a in ("u_nn", "v_nn"))
    figures: dict[str, Any] = {"sizes": sizes}
    holds = True
    for test in ("locally_stable", "mc_stable"):
        figures[test] = _fisher(u, v, test, "two-sided")
        holds &= figures[test]["p_value"] >= s.alpha
    return Judgement(holds, figures)


@claim(
    "sec: QRnet",
    "sQRnet's closed loop is no better than a plain network's: its fraction Monte Carlo "
    "stable is not higher than the more reliable plain network's (one-sided Fisher, "
    "{s.alpha:g})",
    ("sqrnet", *PLAIN_NETWORKS),
    "no size with all sQRnet and plain trials",
)
def sqrnet_no_more_reliable(table: pd.DataFrame, sizes: list[int], s: ClaimSettings):
    """sQRnet is no more reliable than a plain network (`sec: QRnet`)."""
    sqrnet = trials_of(table, ("sqrnet",), sizes)
    plain = max(
        (trials_of(table, (a,), sizes) for a in PLAIN_NETWORKS), key=lambda r: r["mc_stable"].mean()
    )
    test = _fisher(sqrnet, plain, "mc_stable", "greater")
    figures = {"sizes": sizes, "against": plain["arch"].iloc[0], **test}
    ours = fractions_text(test["fractions"], ("sQRnet", str(figures["against"])))
    paper = "no better than a plain network"
    return Judgement(test["p_value"] >= s.alpha, figures, paper, ours)


@claim(
    "sec: QRnet",
    "sQRnet's closed loop is significantly worse than QRnet's: its fraction Monte Carlo "
    "stable is lower (one-sided Fisher, p < {s.alpha:g})",
    ("sqrnet", "qrnet"),
    "no size with all sQRnet and QRnet trials",
)
def sqrnet_worse_than_qrnet(table: pd.DataFrame, sizes: list[int], s: ClaimSettings):
    """sQRnet is significantly worse than QRnet (`sec: QRnet`)."""
    sqrnet, qrnet = (trials_of(table, (a,), sizes) for a in ("sqrnet", "qrnet"))
    test = _fisher(sqrnet, qrnet, "mc_stable", "less")
    figures = {"sizes": sizes, **test}
    ours = fractions_text(test["fractions"], ("sQRnet", "QRnet"))
    paper = "significantly worse than QRnet"
    return Judgement(test["p_value"] < s.alpha, figures, paper, ours)


@claim(
    "qrlab extension (sec: new QRnet architecture)",
    "λ-jac-QRnet and u-jac-QRnet linearise to LQR at x_f: every model's most positive "
    "closed-loop eigenvalue equals A - BK's (within {s.eigenvalue_tol:g}, relative)",
    JAC_NETWORKS,
    "no size with all jac-QRnet trials",
)
def jac_networks_match_lqr(table: pd.DataFrame, sizes: list[int], s: ClaimSettings):
    """(qrlab's extension) λ-/u-jac-QRnet linearise to LQR at ``x_f``: same eigenvalues."""
    lqr = lqr_figure(table, "max_real_eigenvalue")
    if lqr is None:
        return Undecided("no LQR run")
    rows = trials_of(table, JAC_NETWORKS, sizes)
    deviation = float((rows["max_real_eigenvalue"] - lqr).abs().max() / abs(lqr))
    figures = {"sizes": sizes, "models": len(rows), "lqr": lqr, "max_relative_deviation": deviation}
    return Judgement(deviation <= s.eigenvalue_tol, figures)
