"""One trial and sweeps of them: real Hydra composition and multiruns (``python -m src.run``
in a subprocess), a real MLflow SQLite store in a temporary folder, real BVP data (Van der
Pol, small sets)."""

import dataclasses
import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import SMALL, small_trial_spec
from hydra import compose, initialize_config_dir
from mlflow.entities import RunStatus
from omegaconf import OmegaConf

from src.config import sweep_jobs
from src.control import solve_lqr
from src.problems import make_problem
from src.run import runtime_from_config, spec_from_config
from src.tracking import Tracker, TrackingSettings, tracking_from_config
from src.tracking.records import read_record
from src.tracking.tags import ERROR_TAG, PROCESS_TAG, TRIAL_KEY_TAG, this_process
from src.trial import TrialRuntime, TrialSpec, run_trial

CONF = str(Path(__file__).resolve().parents[1] / "conf")
FINISHED, FAILED, KILLED = (
    RunStatus.to_string(s) for s in (RunStatus.FINISHED, RunStatus.FAILED, RunStatus.KILLED)
)


def _compose(*overrides):
    with initialize_config_dir(config_dir=CONF, version_base="1.3"):
        return compose("config", overrides=list(overrides))


#: The environment of the CLI subprocesses.
ENV = {**os.environ, "MLFLOW_DISABLE_TELEMETRY": "true"}


def _sweep_command(*overrides, cache_dir):
    """``python -m src.run -m …`` on the small trials, data from the shared ``cache_dir``."""
    return [
        sys.executable,
        "-m",
        "src.run",
        "-m",
        *SMALL,
        f"paths.cache_dir={cache_dir}",
        *overrides,
    ]


def _sweep(cwd, *overrides, cache_dir):
    """Run :func:`_sweep_command` in ``cwd``."""
    command = _sweep_command(*overrides, cache_dir=cache_dir)
    return subprocess.run(command, cwd=cwd, env=ENV, capture_output=True, text=True, timeout=600)


def _summary(cwd):
    """The newest sweep's summary."""
    path = sorted(Path(cwd).glob("multirun/run/*/*/summary.json"))[-1]
    return json.loads(path.read_text(), parse_constant=_not_json)


def _not_json(constant: str):
    raise AssertionError(f"{constant} is not JSON")


@pytest.fixture(scope="module")
def cache_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("run-cache")


#: Van der Pol's parameters written out: the trial's key holds the problem as configured.
VAN_DER_POL = {"name": "van_der_pol", "mu": 2.0, "b": 1.5, "u_max": 1.0, "x_bounds": [3, 4]}


def _small_spec(arch="u_qrnet", **evaluation):
    return small_trial_spec(arch, problem=VAN_DER_POL, **evaluation)


def _tracker(path):
    return Tracker(TrackingSettings(f"sqlite:///{path}/mlflow.db", "test", (path / "art").as_uri()))


def test_the_default_config_is_the_paper_trial():
    spec = spec_from_config(_compose())
    assert spec.problem["name"] == "burgers" and spec.problem["n_states"] == 64
    assert spec.arch == {"name": "u_qrnet", "hidden_layers": 5, "neurons": 32}
    assert (spec.ntraj, spec.seed, spec.train.max_iter) == (32, 0, 30000)
    ev = spec.evaluation
    assert (ev.test_ntraj, ev.mc_count, ev.mc_radius, ev.simulation.t_final) == (400, 100, 1.2, 150)
    cfg = _compose("arch=qrnet", "ntraj=8", "seed=3", "threads=2", "progress=false")
    qrnet = spec_from_config(cfg)
    assert qrnet.arch["gamma"] == 1.0 and qrnet.arch["value_weight"] == 0.2
    assert (qrnet.ntraj, qrnet.seed) == (8, 3)
    runtime = runtime_from_config(cfg)
    assert (runtime.threads, runtime.progress, runtime.n_jobs) == (2, False, -1)
    assert runtime.cache_dir.is_absolute() and runtime.cache_dir.name == "cache"


