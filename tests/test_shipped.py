"""The release's controllers: model files beside their records, one call to load one, the
record's figures of merit recomputed from it, and model files that are the model's alone."""

from __future__ import annotations

import hashlib
import json

import numpy as np
import pytest
import torch
from safetensors import safe_open

from src.data.cache import monte_carlo_set
from src.data.dataset import DatasetSpec
from src.evaluation import EvaluationSpec
from src.files import file_sha256
from src.models.io import CorruptModelFile, load_controller_with_extra, save_controller
from src.problems import make_problem
from src.runtime import limited_threads
from src.tracking import Tracker, TrackingSettings
from src.tracking.records import read_record, seal, write_record
from src.training import TrainSettings
from src.trial import TrialRuntime, TrialSpec, load_shipped, reevaluate, run_trial
from src.trial.shipped import save_monte_carlo, ship_monte_carlo, shipped_monte_carlo

EVALUATION = EvaluationSpec(test_ntraj=4, mc_count=5)


def _spec(arch: str = "u_qrnet", seed: int = 0) -> TrialSpec:
    return TrialSpec(
        problem={"name": "van_der_pol"},
        arch={"name": arch, "hidden_layers": 2, "neurons": 8},
        ntraj=3,
        seed=seed,
        train=TrainSettings(max_iter=30, dtype="float32"),
        evaluation=EVALUATION,
    )


@pytest.fixture(scope="module")
def release(tmp_path_factory):
    """A release of two trials as the protocol experiments write it: records in
    ``<root>/van_der_pol/trials``, models in ``<root>/van_der_pol/models``, and the Monte Carlo
    set shipped beside the models."""
    root = tmp_path_factory.mktemp("experiments")
    cache = tmp_path_factory.mktemp("cache")
    tracker = Tracker(TrackingSettings(f"sqlite:///{root / 'mlflow.db'}"))
    folder = root / "van_der_pol"
    runtime = TrialRuntime(cache, folder / "models", records_dir=folder / "trials", progress=False)
    for arch in ("u_qrnet", "v_nn"):
        assert run_trial(_spec(arch), tracker, runtime).status == "finished"
    problem = make_problem("van_der_pol")
    mc_spec = DatasetSpec.monte_carlo(problem, EVALUATION.mc_seed, _spec().solver, 1.2)
    save_monte_carlo(folder / "models", monte_carlo_set(cache, mc_spec, 5, progress=False))
    return root, cache


def test_one_call_loads_the_shipped_controller_and_gives_the_records_figures_back(release):
    root, cache = release
    for arch in ("u_qrnet", "v_nn"):
        shipped = load_shipped("van_der_pol", arch, ntraj=3, seed=0, root=root)
        assert shipped.spec.key() == shipped.record["key"]
        assert shipped.controller.x_f.dtype == torch.float64
        again = reevaluate(shipped, root=root, cache_dir=cache)
        assert {"max_real_eigenvalue", "worst_final_norm", "u_relative_mean_l2"} <= set(again)
        for metric, (recorded, recomputed) in again.items():  # the same model, the same bits
            assert recomputed == recorded or (np.isnan(recorded) and np.isnan(recomputed)), metric
        # without the test set in a cache, the test error is left out, the rest recomputed
        assert "u_relative_mean_l2" not in reevaluate(shipped, root=root)


def test_a_model_file_that_is_not_the_records_is_refused(release, tmp_path):
    root, _ = release
    shipped = load_shipped("van_der_pol", "u_qrnet", ntraj=3, seed=0, root=root)
    other = load_shipped("van_der_pol", "v_nn", ntraj=3, seed=0, root=root)
    original = shipped.path.read_bytes()
    try:
        shipped.path.write_bytes(other.path.read_bytes())
        with pytest.raises(CorruptModelFile, match="not the model file its record judged"):
            load_shipped("van_der_pol", "u_qrnet", ntraj=3, seed=0, root=root)
    finally:
        shipped.path.write_bytes(original)
    with pytest.raises(LookupError, match="no record of trial u_qrnet-van_der_pol-n3-s7"):
        load_shipped("van_der_pol", "u_qrnet", ntraj=3, seed=7, root=root)


