"""Section 5 over a protocol's models (src/analysis/section5/prediction.py and its CLI,
src/analysis/section5/__main__.py): the per-model figures against direct computation, and the
command on real trials."""

import json
import os
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest
import torch
from conftest import small_trial_spec

from src.analysis.section5.bound import UltimateBound
from src.analysis.section5.inputs import check_settings
from src.analysis.section5.prediction import model_row, prediction_summary
from src.data.cache import fetch
from src.data.dataset import DatasetSpec, load_dataset
from src.data.indirect import IndirectSettings
from src.models.io import load_controller, load_controller_with_extra, save_controller
from src.problems import make_problem
from src.settings import SettingsError
from src.tracking import Tracker, TrackingSettings
from src.tracking.results import results_table
from src.trial import TrialRuntime, run_trial
from src.trial.model_store import is_recorded_model


def _bound(radius: float, k3: float) -> UltimateBound:
    """Constants with δ⁺(θ = 0.5) = k3 r / 4 (k1 = k2 = 1, k4 = 2, L_u = 1)."""
    return UltimateBound(radius, 1.0, 1.0, k3, 2.0, 1.0, 100, np.zeros(2))


def test_a_model_is_judged_at_the_radius_of_its_smallest_ratio(rng):
    norms = rng.uniform(0.0, 1.0, 5000)
    errors = 0.01 * norms**2 + 0.001 * rng.uniform(size=norms.size)
    bounds = {0.5: _bound(0.5, 1.0), 1.0: _bound(1.0, 0.02)}
    row = model_row(errors, norms, bounds, theta=0.5)
    for r, b in bounds.items():
        delta_n = errors[norms <= r].max()
        assert row[f"delta_n_r{r:g}"] == delta_n
        assert row[f"ratio_r{r:g}"] == pytest.approx(delta_n / (b.k3 * r / 4), rel=1e-12)
    # δ_N(0.5) ≈ 0.0035 < δ⁺(0.5) = 0.125; δ_N(1) ≈ 0.011 > δ⁺(1) = 0.005
    assert row["radius"] == 0.5 and row["conclusive"]
    inside = errors[norms <= 0.5]
    epsilon = 0.125 - inside.max()
    assert row["epsilon_n"] == pytest.approx(epsilon, rel=1e-12)
    f = np.mean(inside.max() - inside > epsilon)
    assert row["probability"] == pytest.approx(1.0 - f**inside.size, rel=1e-12)
    assert row["n_points"] == inside.size
    assert row["ultimate_bound"] == pytest.approx(2.0 / 0.5 * inside.max(), rel=1e-12)


def test_without_a_lyapunov_decrease_no_model_is_conclusive(rng):
    norms = rng.uniform(0.0, 1.0, 100)
    row = model_row(np.zeros(100) + 1e-9, norms, {1.0: _bound(1.0, -0.2)}, theta=0.5)
    assert not row["conclusive"] and row["ratio"] == np.inf and np.isnan(row["radius"])


def test_the_summary_counts_the_four_cells():
    table = pd.DataFrame(
        {
            "arch": ["a", "a", "b", "b", "b"],
            "conclusive": [True, True, False, False, True],
            "mc_stable": [1.0, 0.0, 1.0, 0.0, 1.0],
        }
    )
    summary = prediction_summary(table)
    assert summary["all"] == {
        "models": 5,
        "conclusive": 3,
        "fraction_conclusive": 0.6,
        "conclusive_stable": 2,
        "conclusive_unstable": 1,
        "inconclusive_stable": 1,
        "inconclusive_unstable": 1,
    }
    assert summary["by_arch"]["a"]["conclusive_unstable"] == 1


def _search_settings(**search):
    base = {"budget": 5, "seeds": [0], "sizes": [8], "model_seed": 0, "archs": None}
    params = {"radii": [1.0], "theta": 0.5, "curve_seed": None}
    return check_settings({**params, "search": {**base, "radius": None, **search}})