def test_an_experiment_sets_the_protocol_and_its_whole_sweep_is_checked():
    cfg = _compose("experiment=paper_burgers", "arch=v_nn")
    spec = spec_from_config(cfg)
    assert (spec.train.max_iter, spec.train.dtype, spec.evaluation.mc_count) == (
        30000,
        "float32",
        100,
    )
    assert str(runtime_from_config(cfg).records_dir).endswith("experiments/burgers/trials")
    with initialize_config_dir(config_dir=CONF, version_base="1.3"):
        lqr = compose(
            "config", ["experiment=paper_burgers", "arch=lqr", "seed=0"], return_hydra_config=True
        )
        jac = compose("config", ["experiment=jac_burgers", "ntraj=8"], return_hydra_config=True)
    # the experiment's lists are the sweep; one on the command line replaces its own
    assert sweep_jobs(lqr) == [
        [f"ntraj={n}", "arch=lqr", "seed=0", "experiment=paper_burgers"]
        for n in (128, 64, 32, 16, 8)
    ]
    jobs = sweep_jobs(jac)
    assert len(jobs) == 20 and jobs[0] == [
        "ntraj=8",
        "arch=lambda_jac_qrnet",
        "seed=0",
        "experiment=jac_burgers",
    ]
    assert spec_from_config(jac).train == spec.train  # jac_burgers is paper_burgers' grid
    # without an experiment (no hydra.sweeper.params): the command line's sweep alone
    with initialize_config_dir(config_dir=CONF, version_base="1.3"):
        plain = compose("config", [*SMALL, "arch=lqr"], return_hydra_config=True)
    OmegaConf.set_readonly(plain, False)
    plain.hydra.overrides.task = [*SMALL, "seed=0,1", "arch=lqr"]
    assert [job[-2:] for job in sweep_jobs(plain)] == [
        ["seed=0", "arch=lqr"],
        ["seed=1", "arch=lqr"],
    ]


def test_bad_trial_settings_are_clear_errors():
    with pytest.raises(ValueError, match="unknown eval settings: colour"):
        spec_from_config(_compose("+eval.colour=1"))
    with pytest.raises(ValueError, match=r"unknown eval\.simulation settings: colour"):
        spec_from_config(_compose("+eval.simulation.colour=1"))
    with pytest.raises(ValueError, match="ntraj: must be a positive integer"):
        spec_from_config(_compose("ntraj=0"))
    with pytest.raises(ValueError, match=r"eval\.mc_radius: must be positive"):
        spec_from_config(_compose("eval.mc_radius=-1"))


def test_the_robustness_experiment_reuses_the_protocols_models():
    paper = spec_from_config(_compose("experiment=paper_van_der_pol", "arch=u_nn"))
    spec = spec_from_config(_compose("experiment=robustness_van_der_pol", "arch=u_nn"))
    assert not paper.evaluation.tests and "robustness" not in paper.identity()["evaluation"]
    margins = spec.evaluation.tests["robustness"]
    assert (margins.count, margins.period, margins.parameters) == (20, 0.05, None)
    assert margins.escape is None  # the oscillator swings out and back: the simulation's ball
    burgers = spec_from_config(_compose("experiment=robustness_burgers", "arch=u_nn"))
    assert burgers.evaluation.tests["robustness"].escape == 2.0
    # the group conf/eval/robustness mirrors the settings' defaults, and any run can select it
    from src.evaluation.robustness import RobustnessTest

    anyrun = spec_from_config(_compose("problem=van_der_pol", "+eval/robustness=margins"))
    assert anyrun.evaluation.tests == {"robustness": RobustnessTest()}
    assert RobustnessTest() == margins
    assert spec.model_key() == paper.model_key() and spec.key() != paper.key()
    cfg = _compose("experiment=robustness_van_der_pol")
    assert str(runtime_from_config(cfg).records_dir).endswith("van_der_pol/robustness/trials")
    bad = {
        "eval.robustness.count=0": r"eval\.robustness\.count: must be at least 1",
        "eval.robustness.max_period=0.01": r"eval\.robustness\.max_period: must exceed period",
        "eval.robustness.parameters=[1]": r"eval\.robustness\.parameters\[0\]: must be a string",
        "+eval.robustness.colour=1": r"unknown eval\.robustness settings: colour",
        "eval.robustness.escape=1": r"eval\.robustness\.escape: must exceed 1",
        "eval.robustness.escape=far": r"eval\.robustness\.escape: must be a number, got .far.",
    }
    for override, message in bad.items():
        with pytest.raises(ValueError, match=message):
            spec_from_config(_compose("experiment=robustness_van_der_pol", override))


