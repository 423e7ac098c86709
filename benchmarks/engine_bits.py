"""Digests of the simulation engine's results, to show that a change to the engine keeps them
to the bit.

Prints one SHA-256 (first 16 hex digits) per case, over every array of the result (final
states, times, costs, final norms, statuses, step or sample counts; the sampled loop's tail
norms and settling times; a recorded trajectory's points):

- ``golden/<arch>``: the golden trial of tests/test_golden.py (Van der Pol, two
  architectures), its metrics with the timings left out;
- ``burgers-lqr/continuous``: Burgers 64 under LQR from 12 initial conditions at
  ``‖x0‖ = 1.2``, the batched simulator, one trajectory recorded;
- ``burgers-lqr/sampled-d<d>``: the same as a sampled-data loop, ``h = 0.01``, delays of 0
  and 4 samples; ``sampled-noisy``: with measurement noise, a disturbance, an actuator gain
  and rows of a larger set; ``sampled-unstable``: the gain's sign reversed, stopped at the
  first divergence;
- ``van_der_pol-lqr/reference``: the reference path from 3 initial conditions.

Run it before and after the change, on the same machine (the digests depend on the processor
kind: docs/reproducibility.md), and compare the lines (``diff``):

    python benchmarks/engine_bits.py > before.txt   # on the old code
    python benchmarks/engine_bits.py | diff before.txt -
"""

from __future__ import annotations

# first: pins the numeric libraries' instruction sets before they load (src/runtime.py)
import src  # noqa: F401

# isort: split

import hashlib
import json
import sys
import tempfile
from pathlib import Path

import numpy as np

from src.control import solve_lqr
from src.models import make_controller
from src.problems import make_problem
from src.runtime import limited_threads
from src.simulation import ClosedLoop, SimulationSettings, simulate, simulate_reference
from src.simulation.sampled_data import SampledLoop, simulate_sampled

TESTS = Path(__file__).resolve().parents[1] / "tests"


def digest(*arrays) -> str:
    sha = hashlib.sha256()
    for a in arrays:
        a = np.asarray(a)
        sha.update(a.astype(str).tobytes() if a.dtype.kind in "OU" else a.tobytes())
    return sha.hexdigest()[:16]


def result_digest(run, fields: tuple[str, ...]) -> str:
    stats = getattr(run, "stats", run)
    arrays = [getattr(stats if name in ("n_steps", "n_samples") else run, name) for name in fields]
    for trajectory in getattr(run, "trajectories", None) or []:
        arrays += [trajectory.t, trajectory.x, trajectory.u, trajectory.cost]
    return digest(*arrays)


CONTINUOUS = ("x_final", "t_final", "cost", "final_norm", "status", "n_steps")
SAMPLED = (*CONTINUOUS[:-1], "n_samples", "tail_norm", "settling_time")


def golden() -> None:
    sys.path.insert(0, str(TESTS))
    import test_golden

    from src.tracking import Tracker, TrackingSettings
    from src.trial import TrialRuntime, run_trial

    with tempfile.TemporaryDirectory() as root:
        tracker = Tracker(TrackingSettings(f"sqlite:///{root}/mlflow.db", "bits"))
        runtime = TrialRuntime(Path(root, "cache"), Path(root, "models"), progress=False)
        for arch in test_golden.ARCHS:
            outcome = run_trial(test_golden._spec(arch), tracker, runtime)
            metrics = {k: v for k, v in outcome.metrics.items() if "seconds" not in k}
            text = json.dumps(metrics, sort_keys=True).encode()
            print(f"golden/{arch}: {hashlib.sha256(text).hexdigest()[:16]}")


def lqr_loop(name: str, **params):
    problem = make_problem(name, **params)
    lqr = solve_lqr(problem)
    return problem, make_controller("lqr", problem, lqr)


def burgers() -> None:
    problem, controller = lqr_loop("burgers")
    x0 = problem.sample_at_norm(np.random.default_rng(0), 12, 1.2)
    loop = ClosedLoop.feedback(problem, controller)
    run = simulate(loop, x0, record=False)
    recorded = simulate(loop, x0[:1], record=True, dense_points=3)
    print(f"burgers-lqr/continuous: {result_digest(run, CONTINUOUS)}")
    print(f"burgers-lqr/recorded: {result_digest(recorded, CONTINUOUS)}")
    settings = SimulationSettings(t_final=30.0)
    for delay in (0, 4):
        sampled = simulate_sampled(
            problem, controller, x0, SampledLoop(period=0.01, delay=delay), settings, record=True
        )
        samples = np.stack([x for _, x in sampled.samples])
        print(f"burgers-lqr/sampled-d{delay}: {digest(result_digest(sampled, SAMPLED), samples)}")
    noisy = SampledLoop(
        period=0.02, delay=2, noise=0.05, noise_seed=3,
        disturbance=(0.01,) * problem.n_controls, input_gain=0.9,
    )  # fmt: skip
    sampled = simulate_sampled(problem, controller, x0[:6], noisy, settings, rows=np.arange(6) + 5)
    print(f"burgers-lqr/sampled-noisy: {result_digest(sampled, SAMPLED)}")
    wrong_sign = SampledLoop(period=0.01, input_gain=-1.0)
    sampled = simulate_sampled(
        problem, controller, x0[:4], wrong_sign, settings, stop_on_divergence=True
    )
    print(f"burgers-lqr/sampled-unstable: {result_digest(sampled, SAMPLED)}")


def reference() -> None:
    problem, controller = lqr_loop("van_der_pol")
    x0 = problem.sample_at_norm(np.random.default_rng(1), 3, 1.0)
    run = simulate_reference(ClosedLoop.feedback(problem, controller), x0, record=True)
    print(f"van_der_pol-lqr/reference: {result_digest(run, CONTINUOUS)}")


if __name__ == "__main__":
    with limited_threads(1):
        burgers()
        reference()
        golden()
