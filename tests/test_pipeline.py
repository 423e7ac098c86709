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

from src.models import ARCHITECTURES
from src.tracking import Tracker, TrackingSettings, results_table

ROOT = Path(__file__).resolve().parents[1]
EXPERIMENTS = ROOT / "conf" / "experiment"
EVAL = {"test_seed": 0, "test_ntraj": 6, "mc_seed": 0, "mc_count": 6, "mc_radius": 1.2}
#: The small protocol's seeds as a DVC param
SEEDS = "conf/experiment/paper_van_der_pol.yaml:hydra.sweeper.params.seed"


def _experiment() -> str:
    """A small Van der Pol protocol, as ``conf/experiment/paper_van_der_pol.yaml``."""
    experiment = {
        "defaults": [{"override /problem": "van_der_pol"}],
        "n_jobs": 1,
        "train": {"max_iter": 30, "dtype": "float64"},
        "eval": EVAL,
        "paths": {"records_dir": "experiments/van_der_pol/trials"},
        "progress": False,
        "hydra": {"sweeper": {"params": {"ntraj": 3, "arch": "u_qrnet", "seed": "0"}}},
    }
    return "# @package _global_\n" + yaml.safe_dump(experiment, sort_keys=False)


def _robustness() -> str:
    """A small robustness experiment on it, as ``conf/experiment/robustness_van_der_pol.yaml``."""
    experiment = {
        "defaults": ["paper_van_der_pol"],
        "eval": {
            "robustness": {
                "count": 2,
                "t_final": 20.0,
                "tolerance": 0.25,
                "max_delay": 0.5,
                "max_period": 0.5,
                "max_noise": 0.2,
                "max_deviation": 0.5,
                "parameters": ["mu"],
            }
        },
        "tracking": {"experiment": "qrlab-robustness"},
        "paths": {"records_dir": "experiments/van_der_pol/robustness/trials"},
        "hydra": {"sweeper": {"params": {"ntraj": 3, "arch": "u_qrnet", "seed": "0"}}},
    }
    return "# @package _global_\n" + yaml.safe_dump(experiment, sort_keys=False)