@pytest.mark.slow
def test_a_trial_with_robustness_logs_its_margins(tmp_path, cache_dir):
    from src.evaluation.robustness import RobustnessTest

    margins = RobustnessTest(
        count=2, t_final=25.0, tolerance=0.25, parameters=("mu",), max_deviation=0.5
    )
    tracker = _tracker(tmp_path)
    outcome = run_trial(
        _small_spec("lqr", tests={"robustness": margins}),
        tracker,
        TrialRuntime(cache_dir, tmp_path / "models", progress=False),
    )
    metrics = tracker.client.get_run(outcome.run_id).data.metrics
    names = {
        "margin_delay",
        "margin_period",
        "margin_noise",
        "margin_mu_down",
        "margin_mu_up",
        "stabilisation_time_median",
        "linear_delay_margin",
        "seconds_robustness",
    }
    assert names <= set(metrics)
    assert 0 < metrics["margin_delay"] <= metrics["linear_delay_margin"] + margins.period
    assert metrics["margin_mu_up"] == 0.5  # LQR keeps the Van der Pol loop at μ = 3


@pytest.mark.slow
def test_a_trial_with_a_certificate_logs_it_and_its_cross_checks(tmp_path, cache_dir):
    from src.evaluation.certificate import CertificateTest

    tests = {"certificate": CertificateTest(check_count=50, roa_grid=5, resolution=3e-3)}
    tracker = _tracker(tmp_path)
    outcome = run_trial(
        _small_spec("u_qrnet", tests=tests),
        tracker,
        TrialRuntime(cache_dir, tmp_path / "models", tmp_path / "records", progress=False),
    )
    metrics = tracker.client.get_run(outcome.run_id).data.metrics
    (path,) = (tmp_path / "records").glob("*.json")
    record = read_record(path)["certificate"]
    assert metrics["certified_level"] > 0 and metrics["certified_radius"] > 0
    assert metrics["certificate_check_failures"] == 0 and metrics["certificate_mc_failures"] == 0
    assert 0 < metrics["certified_roa_fraction"] <= 1
    assert metrics["certificate_gap"] >= 1  # no proven counterexample below the certified level
    assert record["applicable"] and record["level"] == metrics["certified_level"]
    assert record["check_count"] == 50 and len(record["roa_grid"]["converged"]) == 5


