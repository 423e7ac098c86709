"""``python -m src.analysis.section5 experiment=paper_van_der_pol``: section 5 over an
experiment's models (:mod:`src.analysis.section5.prediction`).

Reads the experiment's trial records (``paths.records_dir``), its test set and the training
sets of its records from the dataset cache, and each trained model from ``paths.models_dir``
(by its model key) or else from its run's ``model`` artifact in the MLflow store. Writes
under ``out_dir`` (default ``experiments/<problem>/ultimate_bound``):

- ``delta_plus.csv``: per radius the lemma's constants ``k1 … k4``, ``L_u``, ``δ⁺`` and the
  radius it covers; ``k3_convergence.csv`` and ``fig_k3.png``: the estimate of ``k3`` against
  the number of optimal samples;
- ``prediction.csv``: per model ``δ_N(r)`` and ``δ_N(r) / δ⁺(r)`` per radius, at its best
  radius ``ε_N``, ``F``, ``P`` and the ultimate bound, beside its Monte Carlo verdict;
  ``prediction.json``: the four cells (conclusive or not × stable or not), per architecture;
  ``fig_prediction.png``: ``δ_N / δ⁺`` against the worst final norm;
- ``convergence/<trial>.png`` for the models of seed ``curve_seed``: ``δ_N`` against ``N``
  (points, and whole trajectories, resampled), at the radius of their best ratio;
- with ``search.budget`` solves (0: none), for the models of sizes ``search.sizes``, seed
  ``search.model_seed`` and architectures ``search.archs`` (null: all): ``search.csv``, the
  largest error found along optimal trajectories from the sphere by differential evolution
  and by sampling at the same budget, per seed, beside ``δ_N`` and ``δ⁺`` there, and whether
  the closed loop from the worst point found fails (:mod:`src.analysis.section5.worst_case`);
  ``search/<trial>.png``, the largest error against the solves. The solved trajectories are
  kept in the cache (``<problem>/worst_case/``).

The rows of ``prediction.csv`` and ``search.csv`` are written as each model is done, and a
model with rows made with the same settings keeps them: a rerun resumes where a stopped one
left off, and a model found neither on disk nor in the store keeps its rows (a fresh clone
re-aggregates from the committed tables); one with neither is reported as missing. A model
file is paired with a record only if it is the model the record judged: a retraining of the
same key (on another machine) is another model, reported as retrained and left out
(:func:`src.trial.model_store.is_recorded_model`). Where the store has the model's run, its
figures are logged there too: the metrics ``ultimate_bound/*`` and ``worst_case/*`` (not
columns of a results table, :data:`src.tracking.results.ANALYSIS_SEPARATOR`), the
convergence and search figures.
"""

from __future__ import annotations

import json
import logging
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from omegaconf import DictConfig

from src.analysis.figures import save_figure
from src.analysis.section5.inputs import (
    MaxErrorConfig,
    Section5Settings,
    earlier_rows,
    model_file,
    rows_of,
    test_set_of,
    trained_records,
)
from src.analysis.section5.max_error import max_error_curve
from src.analysis.section5.prediction import (
    bound_table,
    bounds_at,
    control_errors,
    convergence_figure,
    k3_convergence,
    k3_figure,
    model_row,
    prediction_figure,
    prediction_summary,
    search_figure,
)
from src.analysis.section5.worst_case import sample, solve_and_score
from src.analysis.section5.worst_case import search as worst_case_search
from src.cli import command
from src.config import check_paths, config_dict
from src.control import solve_lqr
from src.data.cache import DatasetCache, assemble
from src.data.dataset import DatasetSpec, save_dataset
from src.data.generate import SolvedTrajectory
from src.data.solver import make_solver, solver_settings_from_dict
from src.evaluation.monte_carlo import STABILITY_THRESHOLD
from src.files import atomic_write, check_folder, strict_json
from src.keys import digest
from src.models.io import load_controller_with_extra
from src.problems import problem_from_config
from src.settings import setting_error, top_level_settings
from src.simulation.closed_loop import ClosedLoop
from src.simulation.simulate import SimulationSettings, simulate
from src.tracking import TrackedRun, Tracker, tracking_from_config
from src.trial.model_store import is_recorded_model

log = logging.getLogger("src.analysis.section5")

#: The Monte Carlo columns of a record copied into the prediction table.
VERDICT = ("mc_stable", "worst_final_norm", "locally_stable", "u_relative_mean_l2")


