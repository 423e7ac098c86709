"""How cost grows with the state dimension: Burgers at N = 16, 32, 64, 128, 256 nodes.

Per N, on one core, in the process's CPU seconds (other work on the machine changes them less
than it changes wall clocks): seconds per open-loop BVP (the default indirect solver,
``--bvps`` initial conditions of the training distribution, LQR warm start included), per
loss-and-gradient evaluation of λ-QRnet and u-QRnet in float32 (on the points of those
trajectories, the median of ``--evals``), and per Monte Carlo initial condition (the LQR
closed loop from ``--mc`` initial conditions at ‖x0 - x_f‖ = 1.2, one batched simulation, the
test's settings). Then the exponent of each cost in N (a least-squares line through
log seconds against log N), as a table and a log-log figure (``--figure``).

``--grid`` adds the stability grid: λ-QRnet and u-QRnet trained on ``--sizes`` trajectories
(seeds ``--seeds``, float32, the loss rule) at each N, Monte Carlo stable or not on the
``--mc`` initial conditions, and their mean extra cost against LQR's on the same initial
conditions (the paper's optimality test; open-loop costs from the BVPs of those initial
conditions). It solves ``max(sizes) × seeds`` BVPs more per N: hours at N = 256.

    python benchmarks/scaling.py [--dims 16 32 64 128 256] [--bvps 3] [--mc 8]
        [--figure scaling.png] [--grid --sizes 8 32 --seeds 0 1 2]
"""

from __future__ import annotations

# first: pins the numeric libraries' instruction sets before they load (src/runtime.py)
import src  # noqa: F401

# isort: split

import argparse
import time
from dataclasses import dataclass

import numpy as np
import torch
from threadpoolctl import threadpool_limits

from src.config import solver_settings
from src.control import solve_lqr
from src.data.solver import make_solver
from src.models import Scaling, make_controller
from src.problems import make_problem
from src.runtime import reuse_freed_memory
from src.simulation import ClosedLoop, SimulationSettings, simulate
from src.training import TrainSettings, loss_and_gradient, train, training_tensors

ARCHS = ("lambda_qrnet", "u_qrnet")
MC_RADIUS = 1.2


@dataclass
class Points:
    """Samples of optimal trajectories: what the losses read."""

    x: np.ndarray
    lam: np.ndarray
    u: np.ndarray
    V: np.ndarray

    @classmethod
    def of(cls, trajectories: list) -> Points:
        return cls(
            *(np.concatenate([getattr(t, k) for t in trajectories]) for k in "x lam u V".split())
        )

    @property
    def n_points(self) -> int:
        return len(self.x)


def solve_all(problem, lqr, x0s) -> tuple[list, list[float]]:
    """The optimal trajectories from ``x0s``, and each solve's seconds."""
    solver = make_solver(problem, lqr, solver_settings("burgers"))
    trajectories, seconds = [], []
    for x0 in x0s:
        start = time.process_time()
        trajectories.append(solver.solve(x0))
        seconds.append(time.process_time() - start)
    return trajectories, seconds


def evaluation_seconds(problem, lqr, data, arch: str, evals: int) -> float:
    """Median seconds of one float32 loss-and-gradient evaluation of ``arch`` on ``data``."""
    scaling = Scaling.from_data(data.x, data.lam, data.u, data.V)
    model = make_controller(arch, problem, lqr, scaling, seed=0).to(torch.float32)
    tensors = training_tensors(model, data)
    params = [p for p in model.parameters() if p.requires_grad]
    loss_and_gradient(model, tensors, params)  # first-call costs are not per evaluation
    seconds = []
    for _ in range(evals):
        start = time.process_time()
        loss_and_gradient(model, tensors, params)
        seconds.append(time.process_time() - start)
    return float(np.median(seconds))


def monte_carlo(problem, controller, x0: np.ndarray):
    """The closed loop of ``controller`` from every row of ``x0``: its simulation, seconds."""
    start = time.process_time()
    sim = simulate(ClosedLoop.feedback(problem, controller), x0, SimulationSettings())
    return sim, time.process_time() - start