def test_relative_store_paths_resolve_against_the_working_directory(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    settings = tracking_from_config(_compose())
    assert settings.uri == f"sqlite:///{tmp_path}/mlflow.db"
    assert settings.artifact_location == (tmp_path / "mlartifacts").as_uri()
    absolute = tracking_from_config(_compose("tracking.uri=sqlite:////abs/x.db"))
    assert absolute.uri == "sqlite:////abs/x.db"


def test_keys_follow_what_the_results_depend_on():
    spec = _small_spec()
    assert spec.key() == _small_spec().key()
    busy = spec_from_config(_compose("arch=qrnet", "threads=2", "progress=false", "n_jobs=1"))
    assert busy.key() == spec_from_config(_compose("arch=qrnet")).key()  # the runtime is no result
    other_seed = TrialSpec(**{**vars(spec), "seed": 2})
    assert other_seed.key() != spec.key() and other_seed.model_key() != spec.model_key()
    other_eval = _small_spec(mc_count=7)
    assert other_eval.key() != spec.key() and other_eval.model_key() == spec.model_key()


def test_a_trial_logs_params_metrics_and_artifacts(tmp_path, cache_dir):
    tracker = _tracker(tmp_path)
    outcome = run_trial(
        _small_spec("lqr"), tracker, TrialRuntime(cache_dir, tmp_path / "models", progress=False)
    )
    assert outcome.status == "finished"
    run = tracker.client.get_run(outcome.run_id)
    assert run.info.status == FINISHED and run.info.run_name == "lqr-van_der_pol-n3-s1"
    assert run.data.params["arch.name"] == "lqr" and run.data.params["ntraj"] == "3"
    assert run.data.params["eval.simulation.f_tol"] == "1e-05"
    # every param is named as its override on the command line (the groups of config.yaml)
    groups = {"version", "problem", "arch", "ntraj", "seed", "train", "solver", "eval"}
    assert {name.split(".")[0] for name in run.data.params} == groups
    assert run.data.tags[TRIAL_KEY_TAG] == outcome.key
    # LQR's closed-loop equilibrium is x_f with the spectrum of A - BK
    problem = make_problem("van_der_pol")
    lqr = solve_lqr(problem)
    A, B = problem.linearize()[:2]
    expected = np.linalg.eigvals(A - B @ lqr.K).real.max()
    metrics = run.data.metrics
    assert metrics["max_real_eigenvalue"] == pytest.approx(expected, abs=1e-10)
    assert metrics["equilibrium_distance"] < 1e-12 and metrics["mc_stable"] == 1.0
    assert metrics["train_iterations"] == 0
    commit = subprocess.run(
        ["git", "rev-parse", "HEAD"], cwd=CONF, capture_output=True, text=True
    ).stdout.strip()
    assert run.data.tags["mlflow.source.git.commit"] == commit
    assert run.data.tags["qrlab.git_dirty"] in ("True", "False")
    artifacts = {a.path for a in tracker.client.list_artifacts(outcome.run_id)}
    assert artifacts == {"figures", "model", "result.json"}  # no Hydra job: no job/
    result = json.loads(
        Path(
            tracker.client.download_artifacts(outcome.run_id, "result.json", str(tmp_path))
        ).read_text()
    )
    assert len(result["monte_carlo"]["percent_extra_cost"]) == 6
    assert result["metrics"]["worst_final_norm"] == metrics["worst_final_norm"]


def test_same_seed_same_metrics_and_a_changed_evaluation_retrains_nothing(tmp_path, cache_dir):
    first = run_trial(
        _small_spec(),
        _tracker(tmp_path / "a"),
        TrialRuntime(cache_dir, tmp_path / "ma", progress=False),
    )
    again = run_trial(
        _small_spec(),
        _tracker(tmp_path / "b"),
        TrialRuntime(cache_dir, tmp_path / "mb", progress=False),
    )
    timing = {k for k in first.metrics if "seconds" in k}
    assert first.metrics["train_iterations"] > 0
    assert {k: v for k, v in first.metrics.items() if k not in timing} == pytest.approx(
        {k: v for k, v in again.metrics.items() if k not in timing}, nan_ok=True, rel=0, abs=0
    )
    tracker = _tracker(tmp_path / "a")
    changed = run_trial(
        _small_spec(mc_count=5), tracker, TrialRuntime(cache_dir, tmp_path / "ma", progress=False)
    )
    assert changed.status == "finished" and changed.run_id != first.run_id
    assert tracker.client.get_run(changed.run_id).data.tags["model_reused"] == "True"
    for figure in ("train_iterations", "train_final_loss"):  # the same model, not trained again
        assert changed.metrics[figure] == first.metrics[figure]
    assert "train_seconds" not in changed.metrics  # the model file has no clock in it
    assert changed.metrics["u_relative_mean_l2"] == first.metrics["u_relative_mean_l2"]


def test_a_corrupt_model_file_is_trained_again(tmp_path, cache_dir, caplog):
    spec = _small_spec()
    models = tmp_path / "models"
    models.mkdir()
    path = models / f"{spec.name}-{spec.model_key()}.safetensors"
    path.write_bytes(b"not a model")
    outcome = run_trial(spec, _tracker(tmp_path), TrialRuntime(cache_dir, models, progress=False))
    assert outcome.status == "finished" and outcome.metrics["train_iterations"] > 0
    assert "training again" in caplog.text
    assert path.stat().st_size > 1000


def test_a_finished_trial_s_damaged_model_file_is_restored_from_its_run_or_reported(
    tmp_path, cache_dir, caplog
):
    """The skip path checks the kept model file against the sha256 its record (or its run)
    names: a damaged one is restored from the run's copy; where the store has none, the trial
    is reported failed and the file left as it is."""
    from src.files import file_sha256
    from src.trial.model_store import model_path

    spec = _small_spec("lqr")
    tracker = _tracker(tmp_path)
    runtime = TrialRuntime(cache_dir, tmp_path / "models", tmp_path / "records", progress=False)
    assert run_trial(spec, tracker, runtime).status == "finished"
    path = model_path(spec, runtime.models_dir)
    good = file_sha256(path)
    for where in (runtime, dataclasses.replace(runtime, records_dir=None)):  # record, store
        path.write_bytes(path.read_bytes()[:-1] + b"x")
        again = run_trial(spec, tracker, where)
        assert again.status == "skipped" and file_sha256(path) == good
        assert "restored from its run's copy" in caplog.text
    path.write_bytes(b"damaged")
    elsewhere = Tracker(TrackingSettings(f"sqlite:///{tmp_path}/other.db"))  # no copy there
    reported = run_trial(spec, elsewhere, runtime)
    assert reported.status == "failed" and "damaged" in reported.error
    assert path.read_bytes() == b"damaged"


def test_a_recorded_trial_s_run_left_running_by_a_dead_process_is_marked_finished(
    tmp_path, cache_dir
):
    """Killed between writing its record and marking its run: the rerun finds the record
    and marks the run FINISHED (everything was logged), not KILLED and not left RUNNING."""
    tracker = _tracker(tmp_path)
    spec = _small_spec("lqr")
    runtime = TrialRuntime(cache_dir, tmp_path / "models", tmp_path / "records", progress=False)
    run_id = run_trial(spec, tracker, runtime).run_id
    gone = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True
    )
    tracker.client.update_run(run_id, "RUNNING")
    tracker.client.set_tag(
        run_id, PROCESS_TAG, f"{this_process().split(':')[0]}:{int(gone.stdout)}:1"
    )
    assert run_trial(spec, tracker, runtime).status == "skipped"
    assert tracker.client.get_run(run_id).info.status == FINISHED