def test_the_search_takes_the_chosen_sizes_seed_and_architectures():
    def record(arch: str, ntraj: int = 8, seed: int = 0) -> dict:
        return {"params": {"arch": {"name": arch}, "ntraj": ntraj, "seed": seed}}

    every = _search_settings().search
    assert every.searches(record("u_nn")) and every.searches(record("v_nn"))
    assert not every.searches(record("u_nn", ntraj=16))
    assert not every.searches(record("u_nn", seed=1))
    chosen = _search_settings(archs=["u_qrnet"]).search
    assert chosen.searches(record("u_qrnet")) and not chosen.searches(record("u_nn"))
    assert not _search_settings(budget=0).search.searches(record("u_qrnet"))
    with pytest.raises(SettingsError, match=r"search\.archs"):
        _search_settings(archs="u_qrnet")
    with pytest.raises(SettingsError, match=r"search\.archs: unknown architectures \['u_qrnt'\]"):
        _search_settings(archs=["u_qrnet", "u_qrnt"])


def test_a_retrained_model_is_not_the_recorded_one():
    training = {"iterations": 30, "evaluations": 34, "initial_loss": 1.5, "final_loss": 2e-3}
    assert is_recorded_model({"training": {**training, "seconds": 9.0}}, training)
    assert not is_recorded_model({"training": {**training, "final_loss": 2.0001e-3}}, training)
    assert not is_recorded_model({"training": {**training, "iterations": 31}}, training)
    assert not is_recorded_model({}, training)


