"""Adaptive sampling (src/sampling): the rounds, their cache, the samplers' choices, the keys."""

import dataclasses
import hashlib
import json

import numpy as np
import pytest
import torch

from src.config import solver_settings
from src.control.lqr import solve_lqr
from src.data.cache import DatasetCache
from src.data.dataset import DatasetSpec, digest_arrays
from src.problems import make_problem
from src.sampling import RoundState, TooFewSolved, adaptive_training, sampler_from_config
from src.sampling.base import solve_candidates
from src.sampling.failures import PROBE_SIMULATION, Failures
from src.sampling.uniform import Uniform
from src.settings import SettingsError
from src.simulation.closed_loop import ClosedLoop
from src.simulation.simulate import simulate
from src.training import TrainSettings, training_tensors
from src.trial import TrialSpec

PROBLEM = make_problem("van_der_pol")
SOLVER = solver_settings("van_der_pol")
ARCH = {"name": "u_nn", "hidden_layers": 2, "neurons": 8}
TRAIN = TrainSettings(max_iter=30)
FAILURES = Failures(initial=3, per_round=2, probes=8, escapes=1)


def _rounds(root, sampler=FAILURES, ntraj=7, arch=ARCH, n_jobs=1, seed=0):
    return adaptive_training(
        sampler, PROBLEM, solve_lqr(PROBLEM), arch, seed, ntraj, TRAIN, SOLVER, root,
        {"arch": arch, "train": dataclasses.asdict(TRAIN)}, n_jobs,
    )  # fmt: skip


def _bits(controller) -> str:
    h = hashlib.sha256()
    for name, tensor in sorted(controller.state_dict().items()):
        h.update(name.encode() + tensor.detach().numpy().tobytes())
    return h.hexdigest()


@pytest.fixture(scope="module")
def seven(tmp_path_factory):
    """``failures`` rounds 3 → 5 → 7 in a cache of their own."""
    root = tmp_path_factory.mktemp("adaptive")
    return root, _rounds(root)


def test_failures_solves_from_the_worst_probes_escape_paths_and_initial_conditions(seven):
    root, result = seven
    assert [r["size"] for r in result.rounds] == [3, 5, 7]
    assert result.dataset.n_trajectories == 7 and not result.reused
    # round 1's probes, simulated again from round 0's model: one new trajectory starts on
    # the escape path of the worst probe that stalled inside the ball (where, past its
    # closest approach, its distance is back to √(closest · final)), one at the initial
    # condition of the worst probe
    from src.data.generate import split_id

    first = _rounds(root, ntraj=3).controller
    rng = np.random.default_rng([0, split_id("probe"), 1])
    x0 = PROBLEM.sample_at_norm(rng, 8, 1.2)
    loop = ClosedLoop.feedback(PROBLEM, first)
    simulation = simulate(loop, x0, PROBE_SIMULATION, record=True)
    final = np.where(np.isfinite(simulation.final_norm), simulation.final_norm, np.inf)
    order = np.argsort(-final, kind="stable")
    stalled = [i for i in order if 1e-3 <= final[i] <= 1.2]
    assert stalled, "the small model's loop should stall somewhere (a test that cannot fail)"
    x = simulation.trajectories[stalled[0]].x
    norms = np.linalg.norm(x - PROBLEM.x_f, axis=1)
    k = int(np.argmin(norms))
    j = next(i for i in range(k, len(x)) if norms[i] >= np.sqrt(norms[k] * norms[-1]))
    np.testing.assert_array_equal(result.dataset.x0[3], x[j])
    np.testing.assert_array_equal(result.dataset.x0[4], x0[order[0]])
    probe = result.rounds[1]["probe"]
    assert probe["escape_norms"] == [pytest.approx(norms[j], rel=1e-12)]
    assert probe["chosen_final_norms"] == [final[order[0]]]
    assert probe["probes_failed"] == int(np.sum(~(final < 1e-3)))
    # round 0 is the fixed training set's first three, bit for bit
    fixed, _ = DatasetCache(root, DatasetSpec(PROBLEM, "train", 0, SOLVER)).get(3, progress=False)
    np.testing.assert_array_equal(result.dataset.x[result.dataset.traj < 3], fixed.x)


def test_a_rerun_reuses_every_round_and_a_bigger_budget_goes_on_from_them(seven, tmp_path):
    root, result = seven
    again = _rounds(root)
    assert again.reused and _bits(again.controller) == _bits(result.controller)
    assert digest_arrays(again.dataset.arrays()) == digest_arrays(result.dataset.arrays())
    nine = _rounds(root, ntraj=9)
    assert not nine.reused and [r["size"] for r in nine.rounds] == [3, 5, 7, 9]
    assert nine.rounds[:3] == result.rounds  # rounds 0-2 read back, not made again
    fresh = _rounds(tmp_path, ntraj=9)  # the same in an empty cache, in one go
    assert _bits(fresh.controller) == _bits(nine.controller)
    assert digest_arrays(fresh.dataset.arrays()) == digest_arrays(nine.dataset.arrays())