def test_a_run_left_running_by_a_dead_process_is_marked_killed(tmp_path, cache_dir):
    tracker = _tracker(tmp_path)
    spec = _small_spec("lqr")
    gone = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True
    )
    dead = f"{this_process().split(':')[0]}:{int(gone.stdout)}:1"
    stale = tracker.client.create_run(
        tracker.experiment_id, tags={TRIAL_KEY_TAG: spec.key(), PROCESS_TAG: dead}
    )
    outcome = run_trial(spec, tracker, TrialRuntime(cache_dir, tmp_path / "models", progress=False))
    assert outcome.status == "finished"
    assert tracker.client.get_run(stale.info.run_id).info.status == KILLED


def test_a_trial_running_in_a_live_process_is_left_to_it(tmp_path, cache_dir):
    tracker = _tracker(tmp_path)
    spec = _small_spec("lqr")
    live = tracker.client.create_run(
        tracker.experiment_id, tags={TRIAL_KEY_TAG: spec.key(), PROCESS_TAG: this_process()}
    )
    outcome = run_trial(spec, tracker, TrialRuntime(cache_dir, tmp_path / "models", progress=False))
    assert outcome.status == "running" and outcome.run_id == live.info.run_id
    assert [r.info.status for r in tracker.runs(spec.key())] == ["RUNNING"]


def _metrics_by_name(cwd):
    runs = Tracker(TrackingSettings(f"sqlite:///{cwd}/mlflow.db")).runs()
    return {
        r.info.run_name: {k: v for k, v in r.data.metrics.items() if "seconds" not in k}
        for r in runs
    }