def _run(cwd, *command):
    env = {**os.environ, "MLFLOW_DISABLE_TELEMETRY": "true"}
    done = subprocess.run(command, cwd=cwd, env=env, capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, f"{command}\n{done.stdout[-3000:]}\n{done.stderr[-3000:]}"
    return done.stdout


def _dvc(cwd, *args):
    return _run(cwd, sys.executable, "-m", "dvc", *args)


@pytest.fixture
def repo(tmp_path):
    """A git + DVC repository holding the pipeline, the code it depends on and a small
    protocol."""
    for name in ("dvc.yaml", ".dvcignore", ".gitignore"):
        shutil.copy(ROOT / name, tmp_path / name)
    for name in ("src", "conf"):
        shutil.copytree(ROOT / name, tmp_path / name, ignore=shutil.ignore_patterns("__pycache__"))
    records = {"claims_min_trials": 10, "ultimate_bound_records": "experiments/van_der_pol/trials"}
    (tmp_path / "params.yaml").write_text(yaml.safe_dump({"problems": {"van_der_pol": records}}))
    (tmp_path / "conf" / "experiment" / "paper_van_der_pol.yaml").write_text(_experiment())
    (tmp_path / "conf" / "experiment" / "robustness_van_der_pol.yaml").write_text(_robustness())
    _run(tmp_path, "git", "init", "-q")
    _run(tmp_path, "git", "config", "user.email", "test@example.org")
    _run(tmp_path, "git", "config", "user.name", "test")
    _dvc(tmp_path, "init", "-q")
    _dvc(tmp_path, "config", "core.analytics", "false")
    shutil.copy(ROOT / ".dvc" / ".gitignore", tmp_path / ".dvc" / ".gitignore")
    plots = shutil.ignore_patterns("offline.html")  # a checkout's own, never committed
    shutil.copytree(ROOT / ".dvc" / "plots", tmp_path / ".dvc" / "plots", ignore=plots)
    _run(tmp_path, "git", "add", "-A")  # the results come from committed code
    _run(tmp_path, "git", "commit", "-q", "-m", "the pipeline")
    return tmp_path


def test_the_paper_experiment_is_the_protocol_of_the_spec():
    burgers = yaml.safe_load((EXPERIMENTS / "paper_burgers.yaml").read_text())
    sweep = burgers["hydra"]["sweeper"]["params"]
    sizes = [int(n) for n in sweep["ntraj"].split(",")]
    assert sorted(sizes) == [8, 16, 32, 64, 128]
    assert sizes == sorted(sizes, reverse=True)  # the longest trials start first
    assert sweep["seed"] == ",".join(str(s) for s in range(10))
    assert set(sweep["arch"].split(",")) == {
        "v_nn",
        "qrnet",
        "sqrnet",
        "lambda_nn",
        "lambda_qrnet",
        "u_nn",
        "u_qrnet",
    }
    assert burgers["eval"] == {
        "test_seed": 0,
        "test_ntraj": 400,
        "mc_seed": 0,
        "mc_count": 100,
        "mc_radius": 1.2,
    }
    assert burgers["train"] == {"max_iter": 30000, "dtype": "float32"}
    jac = yaml.safe_load((EXPERIMENTS / "jac_burgers.yaml").read_text())
    assert jac["defaults"] == ["paper_burgers"]
    assert jac["hydra"]["sweeper"]["params"] == {"arch": "lambda_jac_qrnet,u_jac_qrnet"}
    problems = yaml.safe_load((ROOT / "params.yaml").read_text())["problems"]
    assert list(problems) == ["burgers", "van_der_pol", "satellite"]


def test_each_problem_of_the_pipeline_agrees_with_its_experiments():
    """params.yaml's values per problem are those of its experiment configs: the claims ask
    for as many trials as the protocol has seeds, and section 5's stage depends on the
    records its experiment reads."""
    problems = yaml.safe_load((ROOT / "params.yaml").read_text())["problems"]
    for name, settings in problems.items():
        experiment = yaml.safe_load((EXPERIMENTS / f"ultimate_bound_{name}.yaml").read_text())
        preset = yaml.safe_load((EXPERIMENTS / f"paper_{name}.yaml").read_text())
        seeds = str(preset["hydra"]["sweeper"]["params"]["seed"]).split(",")
        assert settings["claims_min_trials"] == len(seeds), name
        records = experiment.get("paths", preset["paths"])["records_dir"]
        assert records == settings["ultimate_bound_records"], name
        assert (ROOT / records).is_dir(), records


@pytest.mark.slow
def test_dvc_repro_runs_the_protocol_and_a_rerun_resumes(repo):
    out = _dvc(repo, "repro")
    for stage in ("datasets", "sweep", "aggregate", "ultimate_bound", "robustness"):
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
    assert not any(c.startswith("margin_") for c in results.columns)
    # the robustness stage: the same models' margins, apart from the protocol's results
    margins = pd.read_csv(figures / "robustness" / "results.csv")
    assert sorted(margins["name"]) == sorted(results["name"])
    assert set(margins["key"]).isdisjoint(results["key"])
    assert {"margin_delay", "margin_mu_up", "linear_delay_margin"} <= set(margins.columns)
    assert (margins["margin_delay"] >= 0).all()
    assert (figures / "robustness" / "fig_margin_delay.png").exists()
    table = pd.read_csv(figures / "robustness" / "margins.csv").set_index("arch")
    assert table.loc["lqr", "margin_delay"] == margins.set_index("arch").loc["lqr", "margin_delay"]
    assert "| lqr n3 | 1 | 1 |" in (figures / "robustness" / "margins.md").read_text()
    assert not (figures / "margins.csv").exists()  # the protocol's trials have no margins
    # the datasets are DVC-cached outputs, recorded in dvc.lock
    lock = yaml.safe_load((repo / "dvc.lock").read_text())
    datasets = lock["stages"]["datasets@van_der_pol"]
    assert datasets["outs"][0]["path"] == "data/cache/van_der_pol"
    assert datasets["params"]["conf/experiment/paper_van_der_pol.yaml"]["eval.mc_count"] == 6
    assert any((repo / ".dvc" / "cache").rglob("*"))

    again = _dvc(repo, "repro")
    assert "Running stage" not in again  # nothing changed, nothing runs
    assert "up to date" in _dvc(repo, "status")

    # the results as DVC metrics (a row per architecture, one for the claims) and plots
    shown = _run(repo, sys.executable, "-m", "dvc", "metrics", "show", "--md")
    assert "failed to load" not in shown
    metrics = json.loads(_dvc(repo, "metrics", "show", "--json"))
    (files,) = (v["data"] for v in metrics.values())
    rows = {Path(path).stem: f["data"] for path, f in files.items()}
    assert set(rows) == {"claims", *ARCHITECTURES}
    headline = json.loads((figures / "metrics.json").read_text())
    assert rows["u_qrnet"]["n3"]["mc_stable"] == headline["u_qrnet"]["n3"]["fraction_mc_stable"]
    assert rows["u_qrnet"]["n3"]["test_error"] == headline["u_qrnet"]["n3"]["median_relative_error"]
    claims = json.loads((figures / "claims.json").read_text())
    assert rows["v_nn"] == {} and sum(rows["claims"].values()) == len(claims)
    _dvc(repo, "plots", "show", "-o", "plots-html")
    page = (repo / "plots-html" / "index.html").read_text()
    assert "fig1_closed_loop.png" in page and "u_relative_mean_l2" in page
    assert '"field": "arch"' in page  # the scatter coloured by architecture, not revision
    assert "cdn.jsdelivr.net" in page  # DVC's page loads Vega from the internet...
    _run(repo, sys.executable, "-m", "src.analysis.offline_plots")
    _dvc(repo, "plots", "show", "-o", "offline-html")
    offline = (repo / "offline-html" / "index.html").read_text()
    assert "cdn.jsdelivr.net" not in offline and "window.vegaEmbed=" in offline  # ...or inline
    assert '"field": "arch"' in offline
    assert ".dvc/" not in _run(repo, "git", "status", "--porcelain")  # the checkout's own

    tracker = Tracker(TrackingSettings(f"sqlite:///{repo}/mlflow.db"))
    (analysis,) = tracker.runs_of_kind("analysis")  # the aggregation's run in the store
    logged = {a.path for a in tracker.client.list_artifacts(analysis.info.run_id)}
    assert {"claims.md", "metrics.json", "results.csv", "fig1_closed_loop.png"} <= logged
    first = {r.info.run_name: r.info.run_id for r in tracker.runs()}

    # a variant of the protocol as a DVC experiment: params set on the command line
    _run(repo, "git", "add", "-A")
    _run(repo, "git", "commit", "-q", "-m", "the small protocol")
    # a fresh clone (no data cache, no DVC cache): the data are shown as to be made, the
    # later stages wait on the committed manifest, and a dry run lists them without error
    clone = repo.parent / "clone"
    _run(repo.parent, "git", "clone", "-q", str(repo), str(clone))
    status = _dvc(clone, "status")
    assert "datasets@van_der_pol" in status and "data/cache/van_der_pol" in status
    dry = _dvc(clone, "repro", "--dry")
    assert "Running stage 'datasets@van_der_pol'" in dry
    test_set = next((repo / "data" / "cache" / "van_der_pol" / "test").glob("*/ntraj6.npz"))
    written = test_set.stat().st_mtime_ns
    resumed = _dvc(repo, "exp", "run", "-S", f"{SEEDS}='0,1'")
    experiments = _dvc(repo, "exp", "show", "--csv").splitlines()
    # DVC names the column by file and key, or by key alone where one file holds params
    header = experiments[0].split(",")
    column = next(i for i, name in enumerate(header) if name.endswith(SEEDS.split(":")[1]))
    assert column > 0 and '"0,1"' in experiments[1]  # the workspace: the experiment's params
    assert "metrics/u_qrnet.json" in _dvc(repo, "metrics", "diff", "HEAD")
    assert "Running stage 'datasets@van_der_pol'" in resumed
    assert "Running stage 'sweep@van_der_pol'" in resumed
    # the test set is read back from the cache, not solved or written again
    assert "van_der_pol test seed 0: 6 trajectories, " in resumed
    assert test_set.stat().st_mtime_ns == written
    first_line = (repo / "conf" / "experiment" / "paper_van_der_pol.yaml").read_text()
    assert first_line.startswith("# @package _global_")  # dvc kept Hydra's package header
    assert "1 finished, 1 skipped" in resumed  # seed 0's trial was not run again
    table = results_table(tracker)
    assert len(table) == 3
    assert tracker.client.get_run(first["u_qrnet-van_der_pol-n3-s0"]).info.status == "FINISHED"
    assert {r.info.run_name: r.info.run_id for r in tracker.runs()}.items() >= first.items()
    before = pd.read_csv(figures / "results.csv")
    # the experiment's trial ran with a setting edited: aggregated, and said so
    assert sorted(before["code"]) == ["clean", "clean", "settings"]
    assert "Trials: 3 from commits " in (figures / "claims.md").read_text()
    prediction = pd.read_csv(figures / "ultimate_bound" / "prediction.csv")
    assert sorted(prediction["seed"]) == [0, 1]  # section 5 for both trained models
    assert len(before) == 3 and len(list((figures / "trials").glob("*.json"))) == 3
    assert len(list((figures / "fig1").glob("*.safetensors"))) == 1  # Fig. 1's model, kept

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
    # without the models, section 5 keeps the committed rows
    _dvc(repo, "repro", "--force", "--single-item", "ultimate_bound@van_der_pol")
    again = pd.read_csv(figures / "ultimate_bound" / "prediction.csv")
    pd.testing.assert_frame_equal(again, prediction)
    assert (figures / "fig1_closed_loop.png").exists()
    assert "| equilibrium_networks_stable |" in (figures / "claims.md").read_text()
