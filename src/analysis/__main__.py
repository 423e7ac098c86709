"""``python -m src.analysis problem=burgers [out_dir=experiments/burgers]``: tables and figures.

Reads the finished trials of the ``problem`` group's problem from the trial records under
``paths.records_dir`` (default ``<out_dir>/trials``) and the MLflow store of the ``tracking`` group
(a store that does not exist is skipped where there are records) and writes, under
``out_dir``: ``results.csv`` (one row per trial), ``training_time.csv`` (the ten-trial
statistics of Fig. 2), ``summary.csv`` (per architecture and size), ``metrics.json`` (its
headline numbers, for ``dvc metrics``), the claims report ``claims.md`` / ``claims.json``
(:mod:`src.analysis.claims`) and the PNGs ``fig1_closed_loop`` (the least stable model from
its worst Monte Carlo initial condition, replayed; its model kept in ``fig1/``),
``fig2_training_time``, ``fig3_eigenvalues``, ``fig4_final_state``, ``fig5_suboptimality``;
where trials have robustness margins, ``margins.csv`` / ``margins.md`` (per architecture and
size) and a ``fig_margin_<name>`` per margin.

Where the store exists, all of it is logged there too, as an *analysis* run of the experiment
(tag ``qrlab.kind = analysis``) with the headline numbers as its metrics.
"""

from __future__ import annotations

import logging
import sys
import tempfile
from pathlib import Path

import pandas as pd
from omegaconf import DictConfig

from src.analysis import (
    architecture_summary,
    closed_loop_figure,
    dvc_metrics,
    eigenvalue_figure,
    final_state_figure,
    headline_metrics,
    margin_figures,
    margin_markdown,
    margin_summary,
    missing_figure,
    save_figure,
    suboptimality_figure,
    training_clock,
    training_time_figure,
    trial_statistics,
)
from src.analysis.claims import (
    check_claims,
    claims_json,
    claims_markdown,
    code_note,
    protocol_notes,
)
from src.analysis.fig1 import example_run, example_source, keep_model, replay
from src.cli import command
from src.config import check_paths, config_dict
from src.files import atomic_write, check_folder, strict_json
from src.models import ARCHITECTURES
from src.problems import PROBLEMS
from src.schema import AnalysisConfig
from src.settings import SettingsError, setting_error, top_level_settings
from src.simulation.events import Status
from src.tracking import Tracker, TrackingSettings, flatten, tracking_from_config
from src.tracking.records import readable_records
from src.tracking.results import trials_table
from src.tracking.tags import COMMAND_TAG, KIND_TAG

log = logging.getLogger("src.analysis")


def _write_text(text: str, path: Path) -> None:
    data = text.encode()
    atomic_write(path, lambda f: f.write(data))


def _store(tracking: TrackingSettings, records_dir: Path | None) -> Tracker | None:
    """The store to read, or ``None`` where there is none but records to read instead (a
    fresh clone with committed records). Never created: a missing store is otherwise an
    error."""
    path = tracking.sqlite_path
    if (
        path is not None
        and not path.exists()
        and records_dir is not None
        and any(records_dir.glob("*.json"))
    ):
        return None
    return Tracker(tracking, create=False)


def problem_trials(table: pd.DataFrame, problem: str) -> pd.DataFrame:
    """The rows of ``problem``, without the margins only other problems have (a store or
    folder shared by problems holds their parameters' margins, ``margin_nu_down`` …)."""
    table = table[table["problem"] == problem]
    others = [c for c in table if c.startswith("margin_") and table[c].isna().all()]
    return table.drop(columns=others)


def check_one_protocol(table: pd.DataFrame) -> None:
    """A ``SettingsError`` unless ``table`` holds at most one trial per architecture, size and
    seed: two (another study's runs in the store, records of another iteration cap) would be
    counted twice by every figure and claim."""
    keys = table.groupby(["arch", "ntraj", "seed"])["key"].nunique()
    doubled = keys[keys > 1]
    if len(doubled):
        arch, ntraj, seed = doubled.index[0]
        raise SettingsError(
            f"tracking.experiment: {len(doubled)} trials (architecture, size, seed) have more "
            f"than one key, {arch} at {ntraj} trajectories seed {seed} the first: the store "
            "or the records mix protocols; keep another study's runs in an experiment and a "
            "records folder of their own (tracking.experiment, paths.records_dir)"
        )