@pytest.mark.slow
def test_a_sweep_logs_every_trial_a_rerun_skips_them_and_workers_change_nothing(
    tmp_path, cache_dir
):
    parallel, serial = tmp_path / "parallel", tmp_path / "serial"
    parallel.mkdir()
    serial.mkdir()
    sweep = ("arch=u_qrnet,lqr", "ntraj=3,4")
    done = _sweep(parallel, *sweep, "hydra.launcher.n_jobs=2", cache_dir=cache_dir)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    assert "4 finished, 0 skipped" in done.stdout
    assert re.search(r"Joblib\.Parallel\(n_jobs=2,.* is launching 4 jobs", done.stdout)
    tracker = Tracker(TrackingSettings(f"sqlite:///{parallel}/mlflow.db"))
    runs = tracker.runs()
    assert sorted(r.info.run_name for r in runs) == [
        "lqr-van_der_pol-n3-s0",
        "lqr-van_der_pol-n4-s0",
        "u_qrnet-van_der_pol-n3-s0",
        "u_qrnet-van_der_pol-n4-s0",
    ]
    assert all(r.info.status == FINISHED for r in runs)
    assert all(np.isfinite(r.data.metrics["u_relative_mean_l2"]) for r in runs)
    assert (parallel / "data" / "models").is_dir() and (parallel / "mlartifacts").is_dir()
    assert _summary(parallel)["counts"] == {"finished": 4, "skipped": 0, "running": 0, "failed": 0}
    # one parent run, the trials its children, each with its pictures and controller
    (parent,) = tracker.runs_of_kind("sweep")
    assert parent.info.status == FINISHED and parent.data.metrics["trials_finished"] == 4
    assert parent.info.run_name == "sweep van_der_pol: u_qrnet,lqr × n3,4 × s0"
    assert parent.data.params["seed"] == "0" and "ntraj" not in parent.data.params
    assert parent.data.params["eval.mc_count"] == runs[0].data.params["eval.mc_count"]
    assert parent.data.tags["qrlab.command"].startswith("python -m src.run -m ")
    assert "arch=u_qrnet,lqr" in parent.data.tags["qrlab.command"]
    for run in runs:
        assert run.data.tags["mlflow.parentRunId"] == parent.info.run_id
        assert run.data.tags["qrlab.sweep_id"] == parent.data.tags["qrlab.sweep_id"]
        assert run.data.tags["mlflow.source.name"] == "python -m src.run"
        artifacts = {a.path for a in tracker.client.list_artifacts(run.info.run_id)}
        assert artifacts == {"figures", "job", "model", "result.json"}
        job = {a.path for a in tracker.client.list_artifacts(run.info.run_id, "job")}
        assert job == {"job/config.yaml", "job/overrides.yaml", "job/run.log"}
        overrides = tracker.client.download_artifacts(run.info.run_id, "job/overrides.yaml")
        assert f"arch={run.data.params['arch.name']}" in Path(overrides).read_text()
    assert "[sweep] 4/4 trials done (4 run, 0 skipped, 0 failed)" in done.stdout

    rerun = _sweep(parallel, *sweep, cache_dir=cache_dir)
    assert rerun.returncode == 0, rerun.stderr[-3000:]
    assert "0 finished, 4 skipped" in rerun.stdout
    # the sweeper found them finished and launched nothing
    assert "4 of 4 jobs done before, 0 launched" in rerun.stdout
    assert "is launching" not in rerun.stdout
    assert len(tracker.runs()) == 4
    (reattached,) = tracker.runs_of_kind("sweep")  # the same sweep: the same parent
    assert reattached.info.run_id == parent.info.run_id
    assert reattached.info.status == FINISHED and reattached.data.metrics["trials_skipped"] == 4
    assert reattached.data.metrics["trials_done"] == 4  # over both launches
    assert "then open http://127.0.0.1:5000/#/experiments/" in rerun.stdout
    assert "/runs?workflowType=machine_learning&viewStateShareKey=" in rerun.stdout

    one_worker = _sweep(serial, *sweep, "hydra.launcher.n_jobs=1", cache_dir=cache_dir)
    assert one_worker.returncode == 0, one_worker.stderr[-3000:]
    assert re.search(r"Joblib\.Parallel\(n_jobs=1,.* is launching 4 jobs", one_worker.stdout)
    expected, got = _metrics_by_name(parallel), _metrics_by_name(serial)
    assert got.keys() == expected.keys()
    for name, metrics in expected.items():
        assert got[name] == pytest.approx(metrics, nan_ok=True, rel=0, abs=0), name


#: A job whose settings are valid but whose training set cannot be solved (a 10-node mesh):
#: a failure at run time, which the sweep records and goes past.
UNSOLVABLE = "solver.max_nodes=10,1500"


@pytest.mark.slow
def test_a_failed_job_is_recorded_and_the_sweep_goes_on(tmp_path, cache_dir):
    done = _sweep(tmp_path, "arch=u_qrnet", UNSOLVABLE, cache_dir=cache_dir)
    assert done.returncode == 1
    assert "1 finished, 0 skipped (finished before), 1 failed" in done.stdout
    assert "TooManyRejections" in done.stdout
    summary = _summary(tmp_path)
    assert summary["counts"] == {"finished": 1, "skipped": 0, "running": 0, "failed": 1}
    tracker = Tracker(TrackingSettings(f"sqlite:///{tmp_path}/mlflow.db"))
    (failed,) = tracker.runs(status=FAILED)
    assert "max_nodes=10" in failed.data.tags[ERROR_TAG]
    assert any(a.path == "error.txt" for a in tracker.client.list_artifacts(failed.info.run_id))
    (finished,) = tracker.runs(status=FINISHED)
    assert finished.data.params["solver.max_nodes"] == "1500"


