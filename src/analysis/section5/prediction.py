"""Section 5 over a protocol's models: does the sufficient condition ``δ_N < δ⁺`` of
`lemma: ultimate boundedness` predict the Monte Carlo verdict?

For each radius ``r`` the problem's constants (:func:`bound_table`) come from the optimal
samples inside ``B_r`` (:mod:`src.analysis.section5.bound`); each model's ``δ_N(r)`` is its
largest control error over the test points inside ``B_r`` and ``δ_N(r) / δ⁺(r)`` its ratio
there. A model is *conclusive* where the ratio is below 1 at some radius (the smallest ratio
is the model's, :func:`model_row`): the lemma then bounds its closed loop for the initial
conditions ``‖x0 - x_f‖ < r sqrt(k1/k2)`` and `prop: ultimate bound probability` gives the
probability ``P`` that ``δ_N`` came within ``ε_N = δ⁺ - δ_N`` of the true ``δ``. The Monte
Carlo verdict is taken at the protocol's radius (1.2); the lemma speaks for a smaller ball, and
for ultimate boundedness, not convergence, so a conclusive model that fails the Monte Carlo
test is no contradiction, only a failed prediction.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from src.analysis.figures import arch_styles
from src.analysis.section5.bound import (
    UltimateBound,
    decrease_rates,
    running_minimum,
    ultimate_bound,
)
from src.analysis.section5.max_error import MaxErrorCurve, ultimate_bound_test
from src.analysis.section5.worst_case import WorstCase
from src.control import LQR
from src.data.dataset import Dataset
from src.evaluation.monte_carlo import STABILITY_THRESHOLD
from src.models.base import Controller
from src.problems.base import OptimalControlProblem


def bounds_at(
    problem: OptimalControlProblem,
    lqr: LQR,
    x: np.ndarray,
    u: np.ndarray,
    radii: Sequence[float],
) -> dict[float, UltimateBound]:
    """The lemma's constants on each ball ``B_r`` from the optimal samples ``(x, u)``."""
    return {float(r): ultimate_bound(problem, lqr, x, u, r) for r in radii}


def bound_table(bounds: Mapping[float, UltimateBound], theta: float) -> pd.DataFrame:
    """One row per radius: the constants, ``δ⁺`` and the radius the lemma covers."""
    rows = [
        {
            "radius": r,
            "n_samples": b.n_samples,
            "k1": b.k1,
            "k2": b.k2,
            "k3": b.k3,
            "k4": b.k4,
            "lipschitz_u": b.lipschitz_u,
            "theta": theta,
            "delta_plus": b.delta_plus(theta),
            "covered_radius": b.covered_radius,
        }
        for r, b in sorted(bounds.items())
    ]
    return pd.DataFrame(rows)


def k3_convergence(
    problem: OptimalControlProblem,
    lqr: LQR,
    x: np.ndarray,
    u: np.ndarray,
    radii: Sequence[float],
    rng: np.random.Generator,
    n_counts: int = 40,
) -> pd.DataFrame:
    """The estimate of ``k3`` on each ball from the first ``N`` samples of a random order,
    for ``N`` on a log grid: how far from converged the minimum of the rates is."""
    norms = problem.norm(x)
    rows = []
    for r in radii:
        inside = (norms <= r) & (norms > 1e-8)
        rates = rng.permutation(decrease_rates(problem, lqr, x[inside], u[inside]))
        counts = np.unique(np.geomspace(1, rates.size, n_counts).astype(int))
        for n, k3 in zip(counts, running_minimum(rates, counts), strict=True):
            rows.append({"radius": float(r), "n_samples": int(n), "k3": float(k3)})
    return pd.DataFrame(rows)


def control_errors(controller: Controller, test_set: Dataset, chunk: int = 16384) -> np.ndarray:
    """``g(x) = ‖û(x) - u*(x)‖₂`` at every test point (`eq: true control error`)."""
    x = np.asarray(test_set.x)
    u_hat = np.concatenate([controller.control(x[i : i + chunk]) for i in range(0, len(x), chunk)])
    return np.linalg.norm(u_hat - np.asarray(test_set.u), axis=1)


def model_row(
    errors: np.ndarray,
    norms: np.ndarray,
    bounds: Mapping[float, UltimateBound],
    theta: float,
) -> dict[str, Any]:
    """The figures of one model from its test errors and the test points' norms: ``δ_N(r)``
    and the ratio per radius, then at the radius of the smallest ratio ``δ_N``, ``δ⁺``, the
    ratio, ``ε_N``, ``F``, ``P`` and the ultimate bound ``B(δ_N)``."""
    row: dict[str, Any] = {}
    best: tuple[float, float] | None = None
    for r, b in sorted(bounds.items()):
        inside = norms <= r
        delta_n = float(errors[inside].max()) if inside.any() else float("nan")
        plus = b.delta_plus(theta)
        ratio = delta_n / plus if plus > 0 else float("inf")
        row[f"delta_n_r{r:g}"] = delta_n
        row[f"ratio_r{r:g}"] = ratio
        if np.isfinite(ratio) and (best is None or ratio < best[1]):
            best = (r, ratio)
    if best is None:  # δ⁺ = 0 at every radius: k3 ≤ 0, the lemma says nothing
        return {**row, "radius": float("nan"), "ratio": float("inf"), "conclusive": False}
    r = best[0]
    inside = norms <= r
    test = ultimate_bound_test(errors[inside], bounds[r].delta_plus(theta))
    return {
        **row,
        "radius": r,
        "delta_n": test.delta_n,
        "delta_plus": test.delta_plus,
        "n_points": test.n_points,
        "ratio": test.ratio,
        "conclusive": test.conclusive,
        "epsilon_n": test.epsilon_n,
        "exceedance": test.exceedance,
        "probability": test.probability,
        "ultimate_bound": bounds[r].bound(test.delta_n, theta) if test.conclusive else float("inf"),
        "covered_radius": bounds[r].covered_radius,
    }


