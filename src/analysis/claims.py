"""The paper's claims, checked against a results table (`sec: numerical results`, `sec: QRnet`).

Each check is a function of the table (one row per trial, the columns of
:func:`src.tracking.results_table`) that returns a :class:`Claim`: the statement, the figures
behind it and a :class:`Verdict`. A check only uses *complete* sizes: a training-set size at
which every architecture the claim is about has at least ``min_trials`` trials (the protocol's
ten); with no complete size (two for a trend over sizes) the verdict is "not enough trials".

Definitions and thresholds (:class:`ClaimSettings`), stated here rather than hidden:

- *stable*: ``locally_stable == 1`` (the closed-loop Jacobian at the equilibrium found is
  Hurwitz) and ``mc_stable == 1`` (every Monte Carlo trajectory reaches a steady state).
- "steady states zero up to integration tolerance": every worst final norm of a stable model
  at most ``zero_factor`` × LQR's (LQR has ``x_f`` as its exact equilibrium, so its final
  norm is what the steady-state rule alone leaves).
- "QRnet's steady states are non-zero (well above)": the median worst final norm of the stable
  QRnet models at least ``well_above`` × the median of the stable λ-/u-QRnet models'.
- "all but about 2 of 50": the number of QRnet models failing the Monte Carlo test, scaled to
  50 models, within ``qrnet_failure_tolerance`` of the paper's ``qrnet_paper_failures`` (2):
  none failing is not what the paper saw, and neither is ten.
- "as likely" / "no more reliable": Fisher's exact test on the counts of stable models finds no
  difference at level ``alpha`` (two-sided for "as likely", one-sided for "no more");
  "significantly worse": the one-sided test finds a difference below ``alpha``.
- "falls with test error": Spearman's rank correlation of test error and extra cost over the
  stable models is positive with p-value below ``alpha``; "more data gives a better model":
  every architecture's test error falls with the training-set size (Spearman, negative, p
  below ``alpha``).
- "train faster": at every size, the value models' training CPU times are greater than the
  λ/u models' (one-sided Mann-Whitney U test below ``alpha``); CPU time, not wall time, so
  that other work on the machine does not decide it (wall time where a record has none).
- "without sacrificing optimality": where plain networks have stable models, the stable
  QRnet, λ-QRnet and u-QRnet models' mean extra cost is not greater than theirs (one-sided
  Mann-Whitney, no difference at ``alpha``).

Each claim carries the paper's own figure where the paper gives one (:attr:`Claim.paper`),
and the report puts it beside ours.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from enum import StrEnum
from typing import Any, ClassVar

import numpy as np
import pandas as pd
from scipy import stats

from src.analysis.aggregate import REFERENCE_ARCH
from src.settings import check_fields, require

ERROR = "u_relative_mean_l2"
PLAIN_NETWORKS = ("v_nn", "u_nn")
EQUILIBRIUM_NETWORKS = ("lambda_qrnet", "u_qrnet")
VALUE_MODELS = ("v_nn", "qrnet", "sqrnet")
OUTPUT_MODELS = ("lambda_nn", "lambda_qrnet", "u_nn", "u_qrnet")
JAC_NETWORKS = ("lambda_jac_qrnet", "u_jac_qrnet")
PAPER_ARCHS = (*VALUE_MODELS, *OUTPUT_MODELS)


class Verdict(StrEnum):
    HOLDS = "holds"
    FAILS = "does not hold"
    UNDECIDED = "not enough trials"


@dataclass(frozen=True)
class ClaimSettings:
    """The thresholds of the checks (see the module docstring); ``claims`` of
    ``conf/analysis.yaml``."""

    config_path: ClassVar[str] = "claims"

    min_trials: int = 10
    zero_factor: float = 10.0
    well_above: float = 10.0
    qrnet_paper_failures: float = 2.0
    qrnet_failure_tolerance: float = 1.0
    alpha: float = 0.05
    eigenvalue_tol: float = 1e-6

    def __post_init__(self) -> None:
        check_fields(self)
        require(self.min_trials >= 1, self, "min_trials", "must be at least 1")
        for name in ("zero_factor", "well_above", "eigenvalue_tol"):
            require(getattr(self, name) > 0, self, name, "must be positive")
        for name in ("qrnet_paper_failures", "qrnet_failure_tolerance"):
            require(0 <= getattr(self, name) <= 50, self, name, "must lie in [0, 50]")
        require(0 < self.alpha < 1, self, "alpha", "must lie in (0, 1)")


@dataclass(frozen=True)
class Claim:
    """One claim: where the paper makes it, what it says, the verdict and its figures."""

    name: str
    section: str
    statement: str
    verdict: Verdict
    figures: dict[str, Any] = field(default_factory=dict)
    paper: str = ""
    ours: str = ""

    def to_dict(self) -> dict[str, Any]:
        return {**asdict(self), "verdict": self.verdict.value}


def complete_sizes(table: pd.DataFrame, archs: Sequence[str], min_trials: int) -> list[int]:
    """The sizes at which every one of ``archs`` has at least ``min_trials`` trials."""
    sizes = []
    for ntraj in sorted(table["ntraj"].unique()) if len(table) else []:
        at = table[table["ntraj"] == ntraj]
        if all((at["arch"] == a).sum() >= min_trials for a in archs):
            sizes.append(int(ntraj))
    return sizes


def _of(table: pd.DataFrame, archs: Sequence[str], sizes: Sequence[int]) -> pd.DataFrame:
    return table[table["arch"].isin(archs) & table["ntraj"].isin(sizes)]


def _stable(rows: pd.DataFrame) -> pd.Series:
    return (rows["locally_stable"] == 1.0) & (rows["mc_stable"] == 1.0)


def _lqr(table: pd.DataFrame, column: str) -> float | None:
    rows = table[table["arch"] == REFERENCE_ARCH][column].dropna()
    return float(rows.iloc[0]) if len(rows) else None


def _undecided(name: str, section: str, statement: str, why: str) -> Claim:
    return Claim(name, section, statement, Verdict.UNDECIDED, {"missing": why})


def _verdict(holds: bool) -> Verdict:
    return Verdict.HOLDS if holds else Verdict.FAILS


def _counts(rows: pd.DataFrame, column: str) -> tuple[int, int]:
    """(stable, total) of ``rows`` by ``column``."""
    return int((rows[column] == 1.0).sum()), len(rows)


def equilibrium_networks_stable(table: pd.DataFrame, s: ClaimSettings) -> Claim:
    """λ-QRnet and u-QRnet: every model locally and Monte Carlo stable, at every size."""
    name, section = "equilibrium_networks_stable", "sec: numerical semi-global stability"
    statement = "every λ-QRnet and u-QRnet model is locally and Monte Carlo stable, at every size"
    sizes = complete_sizes(table, EQUILIBRIUM_NETWORKS, s.min_trials)
    if not sizes:
        return _undecided(name, section, statement, "no size with all λ-/u-QRnet trials")
    rows = _of(table, EQUILIBRIUM_NETWORKS, sizes)
    stable = _stable(rows)
    figures = {
        "sizes": sizes,
        "models": len(rows),
        "locally_stable": int((rows["locally_stable"] == 1.0).sum()),
        "mc_stable": int((rows["mc_stable"] == 1.0).sum()),
        "unstable": sorted(rows.loc[~stable, "name"].tolist()),
    }
    return Claim(name, section, statement, _verdict(bool(stable.all())), figures)


def qrnet_mostly_stable(table: pd.DataFrame, s: ClaimSettings) -> Claim:
    """QRnet: every model locally stable; Monte Carlo stable in all but about 2 of 50."""
    name, section = "qrnet_mostly_stable", "sec: numerical semi-global stability"
    statement = (
        "every QRnet model is locally stable, and all but about "
        f"{s.qrnet_paper_failures:g} of 50 are Monte Carlo stable (failures per 50 models "
        f"within {s.qrnet_failure_tolerance:g} of {s.qrnet_paper_failures:g})"
    )
    paper = f"about {s.qrnet_paper_failures:g} of 50 fail the Monte Carlo test"
    sizes = complete_sizes(table, ("qrnet",), s.min_trials)
    if not sizes:
        return _undecided(name, section, statement, "no size with all QRnet trials")
    rows = _of(table, ("qrnet",), sizes)
    local, total = _counts(rows, "locally_stable")
    mc, _ = _counts(rows, "mc_stable")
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
    ours = f"{total - mc} of {total} fail"
    return Claim(name, section, statement, _verdict(local == total and close), figures, paper, ours)


def qrnet_nonzero_steady_states(table: pd.DataFrame, s: ClaimSettings) -> Claim:
    """QRnet's steady states are non-zero: its worst final norms well above λ-/u-QRnet's."""
    name, section = "qrnet_nonzero_steady_states", "sec: numerical semi-global stability"
    statement = (
        "stable QRnet models settle at non-zero equilibria: their median worst final norm is "
        f"at least {s.well_above:g}× that of the stable λ-/u-QRnet models"
    )
    archs = ("qrnet", *EQUILIBRIUM_NETWORKS)
    sizes = complete_sizes(table, archs, s.min_trials)
    if not sizes:
        return _undecided(name, section, statement, "no size with all QRnet, λ-/u-QRnet trials")
    rows = _of(table, archs, sizes)
    rows = rows[_stable(rows)]
    qrnet = rows[rows["arch"] == "qrnet"]["worst_final_norm"]
    others = rows[rows["arch"] != "qrnet"]["worst_final_norm"]
    if qrnet.empty or others.empty:
        return _undecided(name, section, statement, "no stable models to compare")
    ratio = float(qrnet.median() / others.median())
    figures = {
        "sizes": sizes,
        "median_worst_final_norm_qrnet": float(qrnet.median()),
        "median_worst_final_norm_lambda_u_qrnet": float(others.median()),
        "ratio": ratio,
    }
    return Claim(name, section, statement, _verdict(ratio >= s.well_above), figures)


def equilibrium_networks_reach_zero(table: pd.DataFrame, s: ClaimSettings) -> Claim:
    """λ-/u-QRnet steady states are zero up to integration tolerance."""
    name, section = "equilibrium_networks_reach_zero", "sec: numerical semi-global stability"
    statement = (
        "the steady states of λ-/u-QRnet are zero up to integration tolerance: every worst "
        f"final norm at most {s.zero_factor:g}× LQR's"
    )
    sizes = complete_sizes(table, EQUILIBRIUM_NETWORKS, s.min_trials)
    lqr = _lqr(table, "worst_final_norm")
    if not sizes or lqr is None:
        missing = "no LQR run" if lqr is None else "no size with all λ-/u-QRnet trials"
        return _undecided(name, section, statement, missing)
    rows = _of(table, EQUILIBRIUM_NETWORKS, sizes)
    rows = rows[_stable(rows)]
    if rows.empty:
        return _undecided(name, section, statement, "no stable λ-/u-QRnet model")
    worst = float(rows["worst_final_norm"].max())
    figures = {"sizes": sizes, "max_worst_final_norm": worst, "lqr_worst_final_norm": lqr}
    return Claim(name, section, statement, _verdict(worst <= s.zero_factor * lqr), figures)


def plain_networks_need_data(table: pd.DataFrame, s: ClaimSettings) -> Claim:
    """V-NN and u-NN: the fractions locally and Monte Carlo stable rise with the data size."""
    name, section = "plain_networks_need_data", "sec: local stability"
    statement = (
        "V-NN and u-NN must be trained on more data before they are stable: for each, the "
        "fractions locally and Monte Carlo stable are higher at the largest size than at the "
        "smallest"
    )
    sizes = complete_sizes(table, PLAIN_NETWORKS, s.min_trials)
    if len(sizes) < 2:
        return _undecided(name, section, statement, "fewer than two sizes with all trials")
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
    return Claim(name, section, statement, _verdict(holds), figures)


def accurate_plain_networks_fail(table: pd.DataFrame, s: ClaimSettings) -> Claim:
    """Some accurate plain networks still fail the Monte Carlo test."""
    name, section = "accurate_plain_networks_fail", "sec: numerical semi-global stability"
    statement = (
        "some accurate plain networks still fail the Monte Carlo test: a V-NN or u-NN model "
        "locally stable and with a test error at most its architecture's median fails it"
    )
    sizes = complete_sizes(table, PLAIN_NETWORKS, s.min_trials)
    if not sizes:
        return _undecided(name, section, statement, "no size with all V-NN and u-NN trials")
    rows = _of(table, PLAIN_NETWORKS, sizes)
    median = rows.groupby("arch")[ERROR].transform("median")
    accurate = rows[(rows["locally_stable"] == 1.0) & (rows[ERROR] <= median)]
    failing = accurate[accurate["mc_stable"] != 1.0]
    figures = {
        "sizes": sizes,
        "accurate_locally_stable": len(accurate),
        "failing_monte_carlo": sorted(failing["name"].tolist()),
    }
    return Claim(name, section, statement, _verdict(len(failing) > 0), figures)


def _fisher(a: pd.DataFrame, b: pd.DataFrame, column: str, alternative: str) -> dict[str, Any]:
    (sa, na), (sb, nb) = _counts(a, column), _counts(b, column)
    _, p = stats.fisher_exact([[sa, na - sa], [sb, nb - sb]], alternative=alternative)
    return {"fractions": [sa / na, sb / nb], "p_value": float(p)}


def u_nn_as_unstable_as_v_nn(table: pd.DataFrame, s: ClaimSettings) -> Claim:
    """u-NN is as likely to be unstable as V-NN: the benefit comes from the LQR structure."""
    name, section = "u_nn_as_unstable_as_v_nn", "sec: numerical semi-global stability"
    statement = (
        "u-NN is as likely to be unstable as V-NN (the benefit comes from the LQR structure, "
        f"not from modelling u): Fisher's exact test finds no difference at {s.alpha:g}, "
        "locally or in the Monte Carlo test"
    )
    sizes = complete_sizes(table, PLAIN_NETWORKS, s.min_trials)
    if not sizes:
        return _undecided(name, section, statement, "no size with all V-NN and u-NN trials")
    u, v = (_of(table, (a,), sizes) for a in ("u_nn", "v_nn"))
    figures: dict[str, Any] = {"sizes": sizes}
    holds = True
    for test in ("locally_stable", "mc_stable"):
        figures[test] = _fisher(u, v, test, "two-sided")
        holds &= figures[test]["p_value"] >= s.alpha
    return Claim(name, section, statement, _verdict(holds), figures)


def sqrnet_no_more_reliable(table: pd.DataFrame, s: ClaimSettings) -> Claim:
    """sQRnet is no more reliable than a plain network (`sec: QRnet`)."""
    name, section = "sqrnet_no_more_reliable", "sec: QRnet"
    statement = (
        "sQRnet's closed loop is no better than a plain network's: its fraction Monte Carlo "
        f"stable is not higher than the more reliable plain network's (one-sided Fisher, "
        f"{s.alpha:g})"
    )
    archs = ("sqrnet", *PLAIN_NETWORKS)
    sizes = complete_sizes(table, archs, s.min_trials)
    if not sizes:
        return _undecided(name, section, statement, "no size with all sQRnet and plain trials")
    sqrnet = _of(table, ("sqrnet",), sizes)
    plain = max(
        (_of(table, (a,), sizes) for a in PLAIN_NETWORKS), key=lambda r: r["mc_stable"].mean()
    )
    test = _fisher(sqrnet, plain, "mc_stable", "greater")
    figures = {"sizes": sizes, "against": plain["arch"].iloc[0], **test}
    ours = _fractions_text(test["fractions"], ("sQRnet", str(figures["against"])))
    paper = "no better than a plain network"
    holds = test["p_value"] >= s.alpha
    return Claim(name, section, statement, _verdict(holds), figures, paper, ours)


def sqrnet_worse_than_qrnet(table: pd.DataFrame, s: ClaimSettings) -> Claim:
    """sQRnet is significantly worse than QRnet (`sec: QRnet`)."""
    name, section = "sqrnet_worse_than_qrnet", "sec: QRnet"
    statement = (
        "sQRnet's closed loop is significantly worse than QRnet's: its fraction Monte Carlo "
        f"stable is lower (one-sided Fisher, p < {s.alpha:g})"
    )
    sizes = complete_sizes(table, ("sqrnet", "qrnet"), s.min_trials)
    if not sizes:
        return _undecided(name, section, statement, "no size with all sQRnet and QRnet trials")
    sqrnet, qrnet = (_of(table, (a,), sizes) for a in ("sqrnet", "qrnet"))
    test = _fisher(sqrnet, qrnet, "mc_stable", "less")
    figures = {"sizes": sizes, **test}
    ours = _fractions_text(test["fractions"], ("sQRnet", "QRnet"))
    paper = "significantly worse than QRnet"
    holds = test["p_value"] < s.alpha
    return Claim(name, section, statement, _verdict(holds), figures, paper, ours)


def _fractions_text(fractions: Sequence[float], names: Sequence[str]) -> str:
    return ", ".join(
        f"{n} {f:.0%} Monte Carlo stable" for n, f in zip(names, fractions, strict=True)
    )


def _stable_trained(table: pd.DataFrame, s: ClaimSettings) -> tuple[pd.DataFrame, list[int]]:
    """The Monte Carlo-stable models of the paper's seven architectures, at the sizes where
    all seven are complete."""
    sizes = complete_sizes(table, PAPER_ARCHS, s.min_trials)
    rows = _of(table, PAPER_ARCHS, sizes)
    rows = rows[_stable(rows)].dropna(subset=["mean_percent_extra_cost", ERROR])
    return rows, sizes


def stable_networks_beat_lqr(table: pd.DataFrame, s: ClaimSettings) -> Claim:
    """Stable networks usually cost less than LQR."""
    name, section = "stable_networks_beat_lqr", "sec: numerical suboptimality"
    statement = (
        "stable networks usually perform better than LQR: more than half of them have a lower "
        "mean extra cost over the Monte Carlo set"
    )
    rows, sizes = _stable_trained(table, s)
    lqr = _lqr(table, "mean_percent_extra_cost")
    if not sizes or lqr is None or rows.empty:
        why = "no LQR run" if lqr is None else "no size with all trials, or no stable model"
        return _undecided(name, section, statement, why)
    fraction = float((rows["mean_percent_extra_cost"] < lqr).mean())
    figures = {
        "sizes": sizes,
        "stable_models": len(rows),
        "lqr_mean_percent_extra_cost": lqr,
        "median_mean_percent_extra_cost": float(rows["mean_percent_extra_cost"].median()),
        "fraction_cheaper_than_lqr": fraction,
    }
    return Claim(name, section, statement, _verdict(fraction > 0.5), figures)


def extra_cost_falls_with_error(table: pd.DataFrame, s: ClaimSettings) -> Claim:
    """The extra cost of stable networks falls with their test error (a rank correlation)."""
    name, section = "extra_cost_falls_with_error", "sec: numerical suboptimality"
    statement = (
        "higher test accuracy goes with better performance: Spearman's rank correlation of "
        f"test error and mean extra cost over the stable models is positive (p < {s.alpha:g})"
    )
    rows, sizes = _stable_trained(table, s)
    if not sizes or len(rows) < 3:
        return _undecided(name, section, statement, "fewer than three stable models")
    rho, p = stats.spearmanr(rows[ERROR], rows["mean_percent_extra_cost"])
    figures = {"sizes": sizes, "stable_models": len(rows), "rho": float(rho), "p_value": float(p)}
    return Claim(name, section, statement, _verdict(bool(rho > 0 and p < s.alpha)), figures)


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
        return _undecided(name, section, statement, "no size with all trials")
    per_size = {}
    for ntraj in sizes:
        value = _training_time(_of(table, VALUE_MODELS, [ntraj])).dropna()
        output = _training_time(_of(table, OUTPUT_MODELS, [ntraj])).dropna()
        if value.empty or output.empty:
            return _undecided(name, section, statement, f"no training times at {ntraj}")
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
    return Claim(name, section, statement, _verdict(holds), figures, paper, ours)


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
    rows = _of(table, archs, sizes)
    rows = rows[_stable(rows)].dropna(subset=["mean_percent_extra_cost"])
    plain_sizes = sorted(set(rows.loc[rows["arch"].isin(PLAIN_NETWORKS), "ntraj"]))
    rows = rows[rows["ntraj"].isin(plain_sizes)]
    structured = rows.loc[rows["arch"].isin(structured_archs), "mean_percent_extra_cost"]
    plain = rows.loc[rows["arch"].isin(PLAIN_NETWORKS), "mean_percent_extra_cost"]
    if len(structured) < 2 or len(plain) < 2:
        return _undecided(name, section, statement, "fewer than two stable models of a kind")
    p = float(stats.mannwhitneyu(structured, plain, alternative="greater").pvalue)
    figures = {
        "sizes": [int(n) for n in plain_sizes],
        "stable_models": [len(structured), len(plain)],
        "median_mean_percent_extra_cost": [float(structured.median()), float(plain.median())],
        "p_value": p,
    }
    ours = f"median extra cost {structured.median():.2f} % against {plain.median():.2f} %"
    paper = "stability improved without sacrificing optimality"
    return Claim(name, section, statement, _verdict(p >= s.alpha), figures, paper, ours)


def more_data_better_model(table: pd.DataFrame, s: ClaimSettings) -> Claim:
    """More data gives a more accurate model (`sec: numerical results`)."""
    name, section = "more_data_better_model", "sec: numerical results"
    statement = (
        "more data gives a better model: every architecture's test error falls with the "
        f"training-set size (Spearman, negative, p < {s.alpha:g})"
    )
    sizes = complete_sizes(table, PAPER_ARCHS, s.min_trials)
    if len(sizes) < 2:
        return _undecided(name, section, statement, "fewer than two complete sizes")
    per_arch = {}
    for arch in PAPER_ARCHS:
        rows = _of(table, (arch,), sizes).dropna(subset=[ERROR])
        rho, p = stats.spearmanr(rows["ntraj"], rows[ERROR])
        per_arch[arch] = {"rho": float(rho), "p_value": float(p)}
    holds = all(v["rho"] < 0 and v["p_value"] < s.alpha for v in per_arch.values())
    figures = {"sizes": sizes, "per_arch": per_arch}
    ours = "ρ " + ", ".join(f"{a} {v['rho']:.2f}" for a, v in per_arch.items())
    paper = "test error falls with more data (Figs. 3-4)"
    return Claim(name, section, statement, _verdict(holds), figures, paper, ours)


def jac_networks_match_lqr(table: pd.DataFrame, s: ClaimSettings) -> Claim:
    """(qrlab's extension) λ-/u-jac-QRnet linearise to LQR at ``x_f``: same eigenvalues."""
    name, section = "jac_networks_match_lqr", "qrlab extension (sec: new QRnet architecture)"
    statement = (
        "λ-jac-QRnet and u-jac-QRnet linearise to LQR at x_f: every model's most positive "
        f"closed-loop eigenvalue equals A - BK's (within {s.eigenvalue_tol:g}, relative)"
    )
    sizes = complete_sizes(table, JAC_NETWORKS, s.min_trials)
    lqr = _lqr(table, "max_real_eigenvalue")
    if not sizes or lqr is None:
        why = "no LQR run" if lqr is None else "no size with all jac-QRnet trials"
        return _undecided(name, section, statement, why)
    rows = _of(table, JAC_NETWORKS, sizes)
    deviation = float((rows["max_real_eigenvalue"] - lqr).abs().max() / abs(lqr))
    figures = {"sizes": sizes, "models": len(rows), "lqr": lqr, "max_relative_deviation": deviation}
    return Claim(name, section, statement, _verdict(deviation <= s.eigenvalue_tol), figures)


#: Every check, in the order of the report.
CHECKS: tuple[Callable[[pd.DataFrame, ClaimSettings], Claim], ...] = (
    equilibrium_networks_stable,
    qrnet_mostly_stable,
    qrnet_nonzero_steady_states,
    equilibrium_networks_reach_zero,
    plain_networks_need_data,
    accurate_plain_networks_fail,
    u_nn_as_unstable_as_v_nn,
    sqrnet_no_more_reliable,
    sqrnet_worse_than_qrnet,
    stable_networks_beat_lqr,
    extra_cost_falls_with_error,
    more_data_better_model,
    stability_without_sacrificing_optimality,
    output_models_train_faster,
    jac_networks_match_lqr,
)


def check_claims(table: pd.DataFrame, settings: ClaimSettings | None = None) -> list[Claim]:
    """Every claim of :data:`CHECKS` on ``table``."""
    settings = settings or ClaimSettings()
    return [check(table, settings) for check in CHECKS]


def _figure_text(value: Any) -> str:
    if isinstance(value, float):
        return "nan" if math.isnan(value) else f"{value:.4g}"
    if isinstance(value, dict):
        return ", ".join(f"{k}: {_figure_text(v)}" for k, v in value.items())
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_figure_text(v) for v in value) + "]"
    return str(value)


