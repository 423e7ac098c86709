"""Monte Carlo benchmark on Burgers 64, one core.

The 100 Monte Carlo initial conditions at ``‖x0‖_w = 1.2`` (seed 0, from the dataset cache,
solved if missing) under LQR and under a u-QRnet trained on ``--ntraj`` training trajectories
of seed 0: seconds of the batched simulator and of the reference path (scipy ``solve_ivp``,
Radau, rtol 1e-10, one trajectory at a time) on the same initial conditions, their ratio, and
the largest differences in final norm, final time and accumulated cost; then the whole
closed-loop test suite (accuracy on the test set, linear stability, Monte Carlo stability and
optimality) on the u-QRnet, timed per test.

    python benchmarks/mc.py [--ntraj 32] [--reference-count 100] [--test-ntraj 400]
        [--cache-dir data/cache] [--n-jobs 2]

``--reference-count k`` runs the reference on the first ``k`` initial conditions only and
scales its time by ``100/k`` for the ratio (said so in the output).
"""

from __future__ import annotations

# first: pins the numeric libraries' instruction sets before they load (src/runtime.py)
import src  # noqa: F401

# isort: split

import argparse
import time

import numpy as np
import torch
from threadpoolctl import threadpool_limits

from src.config import solver_settings
from src.control import solve_lqr
from src.data.cache import fetch, monte_carlo_set
from src.data.dataset import DatasetSpec
from src.evaluation import (
    EvaluationSets,
    evaluate,
    monte_carlo_optimality,
    monte_carlo_stability,
)
from src.models import Scaling, make_controller
from src.problems import make_problem
from src.runtime import reuse_freed_memory
from src.simulation import ClosedLoop, simulate, simulate_reference
from src.training import TrainSettings, train


def compare(name, problem, controller, mc, reference_count: int) -> None:
    loop = ClosedLoop.feedback(problem, controller)
    fast = simulate(loop, mc.x0)
    k = reference_count
    ref = simulate_reference(loop, mc.x0[:k])
    ref_total = ref.stats.seconds * len(mc.x0) / k
    rel = lambda a, b: np.abs(a - b) / np.abs(b)  # noqa: E731
    same = fast.status[:k] == ref.status
    stab = monte_carlo_stability(fast)
    opt = monte_carlo_optimality(fast, mc.V0, stab.stable)
    ref_opt = monte_carlo_optimality(ref, mc.V0[:k], True)
    print(f"\n{name}")
    print(
        f"  batched simulator   {fast.stats.seconds:8.2f} s for {len(mc.x0)} ICs "
        f"({np.mean(fast.stats.n_steps):.0f} steps per IC, statuses {_counts(fast.status)})"
    )
    scaled = f" (measured on {k}, ×{len(mc.x0) / k:g})" if k < len(mc.x0) else ""
    print(
        f"  reference solve_ivp {ref_total:8.2f} s for {len(mc.x0)} ICs{scaled} "
        f"({np.mean(ref.stats.n_steps):.0f} steps per IC)"
    )
    print(f"  speed-up            {ref_total / fast.stats.seconds:8.1f}×")
    print(f"  same status         {same.sum()}/{k}")
    print(
        f"  max rel. difference final norm {np.max(rel(fast.final_norm[:k], ref.final_norm)):.2e}, "
        f"final state {np.max(_rel_state(fast.x_final[:k], ref.x_final)):.2e}, "
        f"final time {np.max(rel(fast.t_final[:k], ref.t_final)):.2e}, "
        f"cost {np.max(rel(fast.cost[:k], ref.cost)):.2e}"
    )
    print(
        f"  worst final norm {stab.worst_final_norm:.3e}, failed {stab.n_failed}, "
        f"stable {stab.stable}; percent extra cost mean {opt.mean:.4f} median {opt.median:.4f} "
        f"(reference on {k}: mean {ref_opt.mean:.4f})"
    )


def _rel_state(a, b):
    return np.linalg.norm(a - b, axis=1) / np.linalg.norm(b, axis=1)


def _counts(status) -> str:
    names, counts = np.unique(status, return_counts=True)
    return ", ".join(f"{n} {c}" for n, c in zip(names, counts, strict=True))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ntraj", type=int, default=32, help="training trajectories")
    parser.add_argument("--max-iter", type=int, default=2000)
    parser.add_argument("--reference-count", type=int, default=100)
    parser.add_argument("--test-ntraj", type=int, default=400, help="test set (paper: 400)")
    parser.add_argument("--cache-dir", default="data/cache")
    parser.add_argument("--n-jobs", type=int, default=2, help="workers to solve missing data")
    args = parser.parse_args()
    reuse_freed_memory()  # as the entry points do (src/runtime.py)

    problem = make_problem("burgers")
    lqr = solve_lqr(problem)
    settings = solver_settings("burgers")
    mc_spec = DatasetSpec.monte_carlo(problem, 0, settings, 1.2)
    mc = monte_carlo_set(args.cache_dir, mc_spec, 100, n_jobs=args.n_jobs)
    train_spec = DatasetSpec(problem, "train", 0, settings)
    train_set, _ = fetch(args.cache_dir, train_spec, args.ntraj, n_jobs=args.n_jobs)
    test_spec = DatasetSpec(problem, "test", 0, settings)
    test_set, _ = fetch(args.cache_dir, test_spec, args.test_ntraj, n_jobs=args.n_jobs)
    # Everything timed below runs on one core.
    threadpool_limits(1)
    torch.set_num_threads(1)
    scaling = Scaling.from_data(train_set.x, train_set.lam, train_set.u, train_set.V)
    u_qrnet = make_controller("u_qrnet", problem, lqr, scaling, seed=0)
    result = train(u_qrnet, train_set, TrainSettings(max_iter=args.max_iter))
    print(
        f"Burgers 64, Monte Carlo set: {len(mc.x0)} ICs at norm {mc.radius}, seed {mc.seed}; "
        f"u_qrnet trained on {args.ntraj} trajectories: {result.iterations} iterations, "
        f"{result.seconds:.1f} s, loss {result.final_loss:.3e}"
    )
    k = max(1, min(args.reference_count, len(mc.x0)))
    compare("lqr", problem, make_controller("lqr", problem, lqr), mc, k)
    compare("u_qrnet", problem, u_qrnet, mc, k)

    start = time.perf_counter()
    report = evaluate(problem, u_qrnet, EvaluationSets(test_set, mc))
    wall = time.perf_counter() - start
    seconds = ", ".join(f"{name} {s:.2f} s" for name, s in report.seconds.items())
    print(f"\nwhole closed-loop test suite, u_qrnet ({test_set.n_points} test points): {seconds}")
    print(f"  wall {wall:.2f} s")
    for key, value in report.metrics().items():
        if not key.startswith("seconds"):
            print(f"  {key:28s} {value:.6g}")


if __name__ == "__main__":
    main()
