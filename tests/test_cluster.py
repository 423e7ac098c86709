"""Sweeps beyond one process, on the real engines started by :mod:`services`: a SLURM
cluster (slurmctld, slurmd and accounting) through Hydra's submitit launcher, and workers on
two hosts sharing a tracking server (PostgreSQL behind ``mlflow server``) and a lock folder.
The second host is this machine under another name (a UTS namespace: ``unshare --uts``), so
that its processes cannot be seen from the first as a host's own would be."""

import os
import shutil
import signal
import socket
import subprocess
import sys
import time

import pytest
from conftest import SMALL
from mlflow.entities import RunStatus
from services import slurm_cluster, tracking_server

from src.tracking import Tracker, TrackingSettings
from src.tracking.tags import PROCESS_TAG, TRIAL_KEY_TAG

FINISHED, KILLED = (RunStatus.to_string(s) for s in (RunStatus.FINISHED, RunStatus.KILLED))
HOST = socket.gethostname()
#: Training that lasts until it is stopped.
LONG = ["train.max_iter=100000", "train.ftol=1e-30"]


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    with slurm_cluster(tmp_path_factory.mktemp("slurm")) as running:
        yield running


def _sweep(cluster, cwd, *overrides, wait=True):
    command = [
        sys.executable,
        "-m",
        "src.run",
        "-m",
        *SMALL,
        "hydra/launcher=submitit_slurm",
        f"hydra.launcher.partition={cluster.partition}",
        "hydra.launcher.cpus_per_task=1",
        "hydra.launcher.timeout_min=10",
        *overrides,
    ]
    env = {**cluster.env, "MLFLOW_DISABLE_TELEMETRY": "true"}
    if not wait:
        return subprocess.Popen(command, cwd=cwd, env=env, stdout=subprocess.PIPE, text=True)
    return subprocess.run(command, cwd=cwd, env=env, capture_output=True, text=True, timeout=600)


def _runs(cwd):
    """Each trial's newest run's status, by trial name."""
    tracker = Tracker(TrackingSettings(f"sqlite:///{cwd}/mlflow.db"), create=False)
    newest = {}
    for run in tracker.runs():  # newest first
        newest.setdefault(run.info.run_name, run.info.status)
    return newest


def _statuses(cwd):
    tracker = Tracker(TrackingSettings(f"sqlite:///{cwd}/mlflow.db"), create=False)
    return sorted(run.info.status for run in tracker.runs())


@pytest.mark.slow
def test_a_sweep_runs_as_slurm_jobs_and_a_cancelled_job_is_redone(cluster, tmp_path):
    """Each trial a SLURM job (sacct: COMPLETED); a rerun finds them finished and submits no
    job; a job cancelled with ``scancel`` mid-training leaves its run KILLED (not a stale
    RUNNING), fails the sweep (exit 1), and the next sweep trains that trial again, with a job
    for each trial still to be done and none for a finished one."""
    done = _sweep(cluster, tmp_path, "arch=u_qrnet,lqr", "seed=0")
    assert done.returncode == 0, done.stderr[-3000:]
    jobs = cluster.jobs(settled=True)
    assert sorted(jobs.values()) == ["COMPLETED", "COMPLETED"], jobs
    assert _runs(tmp_path) == {
        "u_qrnet-van_der_pol-n3-s0": FINISHED,
        "lqr-van_der_pol-n3-s0": FINISHED,
    }
    again = _sweep(cluster, tmp_path, "arch=u_qrnet,lqr", "seed=0")
    assert again.returncode == 0 and "0 finished, 2 skipped" in again.stdout
    assert cluster.jobs(settled=True) == jobs  # the rerun submitted no job

    sweep = _sweep(cluster, tmp_path, "arch=v_nn", "seed=1", *LONG, wait=False)
    name = "v_nn-van_der_pol-n3-s1"
    deadline = time.monotonic() + 300
    while _runs(tmp_path).get(name) != RunStatus.to_string(RunStatus.RUNNING):
        assert time.monotonic() < deadline and sweep.poll() is None, "the trial never started"
        time.sleep(1)
    time.sleep(3)  # in training
    (job,) = [j for j, state in cluster.jobs().items() if state == "RUNNING"]
    subprocess.run(["scancel", job], env=cluster.env, check=True)
    sweep.communicate(timeout=300)
    assert sweep.returncode == 1  # the sweep says a job failed...
    assert cluster.jobs(settled=True)[job] == "CANCELLED"
    assert _runs(tmp_path)[name] == KILLED  # ...and the store says the trial did not finish
    redo = _sweep(cluster, tmp_path, "arch=v_nn,lqr", "seed=1,0")
    assert redo.returncode == 0, redo.stderr[-3000:]
    assert "3 finished, 1 skipped" in redo.stdout  # lqr s0 finished before: no job
    assert len(cluster.jobs(settled=True)) == len(jobs) + 1 + 3
    assert _runs(tmp_path)[name] == FINISHED
    assert _statuses(tmp_path) == [FINISHED] * 5 + [KILLED]


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    with tracking_server(tmp_path_factory.mktemp("server")) as running:
        yield running