def _lemma_constants(records, cache_dir: Path, settings: Section5Settings, out: Path):
    """The lemma's constants ``δ⁺(r)`` from every optimal sample of the experiment (its test
    set and its largest training set per seed), written with the estimate of ``k3`` against
    the number of samples: ``(problem, solver, lqr, test set, largest sizes, bounds, table)``."""
    named = test_set_of(records[0])
    problem = problem_from_config(named["problem"])
    solver = solver_settings_from_dict(named["solver"])
    lqr = solve_lqr(problem)

    def data_set(split: str, seed: int, ntraj: int):
        cache = DatasetCache(cache_dir, DatasetSpec(problem, split, seed, solver))
        return cache.get(ntraj, progress=False)[0]

    test_set = data_set("test", named["seed"], named["ntraj"])
    largest: dict[int, int] = {}
    for r in records:
        seed, ntraj = r["params"]["seed"], r["params"]["ntraj"]
        largest[seed] = max(largest.get(seed, 0), ntraj)
    samples = [test_set] + [data_set("train", s, n) for s, n in sorted(largest.items())]
    x = np.concatenate([d.x for d in samples])
    u = np.concatenate([d.u for d in samples])
    bounds = bounds_at(problem, lqr, x, u, settings.radii)
    table_of_bounds = bound_table(bounds, settings.theta)
    convergence = k3_convergence(problem, lqr, x, u, settings.radii, np.random.default_rng(0))
    _write_csv(table_of_bounds, out / "delta_plus.csv")
    _write_csv(convergence, out / "k3_convergence.csv")
    title = f"{problem.name}: {len(x):,} optimal samples (test set and training sets)"
    save_figure(k3_figure(convergence, title), out / "fig_k3.png")
    return problem, solver, lqr, test_set, largest, bounds, table_of_bounds


def _report(problem, table, searches, missing, retrained, theta, table_of_bounds, out) -> None:
    """The prediction table, its summary and figure, the search table, and what was left out."""
    if missing:
        log.warning("%d models found neither on disk nor in the store: %s", len(missing), missing)
    if retrained:
        log.warning(
            "%d model files are retrainings, not the models their records judged; left out: %s",
            len(retrained),
            retrained,
        )
    summary = {
        **prediction_summary(table),
        "missing": missing,
        "retrained": retrained,
        "theta": theta,
    }
    _write_csv(table, out / "prediction.csv")
    atomic_write(out / "prediction.json", lambda f: f.write(strict_json(summary).encode()))
    figure = prediction_figure(table, f"{problem.name}: {len(table)} models, θ = {theta:g}")
    save_figure(figure, out / "fig_prediction.png")
    if len(searches):
        _write_csv(searches, out / "search.csv")
        print(_search_summary(searches))
    with pd.option_context("display.width", 120):
        print(table_of_bounds.to_string(index=False, float_format=lambda v: f"{v:.4g}"))
    cells = summary["all"]
    print(
        f"{cells['models']} models: {cells['conclusive']} conclusive "
        f"({cells['conclusive_stable']} Monte Carlo stable, {cells['conclusive_unstable']} not); "
        f"{cells['inconclusive_stable']} inconclusive and stable, "
        f"{cells['inconclusive_unstable']} inconclusive and unstable → {out}"
    )


def check_config(cfg: DictConfig) -> tuple[MaxErrorConfig, dict[str, Path | None], Path, list]:
    """The settings checked (before Hydra makes the run's folder: ``conf/max_error.yaml``'s
    check callback), the folders read, the results folder and the records to analyse."""
    params = config_dict(cfg)
    settings = top_level_settings(MaxErrorConfig, params)
    paths = check_paths(params, {"cache_dir": False, "models_dir": False, "records_dir": False})
    if paths["records_dir"] is None:
        raise setting_error("paths.records_dir", "the records to analyse are needed")
    out = check_folder("out_dir", settings.out_dir)
    return settings, paths, out, trained_records(paths["records_dir"], settings.problem["name"])