@pytest.mark.slow
def test_a_sweep_through_submitit_runs_locally_and_the_slurm_launcher_composes(tmp_path, cache_dir):
    """Submitit is the engine of the cluster launcher (SLURM cannot run here): its local
    executor runs the sweep, failure included; the SLURM launcher's config composes."""
    done = _sweep(
        tmp_path,
        "hydra/launcher=submitit_local",
        "hydra.launcher.timeout_min=10",
        "arch=u_qrnet",
        UNSOLVABLE,
        cache_dir=cache_dir,
    )
    assert done.returncode == 1  # one job failed, and the sweep says so
    counts = _summary(tmp_path)["counts"]
    assert counts == {"finished": 1, "skipped": 0, "running": 0, "failed": 1}
    tracker = Tracker(TrackingSettings(f"sqlite:///{tmp_path}/mlflow.db"))
    assert sorted(r.info.status for r in tracker.runs()) == [FAILED, FINISHED]
    with initialize_config_dir(config_dir=CONF, version_base="1.3"):
        cfg = compose(
            "config",
            overrides=["hydra/launcher=submitit_slurm", "hydra.launcher.partition=cpu"],
            return_hydra_config=True,
        )
    assert cfg.hydra.launcher._target_.endswith("SlurmLauncher")
    assert cfg.hydra.launcher.partition == "cpu"