@pytest.mark.slow
def test_the_command_judges_every_recorded_model(tmp_path):
    """Two real Van der Pol trials, then the command: per model δ_N at each radius against
    the model's own errors, its figures in its run; a rerun without models or store keeps
    the rows; a bad setting exits 2 and writes nothing."""
    tracker = Tracker(TrackingSettings(f"sqlite:///{tmp_path}/mlflow.db"))
    runtime = TrialRuntime(
        tmp_path / "cache", tmp_path / "models", tmp_path / "records", progress=False
    )
    outcomes = [
        run_trial(small_trial_spec(arch, seed=0, max_iter=30, test_ntraj=4), tracker, runtime)
        for arch in ("u_qrnet", "u_nn")
    ]
    trials = results_table(tracker)
    env = {**os.environ, "MLFLOW_DISABLE_TELEMETRY": "true"}
    out = tmp_path / "out"
    problem = make_problem("van_der_pol")
    command = [
        sys.executable,
        "-m",
        "src.analysis.section5",
        "problem=van_der_pol",
        f"paths.cache_dir={tmp_path / 'cache'}",
        f"paths.models_dir={tmp_path / 'models'}",
        f"paths.records_dir={tmp_path / 'records'}",
        f"tracking.uri=sqlite:///{tmp_path}/mlflow.db",
        "radii=[0.5,1.0]",
        f"out_dir={out}",
    ]
    search = ["search.budget=3", "search.seeds=[0]", "search.sizes=[3]"]
    done = subprocess.run(
        [*command, *search], cwd=tmp_path, env=env, capture_output=True, text=True
    )
    assert done.returncode == 0, done.stderr[-3000:]
    assert "2 models:" in done.stdout
    searched = pd.read_csv(out / "search.csv")  # both models, by search and by sampling
    assert sorted(zip(searched["arch"], searched["method"], strict=True)) == [
        ("u_nn", "sampling"),
        ("u_nn", "search"),
        ("u_qrnet", "sampling"),
        ("u_qrnet", "search"),
    ]
    assert (searched["radius"] == 1.2).all() and (searched["budget"] == 3).all()
    kept = sorted((tmp_path / "cache" / "van_der_pol" / "worst_case").rglob("*.npz"))
    assert len(kept) == 4  # the trajectories solved, kept as sets of the cache
    for path in kept:
        data = load_dataset(path)  # read back through its checksum
        starts = problem.norm(data.x0)
        np.testing.assert_allclose(starts, 1.2, rtol=1e-12)
    table = pd.read_csv(out / "prediction.csv")
    assert sorted(table["arch"]) == ["u_nn", "u_qrnet"]

    test_set, _ = fetch(tmp_path / "cache", DatasetSpec(problem, "test", 0, IndirectSettings()), 4)
    norms = problem.norm(test_set.x)
    for _, row in table.iterrows():
        (model,) = (tmp_path / "models").glob(f"{row['name']}-*.safetensors")
        errors = np.linalg.norm(
            load_controller(model, problem).control(test_set.x) - test_set.u, axis=1
        )
        for r in (0.5, 1.0):
            assert row[f"delta_n_r{r:g}"] == pytest.approx(errors[norms <= r].max(), rel=1e-12)
    bounds = pd.read_csv(out / "delta_plus.csv")
    assert list(bounds["radius"]) == [0.5, 1.0] and (bounds["n_samples"] > 0).all()
    assert (out / "fig_prediction.png").exists() and (out / "fig_k3.png").exists()
    assert sorted(p.name for p in (out / "convergence").iterdir()) == sorted(
        f"{n}.png" for n in table["name"]
    )
    summary = json.loads((out / "prediction.json").read_text())
    assert summary["all"]["models"] == 2 and summary["missing"] == []
    for outcome in outcomes:  # the figures, in the model's own run
        run = tracker.client.get_run(outcome.run_id)
        assert "ultimate_bound/ratio" in run.data.metrics
        logged = [a.path for a in tracker.client.list_artifacts(outcome.run_id, "ultimate_bound")]
        assert logged == ["ultimate_bound/convergence.png"]
        assert {"worst_case/search_largest", "worst_case/sampling_largest"} <= set(run.data.metrics)
    pd.testing.assert_frame_equal(results_table(tracker), trials)  # not columns of the table

    # a run stopped after its first model: the rerun keeps that model's rows and its solves,
    # and does the other
    first, second = sorted(table["name"])
    kept_first = {p: p.stat().st_mtime_ns for p in kept if first in str(p)}
    kept_second = {p: p.stat().st_mtime_ns for p in kept if second in str(p)}
    for name in ("prediction.csv", "search.csv"):
        written = pd.read_csv(out / name)
        written[written["name"] == first].to_csv(out / name, index=False)
    resumed = subprocess.run(
        [*command, *search], cwd=tmp_path, env=env, capture_output=True, text=True
    )
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    assert {p: p.stat().st_mtime_ns for p in kept if first in str(p)} == kept_first
    assert all(p.stat().st_mtime_ns > t for p, t in kept_second.items())  # solved again
    pd.testing.assert_frame_equal(pd.read_csv(out / "prediction.csv"), table)
    again_searched = pd.read_csv(out / "search.csv")
    assert sorted(again_searched["name"]) == sorted(searched["name"])
    pd.testing.assert_frame_equal(  # the kept model's rows, as they were
        again_searched[again_searched["name"] == first].reset_index(drop=True),
        searched[searched["name"] == first].reset_index(drop=True),
    )

    # a retraining of the first model's key (another machine's rounding) is another model:
    # its record's verdict is not about it, so it gets no row and is reported
    committed = (out / "prediction.csv").read_bytes()
    (path,) = (tmp_path / "models").glob(f"{first}-*.safetensors")
    model, extra = load_controller_with_extra(path, problem)
    with torch.no_grad():
        for weight in model.parameters():
            weight.add_(1e-3)
    extra["training"]["final_loss"] *= 1.01
    save_controller(model, path, extra)
    written = pd.read_csv(out / "prediction.csv")
    written[written["name"] != first].to_csv(out / "prediction.csv", index=False)
    paired = subprocess.run(command, cwd=tmp_path, env=env, capture_output=True, text=True)
    assert paired.returncode == 0, paired.stderr[-3000:]
    assert list(pd.read_csv(out / "prediction.csv")["name"]) == [second]
    assert json.loads((out / "prediction.json").read_text())["retrained"] == [first]
    (out / "prediction.csv").write_bytes(committed)

    # without the models and the store, the committed table is what is left: rows kept
    for model in (tmp_path / "models").iterdir():
        model.unlink()
    (tmp_path / "mlflow.db").unlink()
    again = subprocess.run(command, cwd=tmp_path, env=env, capture_output=True, text=True)
    assert again.returncode == 0, again.stderr[-3000:]
    pd.testing.assert_frame_equal(pd.read_csv(out / "prediction.csv"), table)

    before = {p: p.stat().st_mtime_ns for p in out.rglob("*")}
    bad = subprocess.run(
        [*command, "theta=1.5"], cwd=tmp_path, env=env, capture_output=True, text=True
    )
    assert bad.returncode == 2 and "theta: must lie in (0, 1)" in bad.stderr
    assert {p: p.stat().st_mtime_ns for p in out.rglob("*")} == before