def test_the_shipped_monte_carlo_set_is_verified(release):
    root, _ = release
    folder = root / "van_der_pol" / "models"
    mc = shipped_monte_carlo(folder)
    assert mc.x0.shape == (5, 2) and mc.V0.shape == (5,)
    shipped = load_shipped("van_der_pol", "u_qrnet", ntraj=3, seed=0, root=root)
    worst = shipped.record["monte_carlo"]["worst_index"]
    assert mc.x0[worst].tolist() == shipped.record["monte_carlo"]["worst_x0"]


def test_a_model_file_is_a_function_of_the_model_and_float32_weights_stay_float32(
    release, tmp_path
):
    """Saved twice, the same bytes (no clock, no path in it); trained in float32, its weights
    are stored as float32 and come back exactly; the buffers (LQR's P) stay float64."""
    root, _ = release
    shipped = load_shipped("van_der_pol", "u_qrnet", ntraj=3, seed=0, root=root)
    model, extra = load_controller_with_extra(shipped.path, shipped.problem)
    first = save_controller(model, tmp_path / "a.safetensors", {"training": extra["training"]})
    second = save_controller(model, tmp_path / "b.safetensors", {"training": extra["training"]})
    assert file_sha256(first) == file_sha256(second)
    with safe_open(str(shipped.path), framework="pt") as f:
        dtypes = {k.removeprefix("state_dict/"): f.get_slice(k).get_dtype() for k in f.keys()}
    trainable = {n for n, p in model.named_parameters() if p.requires_grad}
    assert trainable and all(dtypes[n] == "F32" for n in trainable)
    assert any(d == "F64" for n, d in dtypes.items() if n not in trainable)
    for name, value in model.state_dict().items():
        assert torch.equal(value, shipped.controller.state_dict()[name])
    # a float64 weight that is not a float32 value is kept in float64, exactly
    with torch.no_grad():
        next(model.parameters()).add_(1e-12)
    exact = save_controller(model, tmp_path / "c.safetensors")
    back, _ = load_controller_with_extra(exact, shipped.problem)
    assert all(
        torch.equal(a, b) for a, b in zip(model.parameters(), back.parameters(), strict=True)
    )
    digest = hashlib.sha256(exact.read_bytes()).hexdigest()
    assert digest == file_sha256(exact)


def test_retraining_a_shipped_trial_gives_its_model_file_bit_for_bit(release, tmp_path):
    """What a fresh clone does to check the release: the same trial trained again (another
    process's clock, another folder) writes the same bytes as the shipped file."""
    from src.control import solve_lqr
    from src.data.cache import fetch
    from src.trial import trained_model

    root, cache = release
    shipped = load_shipped("van_der_pol", "u_qrnet", ntraj=3, seed=0, root=root)
    spec = shipped.spec
    train_set, _ = fetch(cache, DatasetSpec(shipped.problem, "train", 0, spec.solver), 3)
    with limited_threads(1):  # a trial's threads: torch's reductions split by thread count
        _, training, path, reused = trained_model(
            spec, shipped.problem, solve_lqr(shipped.problem), train_set, tmp_path
        )
    assert not reused and training["seconds"] > 0
    assert file_sha256(path) == shipped.record["model"]["sha256"]


def test_the_command_line_check_and_the_pyfunc_model(release, tmp_path, capsys):
    """``python -m src.trial.reevaluate``: the record's figures recomputed, and the shipped
    controller as an MLflow pyfunc model that computes its u(x)."""
    import mlflow

    import src.trial.reevaluate as cli

    root, cache = release
    cli.main(
        [
            "van_der_pol",
            "u_qrnet",
            "3",
            "0",
            "--cache-dir",
            str(cache),
            "--pyfunc",
            str(tmp_path / "pyfunc"),
            "--root",
            str(root),
        ]
    )
    out = capsys.readouterr().out
    assert "max_real_eigenvalue" in out and "differs" not in out and out.count("same") >= 5
    shipped = load_shipped("van_der_pol", "u_qrnet", ntraj=3, seed=0, root=root)
    x = shipped_monte_carlo(root / "van_der_pol" / "models").x0
    u = mlflow.pyfunc.load_model(str(tmp_path / "pyfunc")).predict(x)
    np.testing.assert_allclose(np.asarray(u), shipped.controller.control(x), rtol=1e-12)


