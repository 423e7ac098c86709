"""The paper's figures (protocol §5) as matplotlib figures: Fig. 1 (a closed-loop
simulation, drawn by :func:`src.evaluation.pictures.closed_loop_figure`) and the result
figures 2–5, one marker per model.

Built on :class:`matplotlib.figure.Figure` directly (no pyplot state), so they can be made in
worker processes and tests without a display.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from src.analysis.aggregate import REFERENCE_ARCH
from src.files import atomic_write

#: Labels of the paper's architectures; others are shown by their registry name.
LABELS = {
    "lqr": "LQR",
    "v_nn": "V-NN",
    "qrnet": "QRnet",
    "sqrnet": "sQRnet",
    "lambda_nn": "λ-NN",
    "lambda_qrnet": "λ-QRnet",
    "lambda_jac_qrnet": "λ-jac-QRnet",
    "u_nn": "u-NN",
    "u_qrnet": "u-QRnet",
    "u_jac_qrnet": "u-jac-QRnet",
}
_MARKERS = "os^DvP*Xph<>"
ERROR_AXIS = "u_relative_mean_l2"
ERROR_LABEL = "relative mean ℓ² test error of u"


def arch_styles(archs) -> dict[str, dict]:
    """Colour, marker and label per architecture in the paper's order (others after, by
    name); an architecture keeps its style in every figure, whatever else is shown."""
    order = list(LABELS)
    others = sorted(set(archs) - set(order))
    styles = {}
    for arch in sorted(set(archs), key=lambda a: order.index(a) if a in order else len(order)):
        i = order.index(arch) if arch in order else len(order) + others.index(arch)
        styles[arch] = {
            "color": f"C{i % 10}",
            "marker": _MARKERS[i % len(_MARKERS)],
            "label": LABELS.get(arch, arch),
        }
    return styles


def _models(table: pd.DataFrame) -> pd.DataFrame:
    return table[table["arch"] != REFERENCE_ARCH]


def training_time_figure(stats: pd.DataFrame, clock: str = "train_seconds") -> Figure:
    """Fig. 2: training time per architecture and training-set size; bar = median over the
    trials, error bar = 25th–75th percentiles, triangles = min and max (``stats`` from
    ``trial_statistics(table, clock)``, ``clock`` the CPU or the wall seconds)."""
    stats = stats[stats["arch"] != REFERENCE_ARCH]
    styles = arch_styles(stats["arch"])
    archs = list(styles)
    sizes = sorted(stats["ntraj"].unique())
    fig = Figure(figsize=(8, 4.5), layout="constrained")
    ax = fig.add_subplot()
    width = 0.8 / max(len(archs), 1)
    for i, arch in enumerate(archs):
        s = stats[stats["arch"] == arch].set_index("ntraj").reindex(sizes)
        x = np.arange(len(sizes)) + (i - (len(archs) - 1) / 2) * width
        style = styles[arch]
        ax.bar(x, s["median"], width, color=style["color"], label=style["label"])
        ax.errorbar(
            x,
            s["median"],
            yerr=[s["median"] - s["q25"], s["q75"] - s["median"]],
            fmt="none",
            ecolor="black",
            capsize=2,
            linewidth=0.8,
        )
        ax.scatter(x, s["min"], marker="v", color="black", s=12, zorder=3)
        ax.scatter(x, s["max"], marker="^", color="black", s=12, zorder=3)
    ax.set_xticks(np.arange(len(sizes)), [str(n) for n in sizes])
    ax.set_xlabel("number of training trajectories")
    ax.set_ylabel("training CPU time [s]" if "cpu" in clock else "training time [s]")
    ax.set_yscale("log")
    ax.legend(fontsize="small", ncols=2)
    return fig


def _scatter(
    table: pd.DataFrame,
    value: str,
    ylabel: str,
    line: float | None,
    log_y: bool,
    line_label: str | None = None,
) -> Figure:
    models = _models(table)
    fig = Figure(figsize=(6.5, 4.5), layout="constrained")
    ax = fig.add_subplot()
    styles = arch_styles(models["arch"])
    for arch, style in styles.items():
        rows = models[models["arch"] == arch]
        ax.scatter(
            rows[ERROR_AXIS],
            rows[value],
            marker=style["marker"],
            color=style["color"],
            label=style["label"],
            alpha=0.8,
            s=22,
        )
    if line is not None and np.isfinite(line):
        ax.axhline(line, color="black", linestyle="--", linewidth=1, label=line_label)
    ax.set_xscale("log")
    if log_y:
        ax.set_yscale("log")
    ax.set_xlabel(ERROR_LABEL)
    ax.set_ylabel(ylabel)
    if styles or line_label:
        ax.legend(fontsize="small")
    return fig


def eigenvalue_figure(table: pd.DataFrame) -> Figure:
    """Fig. 3: real part of the most positive closed-loop eigenvalue at the equilibrium vs
    the relative test error; below the dashed line at 0 a model is locally stable."""
    return _scatter(
        table,
        "max_real_eigenvalue",
        "real part of the most positive closed-loop eigenvalue",
        0.0,
        False,
    )


def final_state_figure(table: pd.DataFrame, threshold: float = 1e-3) -> Figure:
    """Fig. 4: worst-case final state norm of the Monte Carlo simulations vs the relative
    test error (log y); the dashed line at ``threshold`` separates unstable from stable."""
    return _scatter(
        table, "worst_final_norm", "worst-case final state norm ‖x(t_f)‖", threshold, True
    )


def suboptimality_figure(table: pd.DataFrame) -> Figure:
    """Fig. 5, as the paper's two panels: the mean percent extra cost of the Monte Carlo
    stable models (log y) against the BVP data they were trained on (left: training
    trajectories, each architecture's markers a little apart) and against the relative test
    error (right: the correlation the paper reads off it); the dashed line is LQR's (the median
    over its runs)."""
    stable = _models(table[table["mc_stable"] == 1.0])
    lqr = table.loc[table["arch"] == REFERENCE_ARCH, "mean_percent_extra_cost"]
    line = float(lqr.median()) if len(lqr) else None
    fig = Figure(figsize=(11, 4.5), layout="constrained")
    by_data, by_error = fig.subplots(1, 2, sharey=True)
    styles = arch_styles(stable["arch"])
    spread = np.linspace(-0.12, 0.12, max(len(styles), 1))
    for (arch, style), offset in zip(styles.items(), spread, strict=True):
        rows = stable[stable["arch"] == arch]
        look = {"marker": style["marker"], "color": style["color"], "alpha": 0.8, "s": 22}
        by_data.scatter(
            rows["ntraj"] * 2.0**offset,
            rows["mean_percent_extra_cost"],
            label=style["label"],
            **look,
        )
        by_error.scatter(rows[ERROR_AXIS], rows["mean_percent_extra_cost"], **look)
    sizes = sorted(set(stable["ntraj"].dropna().astype(int)))
    by_data.set_xscale("log", base=2)
    if sizes:
        by_data.set_xticks(sizes, [str(n) for n in sizes])
        by_data.minorticks_off()
    by_data.set_xlabel("training trajectories (BVP solutions)")
    by_data.set_ylabel("mean percent extra cost, 100 (J - V) / V")
    by_error.set_xscale("log")
    by_error.set_xlabel(ERROR_LABEL)
    for ax in (by_data, by_error):
        ax.set_yscale("log")
        if line is not None and np.isfinite(line):
            ax.axhline(line, color="black", linestyle="--", linewidth=1, label="LQR")
    if styles or line is not None:
        by_data.legend(fontsize="small")
    return fig


#: The axis labels of the robustness margins (src/evaluation/robustness.py); a parameter's
#: margins (``margin_<parameter>_down``/``_up``) are labelled from their names.
MARGIN_LABELS = {
    "margin_delay": "delay margin τ (sampled loop)",
    "margin_period": "largest stable sampling period h",
    "margin_noise": "largest noise scale σ still ultimately bounded",
}


#: The problems' parameters as the paper writes them (others keep their names).
PARAMETER_SYMBOLS = {"mu": "μ", "nu": "ν", "beta": "β", "input_gain": "the actuator gain"}


def margin_label(column: str) -> str:
    """The axis label of a margin column."""
    if column in MARGIN_LABELS:
        return MARGIN_LABELS[column]
    name, direction = column.removeprefix("margin_").rsplit("_", 1)
    sign = "-" if direction == "down" else "+"
    return f"largest stable relative deviation of {PARAMETER_SYMBOLS.get(name, name)} ({sign})"


def margin_figures(table: pd.DataFrame) -> dict[str, Figure]:
    """One figure per robustness margin in ``table`` (``margin_*`` columns): the margin
    against the relative test error, one marker per model, LQR's margin (the median over its
    runs) dashed; ``{}`` when the trials have no margins."""
    figures = {}
    for column in sorted(c for c in table.columns if c.startswith("margin_")):
        if not np.isfinite(table[column].to_numpy(dtype=float)).any():
            continue
        lqr = table.loc[table["arch"] == REFERENCE_ARCH, column]
        line = float(lqr.median()) if len(lqr) else None
        figures[column] = _scatter(table, column, margin_label(column), line, False, "LQR")
    return figures


def missing_figure(title: str, reason: str) -> Figure:
    """A figure that says why it could not be drawn (a pipeline's output exists either way)."""
    fig = Figure(figsize=(7.0, 2.0))
    fig.text(0.5, 0.62, title, ha="center", fontsize=12)
    fig.text(0.5, 0.35, reason, ha="center", fontsize=9, wrap=True)
    return fig


def save_figure(fig: Figure, path: str | Path, dpi: int = 150) -> Path:
    """Write ``fig`` as a PNG, atomically."""
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=dpi)
    path = Path(path)
    atomic_write(path, lambda f: f.write(buffer.getvalue()))
    return path
