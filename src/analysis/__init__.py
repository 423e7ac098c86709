"""Aggregation over trials and the paper's figures (`sec: numerical results`), from the
results table of the finished runs (:func:`src.tracking.results_table`)."""

from src.analysis.aggregate import (
    architecture_summary,
    dvc_metrics,
    headline_metrics,
    margin_markdown,
    margin_summary,
    training_clock,
    trial_statistics,
)
from src.analysis.figures import (
    eigenvalue_figure,
    final_state_figure,
    margin_figures,
    missing_figure,
    save_figure,
    suboptimality_figure,
    training_time_figure,
)
from src.evaluation.pictures import closed_loop_figure

__all__ = [
    "architecture_summary",
    "closed_loop_figure",
    "dvc_metrics",
    "eigenvalue_figure",
    "final_state_figure",
    "headline_metrics",
    "margin_figures",
    "margin_markdown",
    "margin_summary",
    "missing_figure",
    "save_figure",
    "suboptimality_figure",
    "training_clock",
    "training_time_figure",
    "trial_statistics",
]