def test_the_release_is_registered_once_and_loads_by_name(release, tmp_path, monkeypatch, capsys):
    """``python -m src.trial.register``: a registered model per shipped trial, loadable as
    ``models:/<problem>-<arch>-n<N>-s<S>/1``; a rerun registers nothing new."""
    import mlflow

    import src.trial.register as cli

    root, _ = release
    store = f"sqlite:///{tmp_path / 'registry.db'}"
    cli.main(["van_der_pol", "--store", store, "--root", str(root)])
    assert "2 controllers registered" in capsys.readouterr().out
    cli.main(["van_der_pol", "--store", store, "--root", str(root)])
    assert "0 controllers registered" in capsys.readouterr().out
    monkeypatch.setenv("MLFLOW_TRACKING_URI", store)
    client = mlflow.MlflowClient(store)
    names = sorted(m.name for m in client.search_registered_models())
    assert names == ["van_der_pol-u_qrnet-n3-s0", "van_der_pol-v_nn-n3-s0"]
    shipped = load_shipped("van_der_pol", "u_qrnet", ntraj=3, seed=0, root=root)
    (version,) = client.search_model_versions("name = 'van_der_pol-u_qrnet-n3-s0'")
    assert version.tags["qrlab.model_sha256"] == shipped.record["model"]["sha256"]
    x = shipped_monte_carlo(root / "van_der_pol" / "models").x0
    u = mlflow.pyfunc.load_model("models:/van_der_pol-u_qrnet-n3-s0/1").predict(x)
    np.testing.assert_array_equal(u, shipped.controller.control(x))


def test_the_command_line_refuses_what_it_cannot_check(release, tmp_path, capsys):
    """A trial not in the release, a size that is not a number, and a release that ships no
    Monte Carlo set yet: one line each, exit status 2."""
    import shutil

    import src.trial.reevaluate as cli

    root, _ = release
    bare = tmp_path / "experiments"
    shutil.copytree(root / "van_der_pol", bare / "van_der_pol")
    (bare / "van_der_pol" / "models" / "monte_carlo.npz").unlink()
    for argv, said in (
        (["van_der_pol", "u_qrnet", "4", "0", "--root", str(root)], "no record of trial"),
        (["van_der_pol", "u_qrnet", "three", "0", "--root", str(root)], "must be non-negative"),
        (["van_der_pol", "u_qrnet", "3", "0", "--root", str(bare)], "ships no Monte Carlo set"),
    ):
        with pytest.raises(SystemExit) as stopped:
            cli.main(argv)
        assert stopped.value.code == 2
        assert said in capsys.readouterr().err


def test_a_monte_carlo_set_ships_only_if_it_is_the_records(release, tmp_path):
    """Shipping solves (or reads) the set the records name and writes it; a set whose digest
    is not the one every record names is refused, the shipped file left as it was."""
    import shutil

    root, cache = release
    copy = tmp_path / "experiments"
    shutil.copytree(root / "van_der_pol", copy / "van_der_pol")
    models = copy / "van_der_pol" / "models"
    shipped = shipped_monte_carlo(models)
    (models / "monte_carlo.npz").unlink()
    ship_monte_carlo("van_der_pol", cache, copy)
    again = shipped_monte_carlo(models)
    assert np.array_equal(again.x0, shipped.x0) and np.array_equal(again.V0, shipped.V0)
    before = (models / "monte_carlo.npz").read_bytes()
    path = sorted((copy / "van_der_pol" / "trials").glob("*.json"))[0]
    record = read_record(path)
    record["data"]["monte_carlo"] = "0" * 64  # another machine's set
    write_record(path.parent, seal(record))
    with pytest.raises(ValueError, match="is not the one the records of van_der_pol name"):
        ship_monte_carlo("van_der_pol", cache, copy)
    assert (models / "monte_carlo.npz").read_bytes() == before


