"""Fault injection: trials killed (SIGKILL) at random points of their stages, each followed by a
rerun, end as an uninterrupted run does; a full disk is a clear error that damages nothing.
Real processes, a real store, real BVP solves (two solver workers each)."""

from __future__ import annotations

import collections
import contextlib
import fcntl
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from src.data.dataset import CorruptCacheFile, load_dataset
from src.models.io import load_model_file
from src.tracking import Tracker, TrackingSettings
from src.tracking.records import read_records

ROOT = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "MLFLOW_DISABLE_TELEMETRY": "true", "PYTHONPATH": str(ROOT)}
#: One small trial per seed: its own training set, model and record.
TRIAL = [
    "problem=van_der_pol",
    "arch=u_qrnet",
    "ntraj=3",
    "eval.test_ntraj=4",
    "eval.mc_count=4",
    "train.max_iter=1200",
    "train.ftol=1e-300",  # every iteration: a training stage long enough to be hit
    "n_jobs=2",
    "progress=false",
    "paths.cache_dir=cache",
    "paths.records_dir=records",
]
SEEDS = (0, 1, 2)
KILLS_PER_SEED = 7  # seeds are added until 7 per seed of SEEDS have come
#: A kill comes after this fraction of the seed's uninterrupted run time, drawn uniformly.
DELAY = (0.2, 0.95)


def _command(seed: int, *extra: str) -> list[str]:
    return [sys.executable, "-m", "src.run", *TRIAL, f"seed={seed}", *extra]


def _run(cwd: Path, seed: int, *extra: str) -> subprocess.CompletedProcess:
    command = _command(seed, *extra)
    return subprocess.run(command, cwd=cwd, env=ENV, capture_output=True, text=True, timeout=600)


def _stage(cwd: Path, seed: int) -> str:
    """How far the trial of ``seed`` had come when it was killed, from what is on disk."""
    name = f"u_qrnet-van_der_pol-n3-s{seed}"
    if list((cwd / "records").glob(f"{name}-*.json")):
        return "after the record"
    if list((cwd / "data" / "models").glob(f"{name}-*.safetensors")):
        return "evaluation and logging"
    if list((cwd / "cache" / "van_der_pol" / "train").glob(f"seed{seed}-*/ntraj3.npz")):
        return "training"
    return "start-up and data"


def _metrics(cwd: Path) -> dict[str, dict]:
    """Each record's figures (clocks left out) and model file digest, by trial."""
    return {
        r["name"]: {
            "metrics": {k: v for k, v in r["metrics"].items() if "seconds" not in k},
            "model": r["model"]["sha256"],
            "data": r["data"],
        }
        for r in read_records(cwd / "records")
    }


def _processes_in(folder: Path) -> list[int]:
    """Processes (but this one) whose working folder is under ``folder``."""
    found = []
    for proc in Path("/proc").glob("[0-9]*"):
        with contextlib.suppress(OSError):
            if int(proc.name) != os.getpid() and Path(os.readlink(proc / "cwd")).is_relative_to(
                folder
            ):
                found.append(int(proc.name))
    return found


def _held_locks(folder: Path) -> list[Path]:
    held = []
    for path in [*folder.rglob("*.lock"), *folder.rglob(".lock")]:
        with open(path, "a") as f:
            try:
                fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
                fcntl.flock(f, fcntl.LOCK_UN)
            except BlockingIOError:
                held.append(path)
    return held


def _corrupt_files(folder: Path) -> list[str]:
    """Every assembled set, model file and record under ``folder`` that does not read back."""
    bad = []
    for path in folder.rglob("ntraj*.npz"):
        try:
            load_dataset(path)
        except CorruptCacheFile as exc:
            bad.append(str(exc))
    for path in folder.rglob("*.safetensors"):
        try:
            load_model_file(path)
        except ValueError as exc:
            bad.append(str(exc))
    try:
        read_records(folder / "records")
    except ValueError as exc:
        bad.append(str(exc))
    return bad


def _kill_at_random_points(cwd: Path, seed: int, seconds: float, rng, stages) -> int:
    """Start the trial of ``seed`` again and again in ``cwd``, each time SIGKILLed after a
    random fraction of how long a start takes now (``seconds`` at first: an uninterrupted
    run; then what the last start that outran its kill took), until two kills have come
    after its record was written; the number of kills."""
    kills = after_record = 0
    while after_record < 2 and kills < 3 * KILLS_PER_SEED:
        start = time.monotonic()
        trial = subprocess.Popen(
            _command(seed), cwd=cwd, env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
        )
        try:
            trial.wait(timeout=rng.uniform(*DELAY) * seconds)
        except subprocess.TimeoutExpired:
            trial.send_signal(signal.SIGKILL)
            trial.wait()
            stage = _stage(cwd, seed)
            stages[stage] += 1
            kills += 1
            after_record += stage == "after the record"
        else:
            assert trial.returncode == 0
            stages["finished before the kill"] += 1
            seconds = time.monotonic() - start
    return kills