def test_an_interrupted_or_damaged_round_is_made_again_to_the_same_bits(seven, tmp_path):
    root, result = seven
    store = tmp_path / "copy"
    import shutil

    shutil.copytree(root, store)
    folder = next((store / "van_der_pol" / "adaptive").iterdir())
    # killed during round 2: its model and log never written, one of its trajectories lost
    (folder / "n0007.safetensors").unlink()
    (folder / "n0007.json").unlink()
    (folder / "trajectories" / "000006.npz").unlink()
    # and round 1's model damaged on disk
    model = folder / "n0005.safetensors"
    model.write_bytes(model.read_bytes()[:-7] + b"garbage")
    redone = _rounds(store)
    assert not redone.reused
    assert _bits(redone.controller) == _bits(result.controller)
    assert digest_arrays(redone.dataset.arrays()) == digest_arrays(result.dataset.arrays())
    assert [r["training"]["iterations"] for r in redone.rounds] == [
        r["training"]["iterations"] for r in result.rounds
    ]
    assert redone.rounds[1]["probe"] == result.rounds[1]["probe"]  # kept though its model was lost


def test_the_rounds_are_the_same_bits_whatever_the_number_of_bvp_workers(seven, tmp_path):
    root, _ = seven
    result = _rounds(root, ntraj=5)  # read back
    parallel = _rounds(tmp_path, n_jobs=2, ntraj=5)
    assert _bits(parallel.controller) == _bits(result.controller)
    assert digest_arrays(parallel.dataset.arrays()) == digest_arrays(result.dataset.arrays())


def test_uniform_rounds_end_on_the_fixed_training_set_itself(tmp_path):
    result = _rounds(tmp_path, Uniform(initial=3, per_round=2), ntraj=5)
    fixed, _ = DatasetCache(tmp_path, DatasetSpec(PROBLEM, "train", 0, SOLVER)).get(
        5, progress=False
    )
    for name, array in fixed.arrays().items():
        np.testing.assert_array_equal(result.dataset.arrays()[name], array, err_msg=name)
    # warm started: round 1 begins from round 0's model (its loss on the grown set), with
    # round 0's scaling
    first = _rounds(tmp_path, Uniform(initial=3, per_round=2), ntraj=3).controller
    with torch.no_grad():
        loss = float(first.loss(**training_tensors(first, result.dataset)))
    assert result.rounds[1]["training"]["initial_loss"] == pytest.approx(loss, rel=1e-12)
    assert result.controller.scaling.to_dict() == first.scaling.to_dict()


def test_a_candidate_whose_bvp_fails_gives_its_place_to_the_next(tmp_path):
    lqr = solve_lqr(PROBLEM)
    state = RoundState(1, 3, PROBLEM, lqr, None, np.zeros((3, 2)), 0, SOLVER, tmp_path, 1)
    candidates = np.array([[0.5, 0.5], [1e6, 0.0], [0.4, -0.3], [0.1, 0.2]])
    new = solve_candidates(state, candidates, 2)
    np.testing.assert_array_equal([s.x0 for s in new.solved], candidates[[0, 2]])
    assert [s.index for s in new.solved] == [3, 4] and [s.rejected for s in new.solved] == [0, 1]
    assert new.probe["bvp_failures"] == 1
    with pytest.raises(TooFewSolved, match="1 of 2 candidates solved, 2 needed"):
        solve_candidates(state, candidates[:2], 2)


def test_keys_name_the_sampler_and_leave_fixed_trials_as_they_were():
    fixed = TrialSpec({"name": "van_der_pol"}, ARCH, 7, 0)
    failures = dataclasses.replace(fixed, sampling=FAILURES)
    uniform = dataclasses.replace(fixed, sampling=Uniform(initial=3, per_round=2))
    assert "sampling" not in fixed.model_identity() and fixed.name == "u_nn-van_der_pol-n7-s0"
    assert failures.name == "u_nn-van_der_pol-n7-s0-failures"
    keys = {s.model_key() for s in (fixed, failures, uniform)}
    keys.add(
        dataclasses.replace(failures, sampling=dataclasses.replace(FAILURES, probes=9)).model_key()
    )
    assert len(keys) == 4
    # the record's params build the same trial back
    from src.trial.spec import spec_from_params

    params = json.loads(json.dumps(failures.params()))
    assert spec_from_params(params).key() == failures.key()