def analyse(cfg: DictConfig) -> Path:
    """Write the tables and figures of section 5 for the experiment's models; return
    ``out_dir``."""
    settings, paths, out, records = check_config(cfg)
    tracking = tracking_from_config(cfg)
    path = tracking.sqlite_path
    tracker = None if path is not None and not path.exists() else Tracker(tracking, create=False)

    problem, solver, lqr, test_set, largest, bounds, table_of_bounds = _lemma_constants(
        records, paths["cache_dir"], settings, out
    )
    theta = settings.theta
    judged_by = {"radii": settings.radii, "theta": settings.theta}
    settings_key = digest({**judged_by, "test_set": test_set.metadata["key"], "samples": largest})
    search_key = digest({"model_rows": settings_key, **settings.search.method()})
    # a model's rows are written as they come and kept by a rerun with the same settings
    predicted = earlier_rows(out / "prediction.csv", settings_key)
    searched = earlier_rows(out / "search.csv", search_key)
    norms = problem.norm(test_set.x)
    records = sorted(records, key=lambda r: r["name"])
    keys, missing, retrained = [r["key"] for r in records], [], []
    with tempfile.TemporaryDirectory() as work:
        for i, record in enumerate(records):
            search = settings.search.searches(record)
            if record["key"] in predicted and (not search or record["key"] in searched):
                continue
            model_path = model_file(record, paths["models_dir"], tracker, Path(work))
            if model_path is None:
                missing.append(record["name"])
                continue
            arch = record["params"]["arch"]["name"]
            controller, extra = load_controller_with_extra(model_path, problem, arch)
            if not is_recorded_model(extra, record["training"]):
                retrained.append(record["name"])  # its verdict is another model's
                continue
            errors = control_errors(controller, test_set)
            row = _identity(record) | model_row(errors, norms, bounds, theta)
            run = _model_run(tracker, record)
            if search:
                context = (problem, lqr, solver, bounds, theta, paths["cache_dir"], out, run)
                found = _worst_case(record, controller, errors, norms, context, settings)
                searched[record["key"]] = [r | {"settings": search_key} for r in found]
                _write_csv(rows_of(searched, keys), out / "search.csv")
            if settings.curve_seed == record["params"]["seed"]:
                _curves(record, row, errors, norms, test_set.traj, bounds, theta, out, run)
            if run is not None:
                _log_to_run(run, row)
            predicted[record["key"]] = [row | {"settings": settings_key}]
            _write_csv(rows_of(predicted, keys), out / "prediction.csv")
            if (i + 1) % 20 == 0:
                log.info("%d of %d models", i + 1, len(records))
    _report(problem, rows_of(predicted, keys), rows_of(searched, keys), missing, retrained,
            theta, table_of_bounds, out)  # fmt: skip
    return out


def _identity(record: Mapping[str, Any]) -> dict[str, Any]:
    p, m = record["params"], record["metrics"]
    return {
        "name": record["name"],
        "key": record["key"],
        "run_id": record.get("run_id"),
        "arch": p["arch"]["name"],
        "ntraj": p["ntraj"],
        "seed": p["seed"],
        **{k: m.get(k) for k in VERDICT},
    }


def _model_run(tracker: Tracker | None, record: Mapping[str, Any]) -> TrackedRun | None:
    """The run of ``record``'s trial in the store, to log the analysis there; ``None`` where
    there is no store or the record's run is not in it (the record came from another one)."""
    if tracker is None or not record.get("run_id"):
        return None
    run = tracker.attach(record["run_id"])
    if run is None:
        log.info("%s: its run is not in this store, nothing logged there", record["name"])
    return run


def _curves(record, row, errors, norms, traj, bounds, theta, out, run) -> None:
    """The δ_N-against-N figure of one model at its best radius (the largest where none)."""
    radius = row["radius"] if np.isfinite(row["radius"]) else max(bounds)
    inside = norms <= radius
    rng = np.random.default_rng(0)
    n_points = int(inside.sum())
    n_traj = int(np.unique(traj[inside]).size)
    curves = [
        max_error_curve(errors[inside], _log_grid(n_points), rng),
        max_error_curve(errors[inside], _log_grid(n_traj), rng, groups=traj[inside]),
    ]
    figure = convergence_figure(
        curves, bounds[radius].delta_plus(theta), radius, f"{record['name']}: δ_N by subsampling"
    )
    save_figure(figure, out / "convergence" / f"{record['name']}.png")
    if run is not None:
        run.log_figure(figure, "ultimate_bound/convergence.png")


