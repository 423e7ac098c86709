"""How a process ends (src/lifetime.py): SIGTERM unwinds as an interrupt, a launcher stops its
workers first, and a sweep's workers end with their launcher however it was killed; their
runs are marked KILLED and the trials' locks released, so the next launch runs them."""

from __future__ import annotations

import contextlib
import os
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pytest

from src.lifetime import Terminated, children, ends_on_sigterm, terminate_as_interrupt
from src.tracking import Tracker, TrackingSettings

ROOT = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "MLFLOW_DISABLE_TELEMETRY": "true", "PYTHONPATH": str(ROOT)}


def test_sigterm_raises_terminated_in_the_main_thread():
    previous = signal.getsignal(signal.SIGTERM)
    try:
        terminate_as_interrupt()
        with pytest.raises(Terminated):
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(5)  # the handler runs at the next bytecode
        assert issubclass(Terminated, KeyboardInterrupt)  # a trial's run ends KILLED
    finally:
        signal.signal(signal.SIGTERM, previous)


def test_the_children_that_would_end_on_sigterm_are_found():
    code = "import signal, time; signal.signal(signal.SIGTERM, signal.SIG_IGN); time.sleep(60)"
    plain = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    ignoring = subprocess.Popen([sys.executable, "-c", code])
    try:
        time.sleep(1.0)
        assert {plain.pid, ignoring.pid} <= set(children())
        assert ends_on_sigterm(plain.pid) and not ends_on_sigterm(ignoring.pid)
        plain.kill()
        plain.wait()
        assert not ends_on_sigterm(plain.pid)  # reaped: gone
    finally:
        for p in (plain, ignoring):
            p.kill()
            p.wait()


#: Two trials that train until stopped (no loss rule: ftol below any change).
LONG_SWEEP = [
    "problem=van_der_pol",
    "arch=u_qrnet,v_nn",
    "ntraj=4",
    "eval.test_ntraj=4",
    "eval.mc_count=4",
    "train.max_iter=30000",
    "train.ftol=1e-300",
    "hydra.launcher.n_jobs=2",
    "progress=false",
]


def _statuses(tracker: Tracker) -> dict[str, list[str]]:
    found: dict[str, list[str]] = {}
    for run in tracker.client.search_runs([tracker.experiment_id]):
        found.setdefault(run.info.run_name, []).append(run.info.status)
    return found


def _launch_and_wait_for_trials(cwd: Path, cache: Path) -> tuple[subprocess.Popen, list[int]]:
    """The long sweep launched in ``cwd``; once both trials run, the launcher and the pids of
    its workers."""
    command = [sys.executable, "-m", "src.run", "-m", *LONG_SWEEP, f"paths.cache_dir={cache}"]
    with open(cwd / "sweep.log", "ab") as log:  # the launcher keeps its own copy
        launcher = subprocess.Popen(command, cwd=cwd, env=ENV, stdout=log, stderr=log)
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline:
        if _running_trials(cwd / "mlflow.db") == 2:
            break
        assert launcher.poll() is None, (cwd / "sweep.log").read_text()[-3000:]
        time.sleep(1.0)
    else:
        launcher.kill()
        pytest.fail("the trials did not start: " + (cwd / "sweep.log").read_text()[-3000:])
    workers = [pid for pid in children(launcher.pid) if b"LokyProcess" in _cmdline(pid)]
    assert len(workers) == 2
    return launcher, workers


def _running_trials(db: Path) -> int:
    """The trial runs marked running, read straight from SQLite (an MLflow client would race
    the launcher's creation of the store's tables)."""
    query = (
        "select count(*) from runs r join tags t on r.run_uuid = t.run_uuid "
        "where t.key = 'qrlab.kind' and t.value = 'trial' and r.status = 'RUNNING'"
    )
    try:
        with contextlib.closing(sqlite3.connect(f"{db.as_uri()}?mode=ro", uri=True)) as con:
            return con.execute(query).fetchone()[0]
    except sqlite3.Error:
        return 0


def _cmdline(pid: int) -> bytes:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return b""


def _gone_within(pids: list[int], seconds: float) -> bool:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        if not any(_cmdline(pid) for pid in pids):
            return True
        time.sleep(0.2)
    return False


@pytest.mark.slow
def test_a_killed_launcher_leaves_no_worker_and_no_running_trial(tmp_path):
    """SIGKILL of the launcher: its workers end within seconds and mark their trials KILLED.
    SIGTERM of the next launch (the trials' locks were released: it runs them again): the
    launcher stops its workers, every run of the sweep ends KILLED, exit status 143."""
    cache = tmp_path / "cache"
    launcher, workers = _launch_and_wait_for_trials(tmp_path, cache)
    launcher.send_signal(signal.SIGKILL)
    launcher.wait()
    assert _gone_within(workers, 10.0), "the workers outlived their launcher"
    tracker = Tracker(TrackingSettings(f"sqlite:///{tmp_path / 'mlflow.db'}"), create=False)
    trials = {k: v for k, v in _statuses(tracker).items() if not k.startswith("sweep ")}
    assert trials == {"u_qrnet-van_der_pol-n4-s0": ["KILLED"], "v_nn-van_der_pol-n4-s0": ["KILLED"]}

    launcher, workers = _launch_and_wait_for_trials(tmp_path, cache)
    launcher.send_signal(signal.SIGTERM)
    assert launcher.wait(timeout=60) == 128 + signal.SIGTERM
    assert _gone_within(workers, 5.0)
    statuses = _statuses(tracker)
    assert {k: sorted(v) for k, v in statuses.items()} == {
        "u_qrnet-van_der_pol-n4-s0": ["KILLED", "KILLED"],
        "v_nn-van_der_pol-n4-s0": ["KILLED", "KILLED"],
        next(k for k in statuses if k.startswith("sweep ")): ["KILLED"],
    }