def check_committed_code(table: pd.DataFrame, allowed: bool) -> None:
    """A ``SettingsError`` unless every trial of ``table`` was computed from committed code
    (``code`` clean, or only settings edited: :func:`src.provenance.code_state`), or
    ``allowed`` (a development aggregation; its claims report counts the trials that were
    not): the results in ``experiments/`` come from a commit anyone can check out."""
    edited = table[table["code"].isin(["edited", "uncommitted"])]
    if allowed or edited.empty:
        return
    first = edited.iloc[0]
    where = f"{first['commit'][:12]} with edits" if first["code"] == "edited" else "no commit"
    raise SettingsError(
        f"allow_edited_code: {len(edited)} of {len(table)} trials were computed from edited "
        f"or uncommitted code, {first['name']} the first ({where}); rerun them from a commit, "
        "or set allow_edited_code=true for a development aggregation (its report says so)"
    )


def check_config(cfg: DictConfig) -> tuple[AnalysisConfig, Path, Path | None, Tracker | None]:
    """The settings checked (before Hydra makes the run's folder: ``conf/analysis.yaml``'s
    check callback), the results folder, the records folder and the store to read."""
    params = config_dict(cfg)
    top = top_level_settings(AnalysisConfig, params)
    if top.problem.get("name") not in PROBLEMS:
        raise setting_error("problem.name", f"unknown problem {top.problem.get('name')!r}")
    out = check_folder("out_dir", top.out_dir)
    records_dir = check_paths(params, {"records_dir": False})["records_dir"]
    if records_dir is not None:
        readable_records(records_dir)
    return top, out, records_dir, _store(tracking_from_config(cfg), records_dir)


def analyse(cfg: DictConfig) -> Path:
    """Write the tables, figures and claims report of the finished trials of
    ``cfg.problem`` (its records and its runs in the store); return ``out_dir``."""
    top, out, records_dir, tracker = check_config(cfg)
    problem, tracking = top.problem["name"], tracking_from_config(cfg)
    table = trials_table(tracker, records_dir)
    if not table.empty:
        table = problem_trials(table, problem)
    if table.empty:
        where = " and ".join(
            str(w) for w in (records_dir, tracker and tracking.uri) if w is not None
        )
        raise SettingsError(f"problem: no finished trials of {problem!r} in {where}")
    check_one_protocol(table)
    check_committed_code(table, top.allow_edited_code)
    clock = training_clock(table)
    stats = trial_statistics(table, clock) if clock else pd.DataFrame()
    summary = architecture_summary(table)
    claims = check_claims(table, top.claims)
    _write_text(table.to_csv(index=False), out / "results.csv")
    _write_text(stats.to_csv(index=False), out / "training_time.csv")
    _write_text(summary.to_csv(index=False), out / "summary.csv")
    report = claims_markdown(claims, protocol_notes(table), code_note(table))
    _write_text(report, out / "claims.md")
    _write_text(claims_json(claims), out / "claims.json")
    verdicts = [c.verdict.name.lower() for c in claims]
    headline = headline_metrics(summary, verdicts)
    _write_text(strict_json(headline), out / "metrics.json")
    _write_metrics_folder(dvc_metrics(summary, verdicts, list(ARCHITECTURES)), out / "metrics")
    fig2 = (
        training_time_figure(stats, clock)
        if clock
        else missing_figure("Fig. 2: no training times", "every model was reused, not trained")
    )
    save_figure(fig2, out / "fig2_training_time.png")
    save_figure(eigenvalue_figure(table), out / "fig3_eigenvalues.png")
    save_figure(final_state_figure(table), out / "fig4_final_state.png")
    save_figure(suboptimality_figure(table), out / "fig5_suboptimality.png")
    margins = margin_summary(table)
    if not margins.empty:  # trials with robustness margins: a table and a figure per margin
        _write_text(margins.to_csv(index=False), out / "margins.csv")
        _write_text(_margins_page(problem, margins), out / "margins.md")
    for column, figure in margin_figures(table).items():
        save_figure(figure, out / f"fig_{column}.png")
    _closed_loop_figure(table, tracker, records_dir, out)
    if tracker is not None:
        _log_analysis_run(tracker, problem, out, headline)
    with pd.option_context("display.width", 120, "display.max_columns", 20):
        print(summary.to_string(index=False, float_format=lambda v: f"{v:.4g}"))
    for claim in claims:
        print(f"{claim.verdict.value:>17}  {claim.name}")
    print(f"{len(table)} trials → {out}")
    return out