def _worst_case(record, controller, errors, norms, context, settings) -> list[dict[str, Any]]:
    """Search and sampling at equal budget, each seed, on the sphere of ``search.radius``
    (the records' Monte Carlo radius where null): the largest error along the optimal
    trajectories inside the ball, against ``δ_N`` there and ``δ⁺``; the closed loop from the
    worst initial condition found; the solved trajectories kept as a set in the cache."""
    problem, lqr, solver, bounds, theta, cache_dir, out, model_run = context
    search = settings.search
    p = record["params"]
    radius = search.radius or float(p["eval"]["mc_radius"])

    def inside_error(trajectory) -> float:
        inside = problem.norm(trajectory.x) <= radius
        u_hat = controller.control(trajectory.x[inside])
        return float(np.linalg.norm(u_hat - trajectory.u[inside], axis=1).max())

    objective = solve_and_score(make_solver(problem, lqr, solver), inside_error)
    delta_plus = _delta_plus_at(bounds, radius, theta)
    inside = norms <= radius
    delta_n = float(errors[inside].max()) if inside.any() else float("nan")
    simulation_settings = SimulationSettings(**p["eval"]["simulation"])
    closed_loop = ClosedLoop.feedback(problem, controller)
    runs, rows = [], []
    for seed in search.seeds:
        for method in (worst_case_search, sample):
            run = method(problem, objective, radius, search.budget, seed)
            runs.append(run)
            largest, x0 = run.evaluations.best
            final = simulate(closed_loop, x0[None, :], simulation_settings)
            _keep(run, problem, cache_dir, record, seed)
            rows.append(
                {
                    "name": record["name"],
                    "key": record["key"],
                    "arch": p["arch"]["name"],
                    "ntraj": p["ntraj"],
                    "search_seed": seed,
                    "method": run.method,
                    "radius": radius,
                    "budget": run.budget,
                    "failures": run.evaluations.failures,
                    "largest": largest,
                    "delta_n": delta_n,
                    "delta_plus": delta_plus,
                    "final_norm": float(final.final_norm[0]),
                    "destabilised": bool(final.final_norm[0] >= STABILITY_THRESHOLD),
                    "x0": json.dumps([float(v) for v in x0]),
                }
            )
    title = f"{record['name']}: search against sampling, {search.budget} solves each"
    figure = search_figure(runs, title)
    save_figure(figure, out / "search" / f"{record['name']}.png")
    if model_run is not None:
        found = pd.DataFrame(rows).groupby("method")["largest"].median()
        model_run.log_metrics({f"worst_case/{method}_largest": v for method, v in found.items()})
        model_run.log_figure(figure, "worst_case/search.png")
    return rows


def _delta_plus_at(bounds, radius: float, theta: float) -> float:
    """``δ⁺`` at ``radius`` where it is one of the radii (NaN otherwise)."""
    b = bounds.get(float(radius))
    return b.delta_plus(theta) if b is not None else float("nan")


def _keep(run, problem, cache_dir: Path, record, seed: int) -> Path:
    """The trajectories a search or sampling solved, as a set of the cache (new data)."""
    solved = [
        SolvedTrajectory(i, t.x[0], t, 0, float(t.info.get("seconds", 0.0)), [])
        for i, t in enumerate(run.evaluations.trajectories)
    ]
    folder = Path(cache_dir) / problem.name / "worst_case" / f"{record['name']}-{record['key']}"
    path = folder / f"{run.method}-seed{seed}-r{run.radius:g}-budget{run.budget}.npz"
    if solved:
        save_dataset(path, assemble(problem, solved))
    return path


def _search_summary(table: pd.DataFrame) -> str:
    """Per model: the median over seeds of the largest error found by each method."""
    medians = table.pivot_table(index="name", columns="method", values="largest", aggfunc="median")
    destabilised = table.groupby("name")["destabilised"].any()
    lines = ["largest error found (median over seeds): search | sampling | a destabilising x0"]
    for name, row in medians.iterrows():
        lines.append(
            f"  {name}: {row.get('search', np.nan):.4g} | {row.get('sampling', np.nan):.4g}"
            f" | {'yes' if destabilised[name] else 'no'}"
        )
    return "\n".join(lines)


def _log_grid(n: int) -> np.ndarray:
    return np.unique(np.geomspace(1, n, 30).astype(int))


def _log_to_run(run: TrackedRun, row: Mapping[str, Any]) -> None:
    names = ("delta_n", "delta_plus", "ratio", "epsilon_n", "probability", "radius")
    metrics = {f"ultimate_bound/{k}": float(row[k]) for k in names if k in row}
    metrics["ultimate_bound/conclusive"] = float(bool(row["conclusive"]))
    run.log_metrics(metrics)


def _write_csv(table: pd.DataFrame, path: Path) -> None:
    data = table.to_csv(index=False).encode()
    atomic_write(path, lambda f: f.write(data))


main = command("max_error")(analyse)

if __name__ == "__main__":
    main()
