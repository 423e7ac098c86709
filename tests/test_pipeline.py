"""``dvc repro`` of the repository's dvc.yaml in a temporary git repository: a real DVC
pipeline on a small Van der Pol protocol (data stages → sweep → tables and figures)."""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest
import yaml

from src.tracking import Tracker, TrackingSettings, results_table

ROOT = Path(__file__).resolve().parents[1]
SWEEP = {"archs": "u_qrnet", "sizes": "3", "seeds": "0", "max_iter": 30, "dtype": "float64"}
EVAL = {"test_seed": 0, "test_ntraj": 6, "mc_seed": 0, "mc_count": 6, "mc_radius": 1.2}


def _params(**sweep):
    """A small Van der Pol protocol as the only problem of params.yaml."""
    problem = {"n_jobs": 1, "sweep": {**SWEEP, **sweep}, "eval": EVAL}
    return {"problems": {"van_der_pol": problem}}


def _run(cwd, *command):
    env = {**os.environ, "MLFLOW_DISABLE_TELEMETRY": "true"}
    done = subprocess.run(command, cwd=cwd, env=env, capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, f"{command}\n{done.stdout[-3000:]}\n{done.stderr[-3000:]}"
    return done.stdout


def _dvc(cwd, *args):
    return _run(cwd, sys.executable, "-m", "dvc", *args)


@pytest.fixture
def repo(tmp_path):
    """A git + DVC repository holding the pipeline, the code it depends on and small params."""
    for name in ("dvc.yaml", ".dvcignore", ".gitignore"):
        shutil.copy(ROOT / name, tmp_path / name)
    for name in ("src", "conf"):
        shutil.copytree(ROOT / name, tmp_path / name, ignore=shutil.ignore_patterns("__pycache__"))
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(_params()))
    _run(tmp_path, "git", "init", "-q")
    _run(tmp_path, "git", "config", "user.email", "test@example.org")
    _run(tmp_path, "git", "config", "user.name", "test")
    _dvc(tmp_path, "init", "-q")
    _dvc(tmp_path, "config", "core.analytics", "false")
    return tmp_path


def test_the_paper_params_are_those_of_the_spec():
    params = yaml.safe_load((ROOT / "params.yaml").read_text())["problems"]["burgers"]
    sizes = [int(n) for n in params["sweep"]["sizes"].split(",")]
    assert sorted(sizes) == [8, 16, 32, 64, 128]
    assert sizes == sorted(sizes, reverse=True)  # the longest trials start first
    assert params["sweep"]["seeds"] == ",".join(str(s) for s in range(10))
    assert set(params["sweep"]["archs"].split(",")) >= {"v_nn", "qrnet", "lambda_qrnet", "u_qrnet"}
    assert params["eval"] == {
        "test_seed": 0,
        "test_ntraj": 400,
        "mc_seed": 0,
        "mc_count": 100,
        "mc_radius": 1.2,
    }


