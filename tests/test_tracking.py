"""The MLflow store (src/tracking): what it refuses, what it never creates, what it reads
back. Real SQLite stores in temporary folders."""

import dataclasses
import math
import subprocess
import sys

import pytest
from mlflow.entities import RunStatus

from src.tracking import Tracker, TrackingSettings, results_table, run_metrics
from src.tracking.location import check_store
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


def test_under_a_shared_lock_folder_a_run_of_another_host_is_known_dead(tmp_path):
    """The trial's lock in ``tracking.lock_dir`` is held by the only live process of its key
    on any node sharing the folder: a RUNNING run of another host, seen by the lock's holder,
    is stale and marked KILLED; without a shared folder it counts as alive."""
    elsewhere = "node-b.example:1234:99"
    local = Tracker(_settings(tmp_path / "mlflow.db"))
    run = local.client.create_run(
        local.experiment_id, tags={TRIAL_KEY_TAG: "k", PROCESS_TAG: elsewhere}
    )
    assert local.running_run("k").info.run_id == run.info.run_id  # cannot tell: alive
    locks = tmp_path / "shared-locks"
    shared = Tracker(dataclasses.replace(_settings(tmp_path / "mlflow.db"), lock_dir=str(locks)))
    assert shared.lock_dir == locks
    with shared.trial_lock("k"):
        assert shared.running_run("k") is None
    assert local.client.get_run(run.info.run_id).info.status == KILLED
    assert (locks / f"trial-{shared.experiment_id}-k.lock").exists()


def test_a_store_other_than_sqlite_needs_a_lock_folder(tmp_path):
    """A server or database store has no file to put locks beside: a trial runner refuses it
    without ``tracking.lock_dir`` (a reader needs none), and takes a writable folder."""
    url = "postgresql+psycopg://qrlab@127.0.0.1:1/mlflow"
    with pytest.raises(ValueError, match=r"tracking\.lock_dir: a store at postgresql"):
        check_store(TrackingSettings(url))
    check_store(TrackingSettings(url), create=False)
    check_store(TrackingSettings(url, lock_dir=str(tmp_path)))
    (tmp_path / "a_file").write_text("")
    with pytest.raises(ValueError, match=r"tracking\.lock_dir: .* is a file"):
        check_store(TrackingSettings(url, lock_dir=str(tmp_path / "a_file")))
    settings = TrackingSettings.from_dict({"uri": url, "lock_dir": "locks"}, tmp_path)
    assert settings.lock_dir == str(tmp_path / "locks")


def test_a_busy_tracking_server_is_waited_for_and_an_absent_one_refused_at_once():
    import socket
    import time

    from src.settings import SettingsError
    from src.tracking.location import check_server

    with socket.socket() as listener:  # takes connections (the kernel's backlog), never answers
        listener.bind(("127.0.0.1", 0))
        listener.listen(8)
        port = listener.getsockname()[1]
        start = time.monotonic()
        with pytest.raises(
            SettingsError, match=r"tracking.uri: no MLflow server answers.*timed out"
        ):
            check_server(f"http://127.0.0.1:{port}", timeout=0.2, patience=1.0)
        assert time.monotonic() - start >= 1.0  # probed again while it did not answer
    start = time.monotonic()
    with pytest.raises(SettingsError, match=r"tracking.uri: no MLflow server answers.*refused"):
        check_server(f"http://127.0.0.1:{port}", timeout=0.2, patience=30.0)
    assert time.monotonic() - start < 1.0  # nothing listens: no waiting
