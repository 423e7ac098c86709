"""``python -m src.analysis problem=burgers [out_dir=experiments/burgers]``: tables and figures.

Reads the finished trials of the ``problem`` group's problem from the MLflow store of the
``tracking`` group and writes, under ``out_dir``: ``results.csv`` (one row per trial),
``training_time.csv`` (the ten-trial statistics of Fig. 2), ``summary.csv`` (per
architecture and size) and the PNGs ``fig1_closed_loop`` (the least stable model from its
worst Monte Carlo initial condition, replayed), ``fig2_training_time``, ``fig3_eigenvalues``,
``fig4_final_state``, ``fig5_suboptimality``.
"""

from __future__ import annotations

import logging
from pathlib import Path

import hydra
import pandas as pd
from omegaconf import DictConfig

from src.analysis import (
    architecture_summary,
    closed_loop_figure,
    eigenvalue_figure,
    final_state_figure,
    save_figure,
    suboptimality_figure,
    training_time_figure,
    trial_statistics,
)
from src.analysis.closed_loop import least_stable_run, replay
from src.config import check_folder, config_dict, exit_invalid, hydra_cli
from src.files import atomic_write
from src.problems import PROBLEMS
from src.settings import SettingsError, check_known, setting_error
from src.tracking import Tracker, results_table, tracking_from_config

log = logging.getLogger("src.analysis")


def _write_csv(table: pd.DataFrame, path: Path) -> None:
    text = table.to_csv(index=False).encode()
    atomic_write(path, lambda f: f.write(text))


#: The settings of ``conf/analysis.yaml``.
SETTINGS = ("problem", "tracking", "out_dir")


def analyse(cfg: DictConfig) -> Path:
    """Write the tables and figures of the finished trials of ``cfg.problem``; return
    ``out_dir``. Reads the store only: a missing store or experiment is an error, never
    created."""
    params = config_dict(cfg)
    check_known(params, SETTINGS, "top-level")
    problem = params["problem"].get("name")
    if problem not in PROBLEMS:
        raise setting_error("problem.name", f"unknown problem {problem!r}")
    out = check_folder("out_dir", params["out_dir"])
    tracking = tracking_from_config(cfg)
    tracker = Tracker(tracking, create=False)
    table = results_table(tracker)
    if not table.empty:
        table = table[table["problem"] == problem]
    if table.empty:
        raise SettingsError(f"problem: no finished trials of {problem!r} in {tracking.uri}")
    stats = trial_statistics(table, "train_seconds")
    summary = architecture_summary(table)
    _write_csv(table, out / "results.csv")
    _write_csv(stats, out / "training_time.csv")
    _write_csv(summary, out / "summary.csv")
    save_figure(training_time_figure(stats), out / "fig2_training_time.png")
    save_figure(eigenvalue_figure(table), out / "fig3_eigenvalues.png")
    save_figure(final_state_figure(table), out / "fig4_final_state.png")
    save_figure(suboptimality_figure(table), out / "fig5_suboptimality.png")
    try:
        example = replay(tracker, least_stable_run(table)["run_id"])
    except ValueError as exc:
        log.warning("no Fig. 1: %s", exc)
        (out / "fig1_closed_loop.png").unlink(missing_ok=True)  # not an older run's
    else:
        trajectory = example.trajectory
        status = {"converged": "steady state"}.get(example.status, example.status)
        title = (
            f"{example.name}, Monte Carlo IC {example.index} ({status}, "
            f"final norm {float(example.problem.norm(trajectory.x[-1])[0]):.2e})"
        )
        nodes = getattr(example.problem, "xi", None)
        figure = closed_loop_figure(trajectory.t, trajectory.x, trajectory.u, nodes, title)
        save_figure(figure, out / "fig1_closed_loop.png")
    with pd.option_context("display.width", 120, "display.max_columns", 20):
        print(summary.to_string(index=False, float_format=lambda v: f"{v:.4g}"))
    print(f"{len(table)} trials → {out}")
    return out


@hydra.main(config_path="../../conf", config_name="analysis", version_base="1.3")
def main(cfg: DictConfig) -> None:
    try:
        analyse(cfg)
    except SettingsError as exc:
        exit_invalid(exc)


if __name__ == "__main__":
    hydra_cli(main)
