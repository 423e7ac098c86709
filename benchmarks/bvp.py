"""Open-loop solver benchmark on Burgers 64, one core.

Solves the same seeded initial conditions (half from the training distribution, half rescaled
to ``‖x0‖_w = 1.2``) with each solver and prints, per solver, the median seconds per
trajectory (LQR warm start included), the success rate, points per trajectory, the largest
``V(x0)`` difference against the default solver, and the speed ratio against scipy's
``solve_bvp`` driven the straightforward way (finite-difference Jacobians, LQR warm start,
tol 1e-4) in the same run. The reference costs of ``tests/data/optimal_costs.json`` are checked too.

    python benchmarks/bvp.py [--count 4] [--skip-baseline]
"""

from __future__ import annotations

# first: pins the numeric libraries' instruction sets before they load (src/runtime.py)
import src  # noqa: F401

# isort: split

import argparse
import json
import time
from pathlib import Path

import numpy as np
from scipy.integrate import solve_bvp
from threadpoolctl import threadpool_limits

from src.config import solver_settings
from src.control import solve_lqr
from src.data.checks import reached_steady_state
from src.data.solver import make_solver
from src.data.trajectory import BVPFailure, lqr_warm_start
from src.problems import make_problem
from src.runtime import reuse_freed_memory

REFERENCE = Path(__file__).resolve().parents[1] / "tests" / "data" / "optimal_costs.json"


def straightforward_solve_bvp(problem, lqr, x0, settings):
    """solve_bvp with finite-difference Jacobians on the LQR warm start, tol 1e-4, the
    horizon range of ``settings``."""
    n = problem.n_states
    T = settings.horizon_initial
    warm, _ = lqr_warm_start(problem, lqr, x0, T, rtol=1e-4, atol=1e-12)

    def fun(_t, z):
        dx, dl, dv, _ = problem.hamiltonian_system(z[:n].T, z[n : 2 * n].T)
        return np.vstack([dx.T, dl.T, dv[None]])

    def bc(ya, yb):
        return np.concatenate([ya[:n] - x0, yb[n:]])

    t, z = warm.t, np.vstack([warm.x.T, warm.lam.T, warm.V[None]])
    while True:
        sol = solve_bvp(fun, bc, t, z, tol=1e-4, max_nodes=5000)
        if sol.status != 0:
            raise BVPFailure(sol.message)
        xT, lT = sol.y[:n, -1:].T, sol.y[n : 2 * n, -1:].T
        if reached_steady_state(problem, xT, problem.optimal_control(xT, lT), 1e-5):
            return sol.y[2 * n, 0], sol.x.size
        if T >= settings.horizon_max:
            raise BVPFailure("no steady state")
        T_new = min(1.2 * T, settings.horizon_max)
        ext = np.linspace(T, T_new, 6)[1:]
        t = np.concatenate([sol.x, ext])
        z = np.hstack([sol.y, np.repeat(sol.y[:, -1:], ext.size, axis=1)])
        T = T_new


def run(name, solve, x0s):
    seconds, values, points, failures = [], [], [], 0
    for x0 in x0s:
        start = time.perf_counter()
        try:
            V0, npts = solve(x0)
        except BVPFailure:
            failures += 1
            values.append(np.nan)
            continue
        seconds.append(time.perf_counter() - start)
        values.append(V0)
        points.append(npts)
    return {
        "name": name,
        "median_s": float(np.median(seconds)) if seconds else np.nan,
        "success": 1 - failures / len(x0s),
        "points": (min(points), int(np.median(points)), max(points)) if points else None,
        "V0": np.array(values),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--count", type=int, default=4, help="initial conditions per distribution")
    parser.add_argument("--seed", type=int, default=2026)
    parser.add_argument("--skip-baseline", action="store_true")
    args = parser.parse_args()
    reuse_freed_memory()  # as the entry points do (src/runtime.py)

    threadpool_limits(1)
    problem = make_problem("burgers")
    lqr = solve_lqr(problem)
    rng = np.random.default_rng(args.seed)
    x0s = np.vstack(
        [
            problem.sample_initial_conditions(rng, args.count),
            problem.sample_at_norm(rng, args.count, 1.2),
        ]
    )
    indirect = make_solver(problem, lqr, solver_settings("burgers"))
    direct = make_solver(problem, lqr, solver_settings("burgers", "direct"))
    # One untimed solve each: building the NLP (direct) and first-call costs (imports, caches)
    # are not per-trajectory costs.
    direct.solve(x0s[0])
    indirect.solve(x0s[0])

    def solve_with(solver):
        def solve(x0):
            traj = solver.solve(x0)
            return traj.V[0], len(traj)

        return solve

    results = [
        run("indirect (riccati, default)", solve_with(indirect), x0s),
        run("direct (CasADi Radau, IPOPT)", solve_with(direct), x0s),
    ]
    if not args.skip_baseline:
        results.append(
            run(
                "scipy solve_bvp, FD Jacobians",
                lambda x0: straightforward_solve_bvp(problem, lqr, x0, solver_settings("burgers")),
                x0s,
            )
        )
    base = results[-1]["median_s"] if not args.skip_baseline else np.nan
    ref_V0 = results[0]["V0"]
    print(
        f"Burgers 64, {len(x0s)} initial conditions "
        f"({args.count} training, {args.count} at norm 1.2), one core"
    )
    print(
        f"{'solver':32s} {'median s/traj':>13s} {'success':>8s} {'points min/med/max':>19s} "
        f"{'max |ΔV0|/V0':>13s} {'speed-up vs FD':>14s}"
    )
    for r in results:
        dv = np.nanmax(np.abs(r["V0"] - ref_V0) / ref_V0)
        pts = "/".join(map(str, r["points"])) if r["points"] else "-"
        print(
            f"{r['name']:32s} {r['median_s']:13.3f} {r['success']:8.0%} {pts:>19s} "
            f"{dv:13.2e} {base / r['median_s']:14.2f}"
        )

    cases = json.loads(REFERENCE.read_text())["burgers"]
    print("\nreference initial conditions (tests/data/optimal_costs.json)")
    for solver_name, solver in (("indirect", indirect), ("direct", direct)):
        errors, times = [], []
        for case in cases:
            start = time.perf_counter()
            traj = solver.solve(np.array(case["x0"]))
            times.append(time.perf_counter() - start)
            errors.append(abs(traj.V[0] - case["V0"]) / case["V0"])
        print(
            f"  {solver_name:9s} max rel V0 error {max(errors):.2e}, "
            f"median {np.median(times):.3f} s"
        )


if __name__ == "__main__":
    main()