def prediction_summary(table: pd.DataFrame) -> dict[str, Any]:
    """How the sufficient condition's verdict meets the Monte Carlo one: counts of the four
    cells, the fraction conclusive, per architecture too."""

    def cells(rows: pd.DataFrame) -> dict[str, Any]:
        conclusive = rows["conclusive"].astype(bool)
        stable = rows["mc_stable"].astype(float) > 0.5
        return {
            "models": len(rows),
            "conclusive": int(conclusive.sum()),
            "fraction_conclusive": float(conclusive.mean()) if len(rows) else float("nan"),
            "conclusive_stable": int((conclusive & stable).sum()),
            "conclusive_unstable": int((conclusive & ~stable).sum()),
            "inconclusive_stable": int((~conclusive & stable).sum()),
            "inconclusive_unstable": int((~conclusive & ~stable).sum()),
        }

    return {
        "all": cells(table),
        "by_arch": {arch: cells(rows) for arch, rows in table.groupby("arch", sort=False)},
    }


def prediction_figure(table: pd.DataFrame, title: str) -> Figure:
    """``δ_N / δ⁺`` (at each model's best radius) against the worst Monte Carlo final norm,
    one marker per model; the lemma's threshold (ratio 1) and the stability threshold."""
    fig = Figure(figsize=(6.5, 4.5), layout="constrained")
    ax = fig.add_subplot()
    finite = table[np.isfinite(table["ratio"].astype(float))]
    for arch, style in arch_styles(finite["arch"]).items():
        rows = finite[finite["arch"] == arch]
        ax.scatter(
            rows["ratio"],
            np.maximum(rows["worst_final_norm"].astype(float), 1e-16),
            marker=style["marker"],
            color=style["color"],
            label=style["label"],
            alpha=0.8,
            s=22,
        )
    ax.axvline(1.0, color="black", linestyle="--", linewidth=1, label="δ_N = δ⁺")
    ax.axhline(STABILITY_THRESHOLD, color="grey", linestyle=":", linewidth=1, label="failure")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("δ_N / δ⁺ (smallest over the radii)")
    ax.set_ylabel("worst Monte Carlo final norm")
    left = len(table) - len(finite)
    ax.set_title(title + (f" ({left} models with δ⁺ = 0 not shown)" if left else ""), fontsize=9)
    ax.legend(fontsize="small")
    return fig


def k3_figure(convergence: pd.DataFrame, title: str) -> Figure:
    """The estimate of ``k3`` against the number of optimal samples, one line per radius."""
    fig = Figure(figsize=(6.5, 4.5), layout="constrained")
    ax = fig.add_subplot()
    for r, rows in convergence.groupby("radius"):
        ax.plot(rows["n_samples"], rows["k3"], label=f"r = {r:g}")
    ax.axhline(0.0, color="black", linewidth=0.8)
    ax.set_xscale("log")
    ax.set_xlabel("optimal samples in the ball")
    ax.set_ylabel("k3 estimate (minimum decrease rate)")
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize="small")
    return fig


def convergence_figure(
    curves: Sequence[MaxErrorCurve], delta_plus: float, radius: float, title: str
) -> Figure:
    """``δ_N`` against ``N`` with its band, by points and by whole trajectories, and ``δ⁺``."""
    fig = Figure(figsize=(6.5, 4.5), layout="constrained")
    ax = fig.add_subplot()
    for i, curve in enumerate(curves):
        ax.plot(curve.counts, curve.median, color=f"C{i}", label=f"median, {curve.unit}")
        ax.fill_between(
            curve.counts,
            curve.low,
            curve.high,
            color=f"C{i}",
            alpha=0.25,
            label=f"{curve.level:.0%} band, {curve.unit}",
        )
    if delta_plus > 0:
        ax.axhline(delta_plus, color="black", linestyle="--", linewidth=1, label="δ⁺")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel(f"N (test points or trajectories inside ‖x - x_f‖ ≤ {radius:g})")
    ax.set_ylabel("δ_N")
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize="small")
    return fig


def search_figure(runs: Sequence[WorstCase], title: str) -> Figure:
    """The largest error found against the number of solves, by search (solid) and by
    sampling (dashed), one line per seed."""
    fig = Figure(figsize=(6.5, 4.5), layout="constrained")
    ax = fig.add_subplot()
    labelled = set()
    for run in runs:
        best = run.evaluations.running_best()
        label = run.method if run.method not in labelled else None
        labelled.add(run.method)
        style = {"search": ("C0", "-"), "sampling": ("C1", "--")}[run.method]
        ax.plot(np.arange(1, best.size + 1), best, color=style[0], linestyle=style[1], label=label)
    ax.set_xlabel("open-loop solves")
    ax.set_ylabel(f"largest error along optimal trajectories from ‖x0‖ = {runs[0].radius:g}")
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize="small")
    return fig