def claims_markdown(
    claims: Sequence[Claim], notes: Sequence[str] = (), source: str | None = None
) -> str:
    """The report: where its trials come from (``source``: :func:`code_note`), a table of
    verdicts, then each claim with its figures; ``notes`` (where the protocol departs from
    the paper's) after the table."""
    lines = ["# The paper's claims, checked", ""]
    if source:
        lines += [f"Trials: {source}.", ""]
    lines += ["| claim | where | the paper | ours | verdict |", "|---|---|---|---|---|"]
    lines += [
        f"| {c.name} | {c.section} | {c.paper} | {c.ours} | **{c.verdict.value}** |" for c in claims
    ]
    if notes:
        lines += ["", "## Where this protocol departs from the paper's", ""]
        lines += [f"- {n}" for n in notes]
    lines += ["", "## The claims and their figures", ""]
    for c in claims:
        lines += [f"### {c.name}: {c.verdict.value}", "", f"{c.statement} ({c.section}).", ""]
        lines += [f"- {k}: {_figure_text(v)}" for k, v in c.figures.items()]
        lines.append("")
    return "\n".join(lines)


def claims_json(claims: Sequence[Claim]) -> str:
    """The claims as JSON (NaN written as ``null``)."""

    def clean(value: Any) -> Any:
        if isinstance(value, float | np.floating):
            return None if math.isnan(value) else float(value)
        if isinstance(value, dict):
            return {k: clean(v) for k, v in value.items()}
        if isinstance(value, list | tuple):
            return [clean(v) for v in value]
        return value

    return json.dumps([clean(c.to_dict()) for c in claims], indent=2)