def _write_metrics_folder(files: dict[str, dict], folder: Path) -> None:
    """``folder`` holding exactly ``files`` (an architecture no longer aggregated leaves no
    row behind)."""
    folder.mkdir(parents=True, exist_ok=True)
    for stale in set(p.name for p in folder.glob("*.json")) - set(files):
        (folder / stale).unlink()
    for name, data in files.items():
        _write_text(strict_json(data), folder / name)


#: What the analysis run logs of ``out_dir`` (its tables, figures, claims and Fig. 1's model).
OUTPUTS = ("*.csv", "*.json", "*.md", "*.png")


def _margins_page(problem: str, margins: pd.DataFrame) -> str:
    """``margins.md``: the margins table with what its cells are."""
    return (
        f"# Robustness margins: {problem}\n\n"
        "Per model and training-set size, the median [min, max] over the Monte Carlo stable "
        "trials of each margin (`src/evaluation/robustness.py`; `_down`/`_up`: the relative "
        "deviation of a parameter each way), the linear delay margin at the closed-loop "
        "equilibrium, the median stabilisation time and the margins' seconds. A margin at its "
        "search's upper end means at least that. Every value is in `results.csv`.\n\n"
        + margin_markdown(margins)
    )


def _log_analysis_run(tracker: Tracker, problem: str, out: Path, headline: dict) -> None:
    """Log the outputs under ``out`` as an analysis run of ``problem``; its metrics are the
    headline numbers (``<arch>.n<size>.<column>``)."""
    tags = {KIND_TAG: "analysis", "problem": problem, COMMAND_TAG: " ".join(sys.argv)}
    with tracker.start(None, f"analysis-{problem}", tags) as run:
        numbers = {k: v for k, v in flatten(headline).items() if v is not None}
        run.log_metrics(numbers)
        for pattern in OUTPUTS:
            for path in sorted(out.glob(pattern)):
                run.log_artifact(path)
        if (out / "fig1").is_dir():
            run.log_artifacts(out / "fig1", "fig1")
    log.info("analysis logged as run %s in %s", run.run_id, tracker.settings.uri)


def _closed_loop_figure(
    table: pd.DataFrame, tracker: Tracker | None, records_dir: Path | None, out: Path
) -> None:
    """Fig. 1: the example model (:func:`src.analysis.fig1.example_run`) replayed
    beside the optimal open-loop trajectory; its model kept under ``out/fig1``."""
    kept_dir = out / "fig1"
    try:
        with tempfile.TemporaryDirectory() as work:
            source = example_source(example_run(table), tracker, records_dir, kept_dir, work)
            example = replay(source)
            keep_model(source, kept_dir)
    except ValueError as exc:
        log.warning("no Fig. 1: %s", exc)
        figure = missing_figure("Fig. 1: no closed-loop example", str(exc))
        save_figure(figure, out / "fig1_closed_loop.png")  # not an older run's
        return
    trajectory, problem = example.trajectory, example.problem
    status = {Status.CONVERGED: "steady state"}.get(example.status, example.status)
    title = (
        f"{example.name}, Monte Carlo IC {example.index} ({status}, "
        f"final norm {float(problem.norm(trajectory.x[-1])[0]):.2e})"
    )
    optimal = example.optimal
    figure = closed_loop_figure(
        trajectory.t,
        trajectory.x,
        trajectory.u,
        getattr(problem, "xi", None),
        title,
        problem.state_names,
        optimal=None if optimal is None else (optimal.t, optimal.x, optimal.u),
        norm=problem.norm,
    )
    save_figure(figure, out / "fig1_closed_loop.png")


main = command("analysis")(analyse)

if __name__ == "__main__":
    main()