@pytest.mark.slow
def test_the_release_data_are_rebuilt_bit_for_bit_on_this_processor(tmp_path):
    """The Van der Pol test set that a shipped trial (made on an AMD processor) was evaluated
    on, solved afresh here, has the record's array digest: whichever x86 processor, the data
    of a key are the same bits (src/runtime.py, ``mkl_branch``). Under Intel's own AVX2
    branch of MKL they were not."""
    from src.data.cache import fetch
    from src.data.dataset import digest_arrays
    from src.trial import load_shipped

    shipped = load_shipped("van_der_pol", "u_nn", ntraj=32, seed=0)
    assert shipped.record["environment"]["cpu"].startswith("AMD")
    ev = shipped.spec.evaluation
    spec = DatasetSpec(shipped.problem, "test", ev.test_seed, shipped.spec.solver)
    test_set, _ = fetch(tmp_path, spec, ev.test_ntraj, progress=False)
    assert digest_arrays(test_set.arrays()) == shipped.record["data"]["test"]


def test_burgers_data_are_release_1s_bits_on_this_processor(tmp_path):
    """The first Monte Carlo initial conditions of the shipped Burgers set (release 1, AMD,
    AVX2), solved afresh, have the shipped optimal costs to the bit. Burgers' solves go
    through numpy's transcendental loops: on an AVX-512 processor, with numpy's dispatch not
    kept to AVX2 (``NPY_DISABLE_CPU_FEATURES``), three of the first four differ in the last
    bit."""
    from src.data.cache import fetch
    from src.data.dataset import MonteCarloSet
    from src.trial.shipped import EXPERIMENTS

    shipped = load_shipped("burgers", "u_qrnet", ntraj=32, seed=0)
    ev = shipped.spec.evaluation
    spec = DatasetSpec.monte_carlo(shipped.problem, ev.mc_seed, shipped.spec.solver, ev.mc_radius)
    solved = MonteCarloSet.from_dataset(fetch(tmp_path, spec, 4, 1, False)[0])
    released = shipped_monte_carlo(EXPERIMENTS / "burgers" / "models")
    assert np.array_equal(solved.x0, released.x0[:4])
    assert np.array_equal(solved.V0, released.V0[:4])


def test_the_shipped_controllers_are_certified_and_a_rerun_keeps_them(release, capsys):
    from src.trial.certify import main as certify

    root, _ = release
    options = ["--root", str(root), "--set", "check_count=20", "roa_grid=5", "resolution=0.003"]
    certify(["van_der_pol", *options])
    folder = root / "van_der_pol" / "certificate"
    (entry,) = [json.loads(p.read_text()) for p in (folder / "trials").glob("*.json")]
    assert entry["name"] == "u_qrnet-van_der_pol-n3-s0"  # v_nn is not certifiable: not tried
    assert (
        entry["model"]["sha256"]
        == load_shipped("van_der_pol", "u_qrnet", 3, 0, root).record["model"]["sha256"]
    )
    assert entry["metrics"]["certificate_check_failures"] == 0
    assert entry["certificate"]["level"] == entry["metrics"]["certified_level"] > 0
    assert {p.name for p in folder.iterdir()} >= {"results.csv", "radius.png", "regions.png"}
    assert (folder / "pictures" / "u_qrnet-van_der_pol-n3-s0.png").stat().st_size > 0
    capsys.readouterr()
    certify(["van_der_pol", *options])
    assert "certified before, kept" in capsys.readouterr().out
    with pytest.raises(SystemExit) as exit_:
        certify(["van_der_pol", "--root", str(root), "--set", "check_count=-3"])
    assert exit_.value.code == 2