#: The stages every run of the test kills at least once.
STAGES = ("start-up and data", "training", "evaluation and logging")


def _kill_in_each_stage(cwd: Path, seed: int, stages) -> int:
    """Start the trial of ``seed`` once per stage of :data:`STAGES` and SIGKILL it as soon as
    what is on disk shows it there (polled every 20 ms; in the first, once its solver workers
    have written a trajectory), so that every stage is hit however loaded the machine is;
    the number of kills."""
    solved = cwd / "cache" / "van_der_pol" / "train"

    def there(stage: str) -> bool:
        if stage == STAGES[0]:
            return any(solved.glob(f"seed{seed}-*/trajectories/*.npz"))
        return _stage(cwd, seed) == stage

    kills = 0
    for stage in STAGES:
        trial = subprocess.Popen(
            _command(seed), cwd=cwd, env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
        )
        deadline = time.monotonic() + 300
        while trial.poll() is None and not there(stage) and time.monotonic() < deadline:
            time.sleep(0.02)
        if trial.poll() is None:
            trial.send_signal(signal.SIGKILL)
            trial.wait()
            stages[_stage(cwd, seed)] += 1
            kills += 1
    return kills


@pytest.mark.slow
def test_trials_killed_at_random_points_end_as_an_uninterrupted_run(tmp_path):
    """At least 20 kills at random points, and one trial killed once in each stage; then
    each trial's store holds one finished run and no running one, its record the
    uninterrupted run's figures, data digests and model bits; no process left, no lock held,
    no file that does not read back."""
    reference, faults = tmp_path / "reference", tmp_path / "faults"
    reference.mkdir()
    faults.mkdir()
    rng = np.random.default_rng(0)
    stages: collections.Counter[str] = collections.Counter()
    kills, seeds = 0, []
    for seed in range(len(SEEDS) + 3):
        if kills >= KILLS_PER_SEED * len(SEEDS):
            break
        start = time.monotonic()
        done = _run(reference, seed)
        assert done.returncode == 0, done.stderr[-3000:]
        kills += _kill_at_random_points(faults, seed, time.monotonic() - start, rng, stages)
        done = _run(faults, seed)  # the rerun after the last kill
        assert done.returncode == 0, done.stderr[-3000:]
        seeds.append(seed)
    staged = max(seeds) + 1
    assert _run(reference, staged).returncode == 0
    kills += _kill_in_each_stage(faults, staged, stages)
    assert _run(faults, staged).returncode == 0
    seeds.append(staged)
    print(f"{kills} kills over {len(seeds)} trials: {dict(stages)}")
    assert kills >= 20
    assert set(STAGES) <= set(stages)
    deadline = time.monotonic() + 10  # a killed trial's solver workers end within a second
    while _processes_in(faults) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert _processes_in(faults) == [], "orphan processes"
    assert _held_locks(faults) == []
    assert _corrupt_files(faults) == []
    assert _metrics(faults) == _metrics(reference)  # the same data, model bits and figures
    tracker = Tracker(TrackingSettings(f"sqlite:///{faults / 'mlflow.db'}"), create=False)
    statuses = collections.defaultdict(list)
    for run in tracker.client.search_runs([tracker.experiment_id]):
        statuses[run.info.run_name].append(run.info.status)
    for seed in seeds:
        ends = statuses[f"u_qrnet-van_der_pol-n3-s{seed}"]
        assert ends.count("FINISHED") == 1 and "RUNNING" not in ends, ends


@pytest.mark.slow
@pytest.mark.skipif(os.geteuid() != 0, reason="mounting a tmpfs needs root")
def test_a_full_disk_is_a_clear_error_and_the_next_run_completes(tmp_path):
    """The data cache on a 200 KiB tmpfs: the trial fails naming the folder, its run is
    recorded as failed, no file is damaged; with room again the rerun completes."""
    cache = tmp_path / "cache"
    cache.mkdir()
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=200k", "tmpfs", str(cache)])
    if mounted.returncode != 0:
        pytest.skip("no tmpfs here")
    try:
        full = _run(tmp_path, 0, "eval.test_ntraj=40")
        text = full.stdout + full.stderr
        assert full.returncode == 1, text[-3000:]
        assert f"no space left on the device of {cache}" in text
        assert _corrupt_files(tmp_path) == []
        tracker = Tracker(TrackingSettings(f"sqlite:///{tmp_path / 'mlflow.db'}"), create=False)
        (run,) = tracker.client.search_runs([tracker.experiment_id], "tags.`qrlab.kind` = 'trial'")
        assert run.info.status == "FAILED" and "no space left" in run.data.tags["qrlab.error"]
        subprocess.run(["mount", "-o", "remount,size=64m", str(cache)], check=True)
        again = _run(tmp_path, 0, "eval.test_ntraj=40")
        assert again.returncode == 0, again.stderr[-3000:]
        assert json.loads(json.dumps(_metrics(tmp_path)))  # a record, readable
    finally:
        subprocess.run(["umount", str(cache)])