#: The authors' L-BFGS ``maxiter``: a safety cap, below which a cap is a departure.
SAFETY_CAP = 30_000
#: The paper's test set (`sec: burgers description`): 400 Burgers trajectories.
PAPER_TEST_POINTS = 66_060


def protocol_notes(table: pd.DataFrame) -> list[str]:
    """Where the protocol of ``table``'s trials departs from the paper's, from the table."""
    trained = table[table["arch"] != REFERENCE_ARCH]
    notes = []
    if "dtype" in trained and trained["dtype"].notna().any():
        dtypes = ", ".join(sorted(set(trained["dtype"].dropna())))
        notes.append(
            f"training precision: {dtypes} (every model is evaluated in float64; the "
            "authors' implementation trains in float32)"
        )
    if "max_iter" in trained and trained["max_iter"].notna().any():
        cap = int(trained["max_iter"].max())
        at_cap = int((trained["train_iterations"] >= trained["max_iter"]).sum())
        if cap < SAFETY_CAP:
            notes.append(
                f"L-BFGS stops after at most {cap} iterations ({at_cap} of {len(trained)} "
                "models stopped there); the paper's stops on the relative change of the loss, "
                "so the training times (output_models_train_faster) are those of capped runs, "
                "and a plain network that fails under the cap may pass when trained on to the "
                "loss rule (plain_networks_need_data, accurate_plain_networks_fail)"
            )
        else:
            notes.append(
                "L-BFGS stops on the relative change of the loss, as the paper's does: "
                f"{at_cap} of {len(trained)} models reached the safety cap of {cap} iterations"
            )
    burgers = "problem" in table and set(table["problem"]) == {"burgers"}
    if burgers and "n_test_points" in table and table["n_test_points"].notna().any():
        points = ", ".join(f"{int(p):,}" for p in sorted(set(table["n_test_points"].dropna())))
        notes.append(
            f"the test set's 400 trajectories have {points} points (the paper's: "
            f"{PAPER_TEST_POINTS:,}): the BVP solver's meshes differ"
        )
    return notes


def code_note(table: pd.DataFrame) -> str:
    """Which commits the trials of ``table`` come from, and how many from edited code
    (its ``code`` column: :func:`src.provenance.code_state`)."""
    commits = sorted({c[:12] for c in table["commit"].dropna()})
    shown = ", ".join(commits[:3]) + (f" and {len(commits) - 3} more" if len(commits) > 3 else "")
    states = table["code"].value_counts()
    parts = [
        f"{states[state]} {label}"
        for state, label in (
            ("settings", "with settings edited (their params say how)"),
            ("edited", "from edited code"),
            ("uncommitted", "from no known commit"),
        )
        if state in states
    ]
    source = f"commit{'s' if len(commits) != 1 else ''} {shown}" if commits else "no commit"
    if not parts:
        return f"{len(table)}, all from {source} with a clean tree"
    return f"{len(table)} from {source}, " + ", ".join(parts)