@pytest.mark.slow
def test_sweeps_started_at_once_on_a_new_store_run_each_trial_once(tmp_path, cache_dir):
    """Two identical sweeps launched together in one folder, on a store that does not exist
    yet: the store is created once (no schema-migration race), every trial has exactly one
    FINISHED run and none is killed while alive (per-trial lock), and each sweep has its own
    folder and summary."""
    command = _sweep_command(
        "arch=u_qrnet,lqr", "ntraj=3", "hydra.launcher.n_jobs=1", cache_dir=cache_dir
    )
    sweeps = [
        subprocess.Popen(
            command,
            cwd=tmp_path,
            env=ENV,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for _ in range(2)
    ]
    outputs = [s.communicate(timeout=600) for s in sweeps]
    for sweep, (out, err) in zip(sweeps, outputs, strict=True):
        assert sweep.returncode == 0, err[-3000:]
        assert "OperationalError" not in out + err
    summaries = sorted(tmp_path.glob("multirun/run/*/*/summary.json"))
    assert len(summaries) == 2 and summaries[0].parent != summaries[1].parent
    counts = [json.loads(p.read_text())["counts"] for p in summaries]
    assert sum(c["finished"] for c in counts) == 2 and sum(c["skipped"] for c in counts) == 2
    runs = Tracker(TrackingSettings(f"sqlite:///{tmp_path}/mlflow.db")).runs()
    assert sorted((r.info.run_name, r.info.status) for r in runs) == [
        ("lqr-van_der_pol-n3-s0", FINISHED),
        ("u_qrnet-van_der_pol-n3-s0", FINISHED),
    ]


def test_the_pre_launch_check_composes_each_job_as_hydra_does(monkeypatch):
    import src.config as config

    jobs = [
        [f"arch={arch}", f"ntraj={n}", f"seed={s}", "eval.mc_radius=1.5", "paths.records_dir=null"]
        for arch in ("lqr", "u_qrnet")
        for n in (3, 4)
        for s in (0, 1)
    ]
    jobs += [["arch=u_qrnet", "+train.extra=1"], ["problem=burgers", "arch.neurons=8"]]
    with initialize_config_dir(config_dir=CONF, version_base="1.3"):
        master = compose("config", overrides=SMALL, return_hydra_config=True)
        full = [config._job_config(master, job) for job in jobs]
        calls = []
        compose_job = config._job_config
        monkeypatch.setattr(
            config, "_job_config", lambda c, o: calls.append(o) or compose_job(c, o)
        )
        fast = [make() for _, make in config.job_configs(master, jobs)]
        compositions = list(calls)
        with pytest.raises(Exception, match="nosuch") as hydra_error:
            compose_job(master, ["nosuch=1"])
        with pytest.raises(hydra_error.type, match="nosuch"):
            [make() for _, make in config.job_configs(master, [["nosuch=1"]])]

    def plain(cfg):  # the job's own settings (the hydra node differs per job by design)
        return OmegaConf.to_container(
            OmegaConf.masked_copy(cfg, [k for k in cfg if k != "hydra"]), resolve=True
        )

    for job, expected, got in zip(jobs, full, fast, strict=True):
        assert plain(got) == plain(expected), job
    # one composition per set of group choices: the two architectures of the sweep, the
    # job with a `+` override, the one with another problem
    assert compositions == [
        ["arch=lqr"],
        ["arch=u_qrnet"],
        ["arch=u_qrnet", "+train.extra=1"],
        ["problem=burgers"],
    ]


def test_a_clean_reading_of_the_checkout_is_kept_and_any_other_read_again(monkeypatch):
    """A worker that once saw a passing file (a store's journal) reads the checkout again at
    its next trial instead of failing every trial after."""
    from src import provenance

    status = {"now": "?? mlflow.db-journal\0"}
    monkeypatch.setattr(provenance, "_clean_reading", None)
    monkeypatch.setattr(
        provenance,
        "_git",
        lambda *args, strip=True: "c0ffee" if args[0] == "rev-parse" else status["now"],
    )
    assert provenance.code_version()["dirty"] is True
    status["now"] = ""
    first = provenance.code_version()
    assert first == {"commit": "c0ffee", "dirty": False, "edited": []}
    first["commit"] = "changed by its caller"  # a copy: the kept reading is untouched
    status["now"] = "?? src/new.py\0"  # a clean reading holds for the process
    assert provenance.code_version() == {"commit": "c0ffee", "dirty": False, "edited": []}


def test_the_protocol_experiments_refuse_a_checkout_with_uncommitted_changes(tmp_path):
    """``require_clean_tree`` (the paper and jac experiments): a clone at a commit passes the
    check; an edited one is refused before any work, exit 2 naming the setting, nothing
    recorded; ``require_clean_tree=false`` lets the development run through the check."""
    clone, root = tmp_path / "clone", Path(CONF).parent
    files = (
        subprocess.run(
            ["git", "-C", str(root), "ls-files", "-z", "-co", "--exclude-standard"],
            capture_output=True,
            check=True,
        )
        .stdout.decode()
        .split("\0")
    )
    for name in filter(None, files):  # the working tree as it is, committed afresh
        if (root / name).is_file():
            (clone / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(root / name, clone / name)
    git = ["git", "-C", str(clone), "-c", "user.name=t", "-c", "user.email=t@t"]
    subprocess.run(["git", "init", "-q", str(clone)], check=True)
    subprocess.run([*git, "add", "-A"], check=True)
    subprocess.run([*git, "commit", "-q", "-m", "the tree"], check=True)
    check = [
        sys.executable,
        "-c",
        "from src.config import check_clean_tree as c; "
        "c({'require_clean_tree': True}); print('clean')",
    ]
    (clone / "experiments" / "van_der_pol" / "trials" / "new-record.json").write_text("{}")
    (clone / "dvc.lock").write_text("schema: '2.0'\n")  # results, not code: still clean
    (clone / "mlflow.db-journal").write_bytes(b"")  # the store mid-write: not code either
    done = subprocess.run(check, cwd=clone, env=ENV, capture_output=True, text=True)
    assert done.returncode == 0 and done.stdout.strip() == "clean", done.stderr
    state = [
        sys.executable,
        "-c",
        "import json; from src.provenance import code_state as s, code_version as v; "
        "print(json.dumps([v()['edited'], s(v())]))",
    ]

    def code_state():
        done = subprocess.run(state, cwd=clone, env=ENV, capture_output=True, text=True)
        assert done.returncode == 0, done.stderr
        return json.loads(done.stdout)

    assert code_state() == [[], "clean"]
    (clone / "conf" / "train" / "lbfgs.yaml").write_text("max_iter: 3\n")  # settings only
    assert code_state() == [["conf/train/lbfgs.yaml"], "settings"]
    (clone / "conf" / "train" / "lbfgs.yaml").unlink()
    subprocess.run([*git, "checkout", "--", "conf"], check=True)
    (clone / "src" / "problems" / "burgers.py").write_text("# edited\n", encoding="utf-8")
    assert code_state() == [["src/problems/burgers.py"], "edited"]
    command = [sys.executable, "-m", "src.run", "experiment=paper_van_der_pol"]
    refused = subprocess.run(command, cwd=clone, env=ENV, capture_output=True, text=True)
    assert refused.returncode == 2
    assert refused.stderr.startswith("invalid settings: require_clean_tree:")
    assert "uncommitted changes (src/problems/burgers.py)" in refused.stderr
    assert not (clone / "mlflow.db").exists() and not (clone / "data").exists()
    status = subprocess.run([*git, "status", "--porcelain"], capture_output=True, text=True)
    changed = sorted(line[3:] for line in status.stdout.splitlines())
    assert changed == [
        "dvc.lock",
        "experiments/van_der_pol/trials/new-record.json",
        "src/problems/burgers.py",
    ]  # nothing written by the refused run
    allowed = subprocess.run(
        [*check[:2], check[2].replace("True", "False")], cwd=clone, env=ENV, capture_output=True
    )
    assert allowed.returncode == 0
