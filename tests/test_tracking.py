"""The MLflow store (src/tracking): what it refuses, what it never creates, what it reads
back. Real SQLite stores in temporary folders."""

import math
import subprocess
import sys

import pytest
from mlflow.entities import RunStatus

from src.tracking import Tracker, TrackingSettings, results_table, run_metrics
from src.tracking.tags import PROCESS_TAG, TRIAL_KEY_TAG, process_gone, this_process

FINISHED, KILLED = (RunStatus.to_string(s) for s in (RunStatus.FINISHED, RunStatus.KILLED))


def _settings(path, experiment="test"):
    return TrackingSettings(f"sqlite:///{path}", experiment, (path.parent / "art").as_uri())


def _store_with_a_run(path):
    tracker = Tracker(_settings(path))
    with tracker.start("k1", "u_qrnet-burgers-n8-s0", {"arch": "u_qrnet"}) as run:
        run.log_params({"arch": {"name": "u_qrnet"}, "problem": {"name": "burgers"}})
        run.log_params({"ntraj": 8, "seed": 0})
        run.log_metrics({"worst_final_norm": math.inf, "max_real_eigenvalue": -math.inf})
    return tracker


def test_an_empty_or_damaged_store_is_refused_not_replaced(tmp_path):
    db = tmp_path / "mlflow.db"
    db.touch()
    with pytest.raises(
        ValueError, match=r"tracking\.uri: the MLflow store .* is empty \(0 bytes\)"
    ):
        Tracker(_settings(db))
    assert db.stat().st_size == 0  # not made into a new store
    good = tmp_path / "good.db"
    _store_with_a_run(good)
    data = good.read_bytes()
    for damaged in (data[: len(data) // 2], b"not a database at all" * 100):
        db.write_bytes(damaged)
        with pytest.raises(ValueError, match=r"tracking\.uri: the MLflow store .* is unreadable"):
            Tracker(_settings(db))
        assert db.read_bytes() == damaged


def test_readers_create_neither_store_nor_experiment(tmp_path):
    db = tmp_path / "mlflow.db"
    with pytest.raises(ValueError, match=r"tracking\.uri: no MLflow store at"):
        Tracker(_settings(db), create=False)
    assert not db.exists()
    _store_with_a_run(db)
    with pytest.raises(ValueError, match=r"tracking\.experiment: no experiment 'tset' .*test"):
        Tracker(_settings(db, "tset"), create=False)
    names = [e.name for e in Tracker(_settings(db)).client.search_experiments()]
    assert "tset" not in names


def test_infinite_metrics_read_back_infinite(tmp_path):
    tracker = _store_with_a_run(tmp_path / "mlflow.db")
    (run,) = tracker.runs()
    assert run.data.metrics["worst_final_norm"] == sys.float_info.max  # what MLflow stores
    assert run_metrics(run)["worst_final_norm"] == math.inf
    assert run_metrics(run)["max_real_eigenvalue"] == -math.inf
    table = results_table(tracker)
    assert table.loc[0, "worst_final_norm"] == math.inf


def test_an_analysis_attaches_to_a_run_only_where_the_store_has_it(tmp_path):
    tracker = _store_with_a_run(tmp_path / "mlflow.db")
    (run,) = tracker.runs()
    tracker.attach(run.info.run_id).log_metrics({"ultimate_bound/ratio": 0.5})
    assert tracker.client.get_run(run.info.run_id).data.metrics["ultimate_bound/ratio"] == 0.5
    assert tracker.attach("0" * 32) is None  # a record's run from another store


def test_unknown_store_schemes_are_refused():
    with pytest.raises(
        ValueError, match=r"tracking\.uri: no MLflow tracking store for scheme 'foo'"
    ):
        TrackingSettings("foo://bar")
    with pytest.raises(ValueError, match=r"tracking\.experiment: must be a string"):
        TrackingSettings("sqlite:///x.db", experiment=3)


def test_a_running_run_is_killed_only_when_its_process_is_gone(tmp_path):
    tracker = Tracker(_settings(tmp_path / "mlflow.db"))
    done = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True
    )
    dead = this_process().split(":")[0] + f":{int(done.stdout)}:1"
    assert process_gone(dead) and not process_gone(this_process())
    assert not process_gone("elsewhere.example:1:1")  # another host: cannot tell, alive
    assert process_gone("")  # a run from before the tag
    live = tracker.client.create_run(
        tracker.experiment_id, tags={TRIAL_KEY_TAG: "k", PROCESS_TAG: this_process()}
    )
    stale = tracker.client.create_run(
        tracker.experiment_id, tags={TRIAL_KEY_TAG: "k", PROCESS_TAG: dead}
    )
    assert tracker.running_run("k").info.run_id == live.info.run_id
    assert tracker.client.get_run(stale.info.run_id).info.status == KILLED
    assert tracker.client.get_run(live.info.run_id).info.status == "RUNNING"
