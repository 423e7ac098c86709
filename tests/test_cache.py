import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from src.data.cache import CorruptCacheFile, DatasetCache, load_dataset
from src.data.solver import SolverSettings
from src.problems import make_problem

ROOT = Path(__file__).resolve().parents[1]


def _cache(tmp_path, seed=0, split="train", **settings):
    return DatasetCache(
        tmp_path, make_problem("van_der_pol"), split, seed, SolverSettings(**settings)
    )


def _same(a, b):
    for k, v in a.arrays().items():
        np.testing.assert_array_equal(v, b.arrays()[k], err_msg=k)


def test_growing_a_set_solves_only_the_new_trajectories(tmp_path):
    cache = _cache(tmp_path)
    small, _ = cache.get(3, progress=False)
    stamps = {p.name: p.stat().st_mtime_ns for p in cache.trajectory_dir.iterdir()}
    big, path = cache.get(5, progress=False)
    assert big.metadata["newly_solved"] == 2 and small.metadata["newly_solved"] == 3
    assert {
        p.name: p.stat().st_mtime_ns for p in cache.trajectory_dir.iterdir() if p.name in stamps
    } == stamps
    first = big.traj < 3
    np.testing.assert_array_equal(big.x[first], small.x)
    np.testing.assert_array_equal(big.x0[:3], small.x0)
    assert big.n_trajectories == 5 and set(np.unique(big.traj)) == set(range(5))
    _same(load_dataset(path), big)  # the file on disk is the set returned


def test_same_seed_is_bit_identical_whatever_the_worker_count(tmp_path):
    serial, _ = _cache(tmp_path / "a").get(4, n_jobs=1, progress=False)
    parallel, _ = _cache(tmp_path / "b").get(4, n_jobs=2, progress=False)
    _same(serial, parallel)
    other, _ = _cache(tmp_path / "c", seed=1).get(4, progress=False)
    assert not np.array_equal(other.x0, serial.x0)
    test_split, _ = _cache(tmp_path / "c", split="test").get(4, progress=False)
    assert not np.array_equal(test_split.x0, serial.x0)


def test_key_covers_solver_settings_and_problem(tmp_path):
    a = _cache(tmp_path)
    b = _cache(tmp_path, tol=1e-6)
    c = DatasetCache(tmp_path, make_problem("van_der_pol", mu=1.0), "train", 0, SolverSettings())
    assert len({a.directory, b.directory, c.directory}) == 3


def test_corrupt_trajectory_file_is_detected_and_solved_again(tmp_path, caplog):
    cache = _cache(tmp_path)
    good, path = cache.get(3, progress=False)
    victim = cache.trajectory_path(1)
    victim.write_bytes(victim.read_bytes()[:100])  # truncated, as by a crash mid-write
    path.unlink()
    again, _ = cache.get(3, progress=False)
    assert again.metadata["newly_solved"] == 1
    assert "corrupt cache file" in caplog.text
    _same(again, good)


def test_corrupt_dataset_file_is_never_loaded(tmp_path, caplog):
    cache = _cache(tmp_path)
    good, path = cache.get(2, progress=False)
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF
    path.write_bytes(bytes(data))
    with pytest.raises(CorruptCacheFile):
        load_dataset(path)
    again, _ = cache.get(2, progress=False)
    assert "corrupt dataset file" in caplog.text
    _same(again, good)


def test_bad_ntraj_is_a_clear_error(tmp_path):
    for bad in (0, -3):
        with pytest.raises(ValueError, match="ntraj must be a positive integer"):
            _cache(tmp_path).get(bad, progress=False)


def _cli(*args, cwd):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.run(
        [sys.executable, "-m", "src.data", *args],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )


def test_cli_generates_a_named_set_and_multiruns(tmp_path):
    out = _cli(
        "problem=van_der_pol", "split=test", "seed=3", "ntraj=2", "cache_dir=cache", cwd=tmp_path
    )
    assert out.returncode == 0, out.stderr
    path = Path(out.stdout.splitlines()[0])
    assert path.exists() and path.with_suffix(".json").exists()
    assert "2 trajectories" in out.stdout and "rejected" in out.stdout
    multi = _cli(
        "-m", "problem=van_der_pol", "ntraj=1", "seed=0,1", "cache_dir=cache", cwd=tmp_path
    )
    assert multi.returncode == 0, multi.stderr
    sets = sorted((tmp_path / "cache" / "van_der_pol" / "train").glob("seed*/ntraj1.npz"))
    assert len(sets) == 2


def test_cli_bad_input_is_a_clear_error(tmp_path):
    out = _cli("problem=van_der_pol", "ntraj=0", "cache_dir=cache", cwd=tmp_path)
    assert out.returncode != 0 and "ntraj must be a positive integer" in out.stdout + out.stderr
    out = _cli("problem=pendulum", cwd=tmp_path)
    assert out.returncode != 0 and "pendulum" in out.stderr
    out = _cli("problem=van_der_pol", "solver.tol=1e-15", "cache_dir=cache", cwd=tmp_path)
    assert out.returncode != 0 and "infeasible" in out.stdout + out.stderr


def test_cli_generates_the_monte_carlo_set_that_evaluation_reads(tmp_path):
    from src.evaluation import monte_carlo_set
    from src.problems import make_problem

    out = _cli(
        "problem=van_der_pol",
        "split=montecarlo",
        "radius=1.2",
        "ntraj=2",
        "cache_dir=cache",
        cwd=tmp_path,
    )
    assert out.returncode == 0, out.stderr
    path = Path(out.stdout.splitlines()[0])
    written = path.stat().st_mtime_ns
    mc = monte_carlo_set(make_problem("van_der_pol"), tmp_path / "cache", count=2, progress=False)
    assert mc.path == path and path.stat().st_mtime_ns == written  # read, not solved again
    np.testing.assert_allclose(np.linalg.norm(mc.x0, axis=1), 1.2, rtol=1e-12)


_CONCURRENT = """
import sys, time
from pathlib import Path
from src.data.cache import DatasetCache
from src.data.solver import SolverSettings
from src.problems import make_problem

root, me, other, ntraj = Path(sys.argv[1]), sys.argv[2], sys.argv[3], int(sys.argv[4])
cache = DatasetCache(root / "cache", make_problem("van_der_pol"), "train", 0, SolverSettings())
(root / me).touch()
while not (root / other).exists():  # a barrier: both ask for their set at the same moment
    time.sleep(0.001)
dataset, _ = cache.get(ntraj, progress=False)
print(dataset.metadata["newly_solved"])
"""


def test_processes_asking_at_once_solve_each_trajectory_once(tmp_path):
    """Two processes (two sweep jobs) ask for 4 and 6 trajectories of one set at the same
    moment: with the set's lock they take turns and solve 6 between them, not 4 + 6."""
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])}
    jobs = [
        subprocess.Popen(
            [sys.executable, "-c", _CONCURRENT, str(tmp_path), me, other, ntraj],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=env,
        )
        for me, other, ntraj in (("a", "b", "4"), ("b", "a", "6"))
    ]
    solved = []
    for job in jobs:
        out, err = job.communicate(timeout=300)
        assert job.returncode == 0, err[-2000:]
        solved.append(int(out.split()[-1]))
    assert sum(solved) == 6 and sorted(solved) in ([0, 6], [2, 4])
