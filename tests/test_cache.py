import contextlib
import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from src.config import CONF_DIR, solver_settings
from src.data.__main__ import check_config
from src.data.cache import DatasetCache, monte_carlo_set
from src.data.dataset import CorruptCacheFile, DatasetSpec, load_dataset
from src.problems import make_problem

ROOT = Path(__file__).resolve().parents[1]


def _cache(tmp_path, seed=0, split="train", **settings):
    spec = DatasetSpec(
        make_problem("van_der_pol"), split, seed, solver_settings("van_der_pol", **settings)
    )
    return DatasetCache(tmp_path, spec)


def _same(a, b):
    for k, v in a.arrays().items():
        np.testing.assert_array_equal(v, b.arrays()[k], err_msg=k)


def test_growing_a_set_solves_only_the_new_trajectories(tmp_path):
    cache = _cache(tmp_path)
    small, _ = cache.get(3, progress=False)
    stamps = {p.name: p.stat().st_mtime_ns for p in cache.trajectories.directory.iterdir()}
    big, path = cache.get(5, progress=False)
    assert big.metadata["newly_solved"] == 2 and small.metadata["newly_solved"] == 3
    assert {
        p.name: p.stat().st_mtime_ns
        for p in cache.trajectories.directory.iterdir()
        if p.name in stamps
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
    c = DatasetCache(
        tmp_path,
        DatasetSpec(
            make_problem("van_der_pol", mu=1.0), "train", 0, solver_settings("van_der_pol")
        ),
    )
    assert len({a.directory, b.directory, c.directory}) == 3


def test_corrupt_trajectory_file_is_detected_and_solved_again(tmp_path, caplog):
    cache = _cache(tmp_path)
    good, path = cache.get(3, progress=False)
    victim = cache.trajectories.path(1)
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


def test_key_json_that_names_another_set_is_reported_and_written_again(tmp_path, caplog):
    cache = _cache(tmp_path)
    cache.get(2, progress=False)
    key_file = cache.directory / "key.json"
    assert json.loads(key_file.read_text()) == json.loads(json.dumps(cache.key))
    key_file.write_text(json.dumps({**cache.key, "split": "test"}))
    cache.get(3, progress=False)
    assert "names another set" in caplog.text
    assert json.loads(key_file.read_text()) == json.loads(json.dumps(cache.key))
    key_file.write_bytes(b"\xff not json")
    cache.get(4, progress=False)
    assert "is unreadable" in caplog.text
    assert json.loads(key_file.read_text()) == json.loads(json.dumps(cache.key))


def test_bad_ntraj_is_a_clear_error(tmp_path):
    for bad in (0, -3, 8.5, True, "4"):
        with pytest.raises(ValueError, match="ntraj: must be a positive integer"):
            _cache(tmp_path).get(bad, progress=False)
    assert not any(tmp_path.iterdir())  # nothing written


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


@pytest.mark.slow
def test_cli_generates_a_named_set_and_multiruns(tmp_path):
    out = _cli(
        "problem=van_der_pol",
        "split=test",
        "seed=3",
        "ntraj=2",
        "paths.cache_dir=cache",
        cwd=tmp_path,
    )
    assert out.returncode == 0, out.stderr
    path = Path(out.stdout.splitlines()[0])
    assert path.exists() and path.with_suffix(".json").exists()
    assert "2 trajectories" in out.stdout and "rejected" in out.stdout
    multi = _cli(
        "-m", "problem=van_der_pol", "ntraj=1", "seed=0,1", "paths.cache_dir=cache", cwd=tmp_path
    )
    assert multi.returncode == 0, multi.stderr
    sets = sorted((tmp_path / "cache" / "van_der_pol" / "train").glob("seed*/ntraj1.npz"))
    assert len(sets) == 2


@pytest.mark.slow
def test_cli_generates_every_set_of_an_experiment(tmp_path):
    out = _cli(
        "experiment=paper_van_der_pol",
        "eval.test_ntraj=2",
        "eval.mc_count=2",
        "hydra.sweeper.params.seed='0,1'",
        "hydra.sweeper.params.ntraj='1,2'",
        "paths.cache_dir=cache",
        cwd=tmp_path,
    )
    assert out.returncode == 0, out.stderr
    paths = [Path(line) for line in out.stdout.splitlines() if not line.startswith(" ")]
    root = tmp_path / "cache" / "van_der_pol"
    assert [p.relative_to(root).parts[0] for p in paths] == ["test", "montecarlo", *["train"] * 4]
    assert [p.name for p in paths[2:]] == ["ntraj2.npz", "ntraj1.npz"] * 2  # largest first
    spec = DatasetSpec.monte_carlo(
        make_problem("van_der_pol"), 0, solver_settings("van_der_pol"), 1.2
    )
    assert paths[1] == DatasetCache(tmp_path / "cache", spec).dataset_path(2)  # what a trial reads


def test_cli_lists_the_sets_and_writes_their_manifest_without_solving(tmp_path):
    out = _cli(
        "experiment=paper_van_der_pol",
        "hydra.sweeper.params.seed='0,1'",
        "hydra.sweeper.params.ntraj='1,2'",
        "paths.cache_dir=cache",
        "solve=false",
        "manifest=manifests/van_der_pol.json",
        cwd=tmp_path,
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.count(": missing") == 6 and not (tmp_path / "cache").exists()
    sets = json.loads((tmp_path / "manifests" / "van_der_pol.json").read_text())["sets"]
    problem, solver = make_problem("van_der_pol"), solver_settings("van_der_pol")
    test = DatasetSpec(problem, "test", 0, solver)
    assert sets[0] == {"set": "van_der_pol/test seed 0", "key": test.digest, "ntraj": 100}
    assert [(s["set"], s["ntraj"]) for s in sets[2:]] == [
        ("van_der_pol/train seed 0", 2),
        ("van_der_pol/train seed 0", 1),
        ("van_der_pol/train seed 1", 2),
        ("van_der_pol/train seed 1", 1),
    ]
    assert sets[2]["key"] == DatasetSpec(problem, "train", 0, solver).digest
    # a manifest that names a folder is refused before any work
    (tmp_path / "folder").mkdir()
    refused = _cli("problem=van_der_pol", "solve=false", "manifest=folder", cwd=tmp_path)
    assert refused.returncode == 2 and "manifest:" in refused.stderr


@pytest.mark.parametrize(
    "experiment",
    sorted(
        path.stem
        for kind in ("paper", "jac", "robustness")
        for path in (CONF_DIR / "experiment").glob(f"{kind}_*.yaml")
    ),
)
def test_cli_names_the_sets_of_every_sweep_experiment(experiment):
    """``python -m src.data experiment=<e>`` for every experiment a sweep runs: the test and
    Monte Carlo sets and a training set per seed and size, whatever else the experiment sets
    for its sweep (a robustness experiment's ``tracking``)."""
    from hydra import compose, initialize_config_dir

    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose("data", [f"experiment={experiment}"], return_hydra_config=True)
    requests = check_config(cfg)
    splits = [cache.spec.split for cache, _ in requests]
    assert splits[:2] == ["test", "montecarlo"] and set(splits[2:]) == {"train"}
    sweep = cfg.hydra.sweeper.params
    assert len(splits) - 2 == len(str(sweep.seed).split(",")) * len(str(sweep.ntraj).split(","))


@pytest.mark.slow
def test_cli_bad_input_is_a_clear_error(tmp_path):
    out = _cli("problem=van_der_pol", "ntraj=0", "paths.cache_dir=cache", cwd=tmp_path)
    assert out.returncode == 2 and "ntraj: must be a positive integer" in out.stderr
    out = _cli("problem=pendulum", cwd=tmp_path)
    assert out.returncode == 2 and "pendulum" in out.stderr
    out = _cli("problem=van_der_pol", "solver.tol=1e-15", "paths.cache_dir=cache", cwd=tmp_path)
    assert out.returncode == 2 and "solver.tol: must lie in" in out.stderr
    assert not (tmp_path / "cache").exists()


@pytest.mark.slow
def test_cli_generates_the_monte_carlo_set_that_evaluation_reads(tmp_path):
    out = _cli(
        "problem=van_der_pol",
        "split=montecarlo",
        "radius=1.2",
        "ntraj=2",
        "paths.cache_dir=cache",
        cwd=tmp_path,
    )
    assert out.returncode == 0, out.stderr
    path = Path(out.stdout.splitlines()[0])
    written = path.stat().st_mtime_ns
    spec = DatasetSpec.monte_carlo(
        make_problem("van_der_pol"), 0, solver_settings("van_der_pol"), 1.2
    )
    mc = monte_carlo_set(tmp_path / "cache", spec, 2, progress=False)
    assert DatasetCache(tmp_path / "cache", spec).dataset_path(2) == path
    assert path.stat().st_mtime_ns == written  # read, not solved again
    np.testing.assert_allclose(np.linalg.norm(mc.x0, axis=1), 1.2, rtol=1e-12)


_CONCURRENT = """
import sys, time
from pathlib import Path
from src.config import solver_settings
from src.data.cache import DatasetCache
from src.data.dataset import DatasetSpec
from src.problems import make_problem

root, me, other, ntraj = Path(sys.argv[1]), sys.argv[2], sys.argv[3], int(sys.argv[4])
settings = solver_settings("van_der_pol")
cache = DatasetCache(root / "cache", DatasetSpec(make_problem("van_der_pol"), "train", 0, settings))
(root / me).touch()
while not (root / other).exists():  # a barrier: both ask for their set at the same moment
    time.sleep(0.001)
dataset, _ = cache.get(ntraj, progress=False)
print(dataset.metadata["newly_solved"])
"""


@pytest.mark.slow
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


def _zip_header_bytes(path):
    """Positions of the bytes of a zip file's local headers and central directory (member
    names, sizes, offsets: where a flip renames or hides an array)."""
    with zipfile.ZipFile(path) as zf:
        positions = set(range(zf.start_dir, path.stat().st_size))
        for info in zf.infolist():
            size = 30 + len(info.filename.encode()) + len(info.extra)
            positions.update(range(info.header_offset, info.header_offset + size))
    return positions


def _flip_bytes_of_a_trajectory_file(tmp_path, stride):
    """Flip, in turn, every zip header byte and every ``stride``-th byte of a cached
    trajectory: loading never raises and never returns other data — either the very
    trajectory (a byte nothing reads) or nothing (the file discarded)."""
    cache = _cache(tmp_path)
    cache.get(1, progress=False)
    path = cache.trajectories.path(0)
    original = path.read_bytes()
    good = cache.trajectories.load(0)
    discarded = 0
    positions = sorted(_zip_header_bytes(path) | set(range(0, len(original), stride)))
    for i in positions:
        data = bytearray(original)
        data[i] ^= 0xFF
        path.write_bytes(bytes(data))
        got = cache.trajectories.load(0)
        if got is None:
            discarded += 1
            assert not path.exists()
            continue
        for name in ("t", "x", "lam", "u", "V"):
            np.testing.assert_array_equal(
                getattr(got.trajectory, name), getattr(good.trajectory, name)
            )
        assert (got.trajectory.horizon, got.trajectory.info) == (
            good.trajectory.horizon,
            good.trajectory.info,
        )
        assert (got.rejected, got.seconds, got.failures) == (
            good.rejected,
            good.seconds,
            good.failures,
        )
    assert discarded > len(positions) // 2  # most bytes are read (headers, data)


def test_byte_flips_of_a_trajectory_file_are_caught(tmp_path):
    _flip_bytes_of_a_trajectory_file(tmp_path, stride=23)


@pytest.mark.slow
def test_every_single_byte_flip_of_a_trajectory_file_is_caught(tmp_path):
    _flip_bytes_of_a_trajectory_file(tmp_path, stride=1)


def test_a_sidecar_edited_or_of_another_set_is_not_trusted(tmp_path, caplog):
    """The checksum covers the sidecar's metadata (counts, key) as well as the arrays."""
    cache = _cache(tmp_path)
    good, path = cache.get(2, progress=False)
    sidecar = path.with_suffix(".json")
    meta = json.loads(sidecar.read_text())
    meta["rejected"] += 1
    sidecar.write_text(json.dumps(meta))
    with pytest.raises(CorruptCacheFile, match="checksum"):
        load_dataset(path)
    again, _ = cache.get(2, progress=False)
    assert (
        "corrupt dataset file" in caplog.text
        and again.metadata["rejected"] == good.metadata["rejected"]
    )
    # a whole, valid set copied under another set's name is not served either
    other = _cache(tmp_path, seed=1)
    other.get(2, progress=False)
    for suffix in (".npz", ".json"):
        shutil.copy(path.with_suffix(suffix), other.dataset_path(2).with_suffix(suffix))
    caplog.clear()
    theirs, _ = other.get(2, progress=False)
    assert "sidecar of another set" in caplog.text
    assert not np.array_equal(theirs.x0, good.x0)


def test_a_garbage_file_is_reported_as_not_an_archive(tmp_path):
    path = tmp_path / "ntraj1.npz"
    path.write_bytes(b"garbage that is no zip file")
    with pytest.raises(CorruptCacheFile, match=r"not an \.npz \(zip\) archive"):
        load_dataset(path)


def test_split_and_seed_name_a_folder_inside_the_cache(tmp_path):
    for split in ("../../escape", "a/b", "", ".hidden"):
        with pytest.raises(ValueError, match="split: must be a name"):
            _cache(tmp_path, split=split)
    for seed in (1.5, -1, None, True):
        with pytest.raises(ValueError, match="seed: must be a non-negative integer"):
            _cache(tmp_path, seed=seed)
    assert not any(tmp_path.iterdir())


@contextlib.contextmanager
def _read_only(folder):
    """``folder`` read-only for this process: a read-only bind mount for root (who ignores
    permission bits), the permission bits otherwise."""
    if os.geteuid() != 0:
        modes = {p: p.stat().st_mode for p in [folder, *folder.rglob("*")] if p.is_dir()}
        for p in modes:
            p.chmod(0o555)
        try:
            yield folder
        finally:
            for p, mode in modes.items():
                p.chmod(mode)
        return
    view = folder.with_name(folder.name + "-ro")
    view.mkdir()
    done = subprocess.run(
        ["mount", "--bind", "-o", "ro", str(folder), str(view)], capture_output=True
    )
    if done.returncode != 0:
        pytest.skip(f"cannot make a read-only view here: {done.stderr.decode().strip()}")
    try:
        yield view
    finally:
        subprocess.run(["umount", str(view)], check=True)


def test_a_read_only_cache_serves_what_it_holds(tmp_path):
    """Every trajectory present but not the assembled set asked for: assembled in memory
    without the lock file it cannot create; a set it lacks trajectories of is a clear error."""
    cache = _cache(tmp_path / "cache")
    full, path = cache.get(3, progress=False)
    path.unlink()
    path.with_suffix(".json").unlink()
    (cache.directory / ".lock").unlink()
    with _read_only(tmp_path / "cache") as view:
        reader = _cache(view)
        again, _ = reader.get(3, progress=False)
        _same(again, full)
        small, _ = reader.get(2, progress=False)
        np.testing.assert_array_equal(small.x0, full.x0[:2])
        with pytest.raises(
            ValueError, match=r"paths.cache_dir: .* is read-only and lacks 1 of the 4"
        ):
            reader.get(4, progress=False)