def _worker(server, root, folder, *overrides, host=None):
    """A sweep in its own folder ``root/folder``, on this machine or (``host``) as if on
    another host of that name, tracked to ``server`` with the locks and the data cache in
    ``root``."""
    cwd = root / folder
    cwd.mkdir(exist_ok=True)
    command = [sys.executable, "-m", "src.run", "-m", *SMALL, "hydra.launcher.n_jobs=1"]
    command += [f"tracking.uri={server.uri}", f"tracking.lock_dir={root / 'locks'}"]
    command += [f"paths.cache_dir={root / 'cache'}", *overrides]
    if host is not None:
        command = ["unshare", "--uts", "sh", "-c", f'hostname {host} && exec "$@"', "sh", *command]
    env = {**os.environ, "MLFLOW_DISABLE_TELEMETRY": "true"}
    return subprocess.Popen(
        command, cwd=cwd, env=env, stdout=subprocess.PIPE, text=True, start_new_session=True
    )


def _server_runs(server):
    tracker = Tracker(TrackingSettings(server.uri), create=False)
    return tracker.runs()


@pytest.mark.slow
def test_workers_on_two_hosts_through_a_tracking_server_run_each_trial_once(server, tmp_path):
    """Four sweeps of the same three trials at once, two on each host, through the server:
    exactly one FINISHED run per trial key and none killed while live (the shared lock
    folder); then a worker of the second host killed mid-training leaves a RUNNING run that
    the first host's next sweep marks KILLED and redoes (the lock's holder knows the run's
    process is gone, though it cannot see it)."""
    if os.getuid() != 0 or shutil.which("unshare") is None:
        pytest.skip("a second host name needs root and unshare (util-linux)")
    trials = ["arch=u_qrnet,lqr,v_nn", "seed=0"]
    workers = [
        _worker(server, tmp_path, "a1", *trials),
        _worker(server, tmp_path, "b1", *trials, host="node-b"),
        _worker(server, tmp_path, "a2", *trials),
        _worker(server, tmp_path, "b2", *trials, host="node-b"),
    ]
    for worker in workers:
        worker.communicate(timeout=600)
        assert worker.returncode == 0
    runs = _server_runs(server)
    keys = {run.data.tags[TRIAL_KEY_TAG] for run in runs}
    assert len(keys) == 3
    assert sorted(r.info.status for r in runs) == [FINISHED] * 3  # one run per key, none killed
    assert {r.data.tags[PROCESS_TAG].split(":")[0] for r in runs} <= {"node-b", HOST}

    slow = ["arch=u_nn", "seed=0", "train.max_iter=3000", "train.ftol=1e-30"]  # 20 s or so
    victim = _worker(server, tmp_path, "b3", *slow, host="node-b")
    name = "u_nn-van_der_pol-n3-s0"
    deadline = time.monotonic() + 300
    while not [r for r in _server_runs(server) if r.info.run_name == name]:
        assert time.monotonic() < deadline and victim.poll() is None, "the trial never started"
        time.sleep(1)
    time.sleep(3)  # in training
    os.killpg(victim.pid, signal.SIGKILL)  # the node fails: nothing unwinds
    victim.wait(timeout=60)
    (stale,) = [r for r in _server_runs(server) if r.info.run_name == name]
    assert stale.info.status == RunStatus.to_string(RunStatus.RUNNING)
    redo = _worker(server, tmp_path, "a3", *slow)
    redo.communicate(timeout=600)
    assert redo.returncode == 0
    statuses = sorted(r.info.status for r in _server_runs(server) if r.info.run_name == name)
    assert statuses == [FINISHED, KILLED]
