"""What a trial leaves in MLflow beyond its numbers, in a real SQLite store: pictures, the
controller as a ``pyfunc`` model, its data sets as dataset inputs, MLflow's standard tags; the
experiment's kind; the sweep bookkeeping (ids, progress) and the analysis's headline metrics."""

import json
import os
import subprocess
import sys
import warnings
from pathlib import Path

import mlflow
import numpy as np
import pandas as pd
import pytest
from conftest import small_trial_spec

from src.analysis import headline_metrics
from src.control import solve_lqr
from src.models import Scaling, make_controller
from src.problems import make_problem
from src.progress import SweepProgress, format_seconds, progress_line
from src.run import sweep_id
from src.tracking import Tracker, TrackingSettings
from src.tracking.controller_model import save_controller_model
from src.tracking.tags import EXPERIMENT_KIND, EXPERIMENT_KIND_TAG, KIND_TAG
from src.trial import TrialRuntime, run_trial

ARCHS = ("v_nn", "qrnet", "sqrnet", "lambda_nn", "lambda_qrnet", "u_nn", "u_qrnet", "lqr")


def _saved(arch: str, folder, n: int):
    """A Van der Pol controller of ``arch`` (untrained, seed 3) saved as a pyfunc model in
    ``folder``, with ``n`` states of its problem."""
    problem = make_problem("van_der_pol")
    lqr = solve_lqr(problem)
    x = problem.sample_initial_conditions(np.random.default_rng(0), n)
    scaling = Scaling.from_data(x, 2.0 * x @ lqr.P, lqr.control(x), lqr.value(x))
    controller = make_controller(arch, problem, lqr, scaling, seed=3)
    save_controller_model(controller, folder, x[:3])
    return problem, controller, x


@pytest.mark.parametrize("arch", ARCHS)
def test_the_pyfunc_controller_reproduces_the_controller(tmp_path, arch):
    problem, controller, x = _saved(arch, tmp_path / "controller", 40)
    loaded = mlflow.pyfunc.load_model(str(tmp_path / "controller"))
    for n in (1, 7, 40):  # rebuilt from its model file: the same computation, any batch
        np.testing.assert_array_equal(loaded.predict(x[:n]), controller.control(x[:n]))
    inputs = loaded.metadata.get_input_schema().inputs
    assert [c.type.name for c in inputs] == ["double"] * problem.n_states
    outputs = loaded.metadata.get_output_schema().inputs
    assert len(outputs) == problem.n_controls


def test_the_pyfunc_controller_takes_a_batch_in_every_form(tmp_path):
    _, controller, x = _saved("u_qrnet", tmp_path / "controller", 5)
    loaded = mlflow.pyfunc.load_model(str(tmp_path / "controller"))
    x32 = x.astype(np.float32)
    forms = {
        "float32": (x32, x32),
        "list": (x.tolist(), x),
        "DataFrame": (pd.DataFrame(x, columns=["a", "b"]), x),  # columns by position
        "one row": (x[None, 0], x[:1]),
    }
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # torch's non-writable array warning among them
        for name, (given, states) in forms.items():
            u = loaded.predict(given)
            np.testing.assert_array_equal(
                u, controller.control(np.asarray(states, np.float64)), err_msg=name
            )


#: Loads the pyfunc model at argv[1] with every pickle loader (and torch's) made to raise.
NO_PICKLE = """
import pickle, sys
import numpy as np
import torch

def refuse(*args, **kwargs):
    raise RuntimeError("pickle used")

class Refusing(pickle.Unpickler):
    def __init__(self, *args, **kwargs):
        refuse()


pickle.load = pickle.loads = torch.load = refuse
pickle.Unpickler = Refusing
import mlflow

model = mlflow.pyfunc.load_model(sys.argv[1])
print(model.predict(np.zeros((2, 2))).shape)
"""