@pytest.mark.slow
def test_dvc_repro_runs_the_protocol_and_a_rerun_resumes(repo):
    out = _dvc(repo, "repro")
    for stage in ("test_set", "montecarlo_set", "train_sets", "sweep", "aggregate"):
        assert f"Running stage '{stage}@van_der_pol'" in out
    figures = repo / "experiments" / "van_der_pol"
    assert {p.name for p in figures.glob("fig*.png")} == {
        "fig1_closed_loop.png",
        "fig2_training_time.png",
        "fig3_eigenvalues.png",
        "fig4_final_state.png",
        "fig5_suboptimality.png",
    }
    results = pd.read_csv(figures / "results.csv")
    assert sorted(results["name"]) == ["lqr-van_der_pol-n3-s0", "u_qrnet-van_der_pol-n3-s0"]
    # the datasets are DVC-cached outputs, recorded in dvc.lock
    lock = yaml.safe_load((repo / "dvc.lock").read_text())
    assert lock["stages"]["train_sets@van_der_pol"]["outs"][0]["path"] == (
        "data/cache/van_der_pol/train"
    )
    assert any((repo / ".dvc" / "cache").rglob("*"))

    again = _dvc(repo, "repro")
    assert "Running stage" not in again  # nothing changed, nothing runs
    assert "up to date" in _dvc(repo, "status")

    # the results as DVC metrics and plots
    metrics = json.loads(_dvc(repo, "metrics", "show", "--json"))
    (shown,) = (v["data"] for v in metrics.values())
    headline = shown["experiments/van_der_pol/metrics.json"]["data"]
    assert headline == json.loads((figures / "metrics.json").read_text())
    assert headline["u_qrnet"]["n3"]["trials"] == 1
    assert headline["u_qrnet"]["n3"]["fraction_mc_stable"] in (0.0, 1.0)
    _dvc(repo, "plots", "show", "-o", "plots-html")
    page = (repo / "plots-html" / "index.html").read_text()
    assert "fig1_closed_loop.png" in page and "u_relative_mean_l2" in page

    tracker = Tracker(TrackingSettings(f"sqlite:///{repo}/mlflow.db"))
    (analysis,) = tracker.runs_of_kind("analysis")  # the aggregation's run in the store
    logged = {a.path for a in tracker.client.list_artifacts(analysis.info.run_id)}
    assert {"claims.md", "metrics.json", "results.csv", "fig1_closed_loop.png"} <= logged
    first = {r.info.run_name: r.info.run_id for r in tracker.runs()}

    # a variant of the protocol as a DVC experiment: params set on the command line
    _run(repo, "git", "add", "-A")
    _run(repo, "git", "commit", "-q", "-m", "the small protocol")
    resumed = _dvc(
        repo, "exp", "run", "-S", "problems.van_der_pol.sweep.seeds='0,1'", "aggregate@van_der_pol"
    )
    experiments = _dvc(repo, "exp", "show", "--csv").splitlines()
    column = experiments[0].split(",").index("problems.van_der_pol.sweep.seeds")
    assert column > 0 and '"0,1"' in experiments[1]  # the workspace: the experiment's params
    assert "metrics.json" in _dvc(repo, "metrics", "diff", "HEAD")
    assert "Running stage 'train_sets@van_der_pol'" in resumed
    assert "Running stage 'sweep@van_der_pol'" in resumed
    assert "Running stage 'test_set@van_der_pol'" not in resumed  # its params did not change
    assert "1 finished, 1 skipped" in resumed  # seed 0's trial was not run again
    table = results_table(tracker)
    assert len(table) == 3
    assert tracker.client.get_run(first["u_qrnet-van_der_pol-n3-s0"]).info.status == "FINISHED"
    assert {r.info.run_name: r.info.run_id for r in tracker.runs()}.items() >= first.items()
    before = pd.read_csv(figures / "results.csv")
    assert len(before) == 3 and len(list((figures / "trials").glob("*.json"))) == 3
    assert len(list((figures / "fig1").glob("*.pt"))) == 1  # Fig. 1's model, kept

    assert "up to date" in _dvc(repo, "status")

    # a fresh clone: no store, the committed trial records only; nothing is run again
    (repo / "mlflow.db").unlink()
    shutil.rmtree(repo / "mlartifacts")
    shutil.rmtree(repo / "data" / "models")
    assert "up to date" in _dvc(repo, "status")  # the store is not what the results are
    fresh = _dvc(repo, "repro", "--force", "--single-item", "sweep@van_der_pol")
    assert "0 finished, 2 skipped" in fresh and "0 finished, 1 skipped" in fresh
    _dvc(repo, "repro", "--force", "--single-item", "aggregate@van_der_pol")
    pd.testing.assert_frame_equal(pd.read_csv(figures / "results.csv"), before)
    assert (figures / "fig1_closed_loop.png").exists()
    assert "| equilibrium_networks_stable |" in (figures / "claims.md").read_text()