def exponent(dims, seconds) -> float:
    """The slope of log seconds against log N."""
    return float(np.polyfit(np.log(dims), np.log(seconds), 1)[0])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dims", type=int, nargs="+", default=[16, 32, 64, 128, 256])
    parser.add_argument("--bvps", type=int, default=3, help="BVPs timed per N")
    parser.add_argument("--evals", type=int, default=20, help="loss evaluations timed")
    parser.add_argument("--mc", type=int, default=8, help="Monte Carlo initial conditions")
    parser.add_argument("--figure", default=None, help="where to save the log-log figure")
    parser.add_argument("--grid", action="store_true", help="the stability grid too")
    parser.add_argument("--sizes", type=int, nargs="+", default=[8, 32])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    args = parser.parse_args()
    reuse_freed_memory()  # as the entry points do (src/runtime.py)
    threadpool_limits(1)
    torch.set_num_threads(1)

    rows = []
    for n in args.dims:
        problem = make_problem("burgers", n_states=n)
        lqr = solve_lqr(problem)
        rng = np.random.default_rng(2026)
        starts = problem.sample_initial_conditions(rng, args.bvps)
        trajectories, bvp_seconds = solve_all(problem, lqr, starts)
        data = Points.of(trajectories)
        row = {"N": n, "bvp": float(np.median(bvp_seconds))}
        for arch in ARCHS:
            row[arch] = evaluation_seconds(problem, lqr, data, arch, args.evals)
        x0 = problem.sample_at_norm(rng, args.mc, MC_RADIUS)
        lqr_sim, mc_seconds = monte_carlo(problem, make_controller("lqr", problem, lqr), x0)
        row["mc"] = mc_seconds / args.mc
        print(
            f"N={n:4d}: BVP {row['bvp']:8.2f} s, loss+grad "
            f"λ-QRnet {row['lambda_qrnet'] * 1e3:7.2f} ms, "
            f"u-QRnet {row['u_qrnet'] * 1e3:7.2f} ms ({data.n_points} points), "
            f"Monte Carlo {row['mc']:6.2f} s per IC",
            flush=True,
        )
        if args.grid:
            _grid(problem, lqr, x0, lqr_sim, args, rng)
        rows.append(row)

    dims = [r["N"] for r in rows]
    print("\ncost  ~ N^k  (least squares on log-log)")
    for name, label in (
        ("bvp", "BVP"),
        ("lambda_qrnet", "λ-QRnet loss+grad"),
        ("u_qrnet", "u-QRnet loss+grad"),
        ("mc", "Monte Carlo per IC"),
    ):
        seconds = [r[name] for r in rows]
        k = exponent(dims, seconds) if len(dims) > 1 else float("nan")
        print(f"  {label:20s} k = {k:5.2f}   " + "  ".join(f"{s:.3g}" for s in seconds))
    if args.figure:
        _figure(rows, args.figure)


def _grid(problem, lqr, x0, lqr_sim, args, rng) -> None:
    """λ-/u-QRnet at each size and seed: Monte Carlo stable, and extra cost against LQR's
    closed-loop cost from the same initial conditions."""
    solver = make_solver(problem, lqr, solver_settings("burgers"))
    optimal = np.array([solver.solve(x).V[0] for x in x0])
    lqr_extra = 100 * np.nanmean(lqr_sim.cost / optimal - 1)
    for seed in args.seeds:
        starts = problem.sample_initial_conditions(np.random.default_rng(seed), max(args.sizes))
        trajectories, _ = solve_all(problem, lqr, starts)
        for size in args.sizes:
            data = Points.of(trajectories[:size])
            scaling = Scaling.from_data(data.x, data.lam, data.u, data.V)
            for arch in ARCHS:
                model = make_controller(arch, problem, lqr, scaling, seed=seed)
                train(model, data, TrainSettings(dtype="float32"))
                sim, _ = monte_carlo(problem, model, x0)
                stable = bool(np.all(sim.converged))
                extra = 100 * np.nanmean(sim.cost / optimal - 1)
                print(
                    f"    {arch:13s} n{size:<3d} s{seed}: Monte Carlo stable {stable}, "
                    f"extra cost {extra:6.2f} % (LQR {lqr_extra:6.2f} %)",
                    flush=True,
                )


def _figure(rows, path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    dims = np.array([r["N"] for r in rows])
    fig, ax = plt.subplots(figsize=(6, 4))
    for name, label in (
        ("bvp", "BVP (s)"),
        ("lambda_qrnet", "λ-QRnet loss+grad (s)"),
        ("u_qrnet", "u-QRnet loss+grad (s)"),
        ("mc", "Monte Carlo per IC (s)"),
    ):
        seconds = np.array([r[name] for r in rows])
        k = exponent(dims, seconds) if len(dims) > 1 else float("nan")
        ax.loglog(dims, seconds, "o-", label=f"{label}, k = {k:.2f}")
    ax.set_xlabel("N (Burgers nodes)")
    ax.set_ylabel("CPU seconds, one core")
    ax.set_xticks(dims, [str(d) for d in dims])
    ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
    ax.legend(fontsize=8)
    ax.set_title("Cost against the state dimension")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    print(f"figure: {path}")


if __name__ == "__main__":
    main()