@pytest.mark.parametrize(
    ("params", "ntraj", "message"),
    [
        ({"name": "failures", "initial": 3, "per_round": 2}, 8, "ntraj: .* 3 \\+ k·2, got 8"),
        ({"name": "failures", "initial": 8}, 4, "ntraj: .*got 4"),
        ({"name": "failures", "probes": 2}, 32, "sampling.probes: must be at least per_round"),
        ({"name": "failures", "radius": "1"}, 32, "sampling.radius: must be a number"),
        ({"name": "failures", "escapes": 5}, 32, r"sampling.escapes: must lie in \[0, per_round\]"),
        ({"name": "uniform", "per_round": 0}, 32, "sampling.per_round: must be at least 1"),
        ({"name": "uniform", "probes": 64}, 32, "unknown sampling settings: probes"),
        ({"name": "greedy"}, 32, "sampling.name: unknown sampler 'greedy'"),
        ({"initial": 8}, 32, "sampling: must be a group of settings with a name"),
    ],
)
def test_bad_sampling_settings_are_refused_naming_the_setting(params, ntraj, message):
    with pytest.raises(SettingsError, match=message):
        TrialSpec({"name": "van_der_pol"}, ARCH, ntraj, 0, sampling=sampler_from_config(params))


@pytest.mark.slow
def test_a_sweep_over_samplers_records_their_rounds_and_a_rerun_skips_them(tmp_path):
    import subprocess
    import sys

    from conftest import SMALL

    from src.tracking.records import read_records

    command = [
        sys.executable, "-m", "src.run", "-m", *SMALL, "arch=u_nn", "arch.hidden_layers=2",
        "arch.neurons=8", "sampling=failures,uniform", "++sampling.initial=3",
        "++sampling.per_round=2", "ntraj=5", "hydra.launcher.n_jobs=2",
        f"paths.records_dir={tmp_path / 'records'}",
    ]  # fmt: skip
    env = {**__import__("os").environ, "MLFLOW_DISABLE_TELEMETRY": "true"}
    done = subprocess.run(command, cwd=tmp_path, env=env, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr[-2000:]
    records = {r["params"]["sampling"]["name"]: r for r in read_records(tmp_path / "records")}
    assert set(records) == {"failures", "uniform"}
    for name, record in records.items():
        assert record["name"] == f"u_nn-van_der_pol-n5-s0-{name}"
        rounds = record["training"]["rounds_log"]
        assert [r["size"] for r in rounds] == [3, 5]
        assert record["training"]["iterations"] == sum(r["training"]["iterations"] for r in rounds)
    assert records["failures"]["training"]["rounds_log"][1]["probe"]["probes"] == 64
    # the two sets differ only after round 0: uniform's is the fixed set, failures' is not
    assert records["uniform"]["data"]["training"] != records["failures"]["data"]["training"]
    again = subprocess.run(command, cwd=tmp_path, env=env, capture_output=True, text=True)
    assert again.returncode == 0 and "0 finished, 2 skipped" in again.stdout + again.stderr


def test_the_strategies_table_counts_costs_and_bounds_the_stable_fraction_exactly():
    import pandas as pd

    from src.analysis.adaptive import stable_interval, strategies_table, trial_costs

    # Clopper-Pearson: 0 of 10 → [0, 1 - 0.025^(1/10)], 10 of 10 its mirror
    low, high = stable_interval(0, 10)
    assert low == 0 and high == pytest.approx(1 - 0.025 ** (1 / 10), rel=1e-9)
    assert stable_interval(10, 10) == pytest.approx((0.025 ** (1 / 10), 1.0), rel=1e-9)
    rows = [  # arch, ntraj, seed, sampling, stable, error, train cpu, bvp s, probe cpu, failures
        ("u_nn", 16, 0, "fixed", 0.0, 0.2, 10.0, None, None, None),
        ("u_nn", 16, 1, "fixed", 1.0, 0.1, 12.0, None, None, None),
        ("u_nn", 16, 0, "uniform", 0.0, 0.3, 20.0, 40.0, 0.0, 0.0),
        ("u_nn", 16, 1, "uniform", 1.0, 0.1, 22.0, 44.0, 0.0, 0.0),
        ("u_nn", 16, 0, "failures", 1.0, 0.2, 30.0, 50.0, 5.0, 2.0),
    ]
    columns = ["arch", "ntraj", "seed", "sampling", "mc_stable", "u_relative_mean_l2",
               "train_cpu_seconds", "train_bvp_seconds", "train_probe_cpu_seconds",
               "train_bvp_failures"]  # fmt: skip
    table = pd.DataFrame(rows, columns=columns).assign(mean_percent_extra_cost=1.0)
    costs = trial_costs(table, table[table["sampling"] == "uniform"])
    assert costs["cpu_seconds"].tolist() == [50.0, 56.0, 60.0, 66.0, 85.0]
    assert costs["bvp_solves"].tolist() == [16, 16, 16, 16, 18]
    summary = strategies_table(costs).set_index("sampling")
    assert summary.loc["fixed", "mc_stable"] == 1 and summary.loc["fixed", "trials"] == 2
    assert summary.loc["failures", "median_bvp_solves"] == 18
    assert summary.loc["uniform", "median_cpu_seconds"] == 63.0