def test_loading_the_pyfunc_controller_runs_no_pickle(tmp_path):
    _saved("u_qrnet", tmp_path / "controller", 10)
    env = {**os.environ, "MLFLOW_DISABLE_TELEMETRY": "true"}
    done = subprocess.run(
        [sys.executable, "-c", NO_PICKLE, str(tmp_path / "controller")],
        cwd=tmp_path,  # outside the checkout
        env={k: v for k, v in env.items() if k != "PYTHONPATH"},
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    assert done.stdout.strip().endswith("(2, 1)")


@pytest.fixture(scope="module")
def trial(tmp_path_factory):
    """One small Van der Pol trial of a value model, run in this process."""
    root = tmp_path_factory.mktemp("mlflow-trial")
    tracker = Tracker(TrackingSettings(f"sqlite:///{root}/mlflow.db", "t", (root / "a").as_uri()))
    spec = small_trial_spec("qrnet", seed=0, max_iter=30)
    outcome = run_trial(
        spec, tracker, TrialRuntime(root / "cache", root / "models", progress=False)
    )
    assert outcome.status == "finished", outcome.error
    return tracker, outcome, root


def test_a_trial_run_has_its_pictures_and_a_loadable_controller(trial, monkeypatch):
    tracker, outcome, root = trial
    monkeypatch.setenv("MLFLOW_TRACKING_URI", tracker.settings.uri)  # what runs:/ reads
    client = tracker.client
    figures = {a.path for a in client.list_artifacts(outcome.run_id, "figures")}
    assert figures == {
        f"figures/{name}.png"
        for name in ("spectrum", "monte_carlo_final_norms", "worst_trajectory", "training_loss")
    }
    for path in figures:
        local = Path(client.download_artifacts(outcome.run_id, path, str(root)))
        assert local.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    controller = mlflow.pyfunc.load_model(f"runs:/{outcome.run_id}/controller")
    from src.models.io import load_controller

    (model_file,) = Path(client.download_artifacts(outcome.run_id, "model", str(root))).glob("*")
    model = load_controller(model_file, make_problem("van_der_pol"))
    x = make_problem("van_der_pol").sample_initial_conditions(np.random.default_rng(5), 25)
    np.testing.assert_allclose(controller.predict(x), model.control(x), rtol=0, atol=1e-12)


def test_the_controller_is_the_runs_logged_model_and_registered(trial, monkeypatch):
    tracker, outcome, _ = trial
    monkeypatch.setenv("MLFLOW_TRACKING_URI", tracker.settings.uri)
    client = tracker.client
    (logged,) = client.search_logged_models([tracker.experiment_id])
    assert (logged.name, logged.source_run_id, str(logged.status)) == (
        "controller",
        outcome.run_id,
        "READY",
    )
    assert logged.params["arch"] == "qrnet" and logged.params["ntraj"] == "3"
    run = client.get_run(outcome.run_id)
    assert [o.model_id for o in run.outputs.model_outputs] == [logged.model_id]
    # the figures of merit are the model's metrics too (the Models tab's columns)
    linked = {m.key: m.value for m in logged.metrics}
    assert linked["u_relative_mean_l2"] == run.data.metrics["u_relative_mean_l2"]
    (version,) = client.search_model_versions("name = 'van_der_pol-qrnet-n3-s0'")
    assert version.source == logged.artifact_location and version.run_id == outcome.run_id
    x = make_problem("van_der_pol").sample_initial_conditions(np.random.default_rng(5), 4)
    by_id = mlflow.pyfunc.load_model(f"models:/{logged.model_id}").predict(x)
    by_name = mlflow.pyfunc.load_model("models:/van_der_pol-qrnet-n3-s0/1").predict(x)
    np.testing.assert_array_equal(by_id, by_name)


def test_a_trial_run_names_its_data_sets_source_and_kind(trial):
    tracker, outcome, _ = trial
    run = tracker.client.get_run(outcome.run_id)
    inputs = {
        next(t.value for t in d.tags if t.key == "mlflow.data.context"): d.dataset
        for d in run.inputs.dataset_inputs
    }
    assert set(inputs) == {"training", "test", "monte_carlo"}
    assert inputs["training"].name == "van_der_pol-train-s0-n3"
    assert inputs["test"].name == "van_der_pol-test-s0-n6"
    assert inputs["monte_carlo"].name == "van_der_pol-montecarlo-s0-n6-r1.2"
    # the digest is the cache key's and the size: the folder the set was read from
    for dataset in inputs.values():
        digest, size = dataset.digest.rsplit("-n", 1)
        source = Path(json.loads(dataset.source)["uri"])
        assert source.parent.name.endswith(digest) and source.name == f"ntraj{size}.npz"
    assert json.loads(inputs["training"].profile)["trajectories"] == 3
    tags = run.data.tags
    assert tags[KIND_TAG] == "trial" and tags["mlflow.source.type"] == "LOCAL"
    assert tags["mlflow.source.name"] and tags["mlflow.user"]
    experiment = tracker.client.get_experiment(tracker.experiment_id)
    assert experiment.tags[EXPERIMENT_KIND_TAG] == EXPERIMENT_KIND
    assert "u_relative_mean_l2" in experiment.tags["mlflow.note.content"]


def test_a_reopened_sweep_is_the_same_run(tmp_path):
    tracker = Tracker(TrackingSettings(f"sqlite:///{tmp_path}/mlflow.db"))
    first = tracker.open_sweep("abc", "sweep-abc", {"qrlab.command": "one"})
    tracker.close(first, failed=True)
    again = tracker.open_sweep("abc", "sweep-abc", {"qrlab.command": "two"})
    assert again.run_id == first.run_id
    run = tracker.client.get_run(again.run_id)
    assert run.info.status == "RUNNING" and run.data.tags["qrlab.command"] == "two"
    other = tracker.open_sweep("abd", "sweep-abd", {})
    assert other.run_id != first.run_id
    assert tracker.runs() == []  # sweeps are not trials
    assert {r.info.run_id for r in tracker.runs_of_kind("sweep")} == {first.run_id, other.run_id}


def test_a_sweep_id_names_its_trials_whatever_their_order():
    assert sweep_id(["b", "a"], ["x=1"]) == sweep_id(["a", "b"], ["y=2"])
    assert sweep_id(["a", "b"], []) != sweep_id(["a", "c"], [])
    assert sweep_id([], ["ntraj=8", "arch=v_nn"]) == sweep_id([], ["arch=v_nn", "ntraj=8"])


def test_progress_counts_and_extrapolates_from_the_trials_that_ran():
    counts = {"finished": 3, "skipped": 5, "failed": 1}
    line = progress_line(counts, 20, 90.0)
    # 4 trials ran in 90 s: the 11 left take 11 × 22.5 s
    assert line == ("9/20 trials done (3 run, 5 skipped, 1 failed), 1m 30s elapsed, ETA 4m 08s")
    assert progress_line({"skipped": 2}, 4, 1.0).endswith("1s elapsed")  # no pace yet
    assert "ETA" not in progress_line({"finished": 4}, 4, 10.0)
    assert format_seconds(3725) == "1h 02m" and format_seconds(42.4) == "42s"


def test_progress_is_printed_as_outcomes_appear(tmp_path):
    lines = []
    progress = SweepProgress(tmp_path, 2, "outcome.json", lines.append, poll_seconds=0.01)
    progress.start()
    for job, status in enumerate(("finished", "skipped")):
        (tmp_path / str(job)).mkdir()
        (tmp_path / str(job) / "outcome.json").write_text(json.dumps({"status": status}))
    progress.stop()
    assert lines[-1].startswith("[sweep] 2/2 trials done (1 run, 1 skipped, 0 failed)")
    assert len(lines) == len(set(lines))  # a line per change, not per look


def test_headline_metrics_are_the_summary_by_architecture_and_size():
    summary = pd.DataFrame(
        {
            "arch": ["u_qrnet", "u_qrnet", "v_nn"],
            "ntraj": [8, 16, 8],
            "trials": [10, 10, 9],
            "median_relative_error": [0.05, 0.03, 0.07],
            "median_train_seconds": [20.0, 30.0, 40.0],
            "fraction_locally_stable": [1.0, 1.0, 0.2],
            "fraction_mc_stable": [1.0, 1.0, 0.0],
            "median_mean_extra_cost_stable": [1.5, 0.5, np.nan],
        }
    )
    metrics = headline_metrics(summary, ["holds", "holds", "undecided"])
    assert metrics["u_qrnet"]["n16"]["median_relative_error"] == 0.03
    assert metrics["v_nn"]["n8"] == {
        "trials": 9,
        "median_relative_error": 0.07,
        "median_train_seconds": 40.0,
        "fraction_locally_stable": 0.2,
        "fraction_mc_stable": 0.0,
        "median_mean_extra_cost_stable": None,
    }
    assert metrics["claims"] == {"holds": 2, "undecided": 1}
    json.dumps(metrics, allow_nan=False)  # what DVC reads: strict JSON


@pytest.mark.slow
def test_the_mlflow_server_serves_a_sweep_as_parent_and_children(trial):
    """What the UI's runs page reads, through a real ``mlflow server`` over the store: the
    experiment's kind, the parent run and its children with the figures of merit (the
    browser check itself is ``tests/browser/mlflow_ui.py``)."""
    import urllib.request

    sys.path.insert(0, str(Path(__file__).parent / "browser"))
    from mlflow_ui import FIGURES_OF_MERIT, free_port, start_server

    tracker, outcome, _ = trial
    parent = tracker.open_sweep("rest-check", "sweep-rest", {"qrlab.command": "check"})
    tracker.client.set_tag(outcome.run_id, "mlflow.parentRunId", parent.run_id)
    tracker.close(parent, failed=False)
    port = free_port()
    server = start_server(tracker.settings.uri, port)
    base = f"http://127.0.0.1:{port}"

    def call(path: str, body: dict | None = None) -> dict:
        data = None if body is None else json.dumps(body).encode()
        headers = {"Content-Type": "application/json"}
        method = "POST" if data else "GET"
        request = urllib.request.Request(base + path, data, headers, method=method)
        with urllib.request.urlopen(request, timeout=30) as response:
            return json.loads(response.read())

    try:
        experiment = call(f"/api/2.0/mlflow/experiments/get?experiment_id={tracker.experiment_id}")
        tags = {t["key"]: t["value"] for t in experiment["experiment"]["tags"]}
        assert tags[EXPERIMENT_KIND_TAG] == EXPERIMENT_KIND
        found = call(
            "/api/2.0/mlflow/runs/search",
            {
                "experiment_ids": [tracker.experiment_id],
                "filter": f"tags.`mlflow.parentRunId` = '{parent.run_id}'",
            },
        )
        (child,) = found["runs"]
        assert child["info"]["run_id"] == outcome.run_id
        metrics = {m["key"] for m in child["data"]["metrics"]}
        assert set(FIGURES_OF_MERIT) <= metrics
        assert {i["dataset"]["name"] for i in child["inputs"]["dataset_inputs"]} >= {
            "van_der_pol-train-s0-n3"
        }
        with urllib.request.urlopen(base + "/", timeout=30) as page:
            assert page.status == 200 and b"<html" in page.read().lower()
    finally:
        server.terminate()
        server.wait(timeout=30)
