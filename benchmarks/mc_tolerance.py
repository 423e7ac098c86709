"""The Monte Carlo simulator's tolerances, chosen by convergence against the reference.

For a panel of trained Burgers controllers (``--models arch:ntraj:seed``, trained here with
the protocol's settings, or loaded from ``--models-dir`` when trained before) and LQR: a
reference simulation of the first ``--reference-count`` Monte Carlo initial conditions, then
the batched simulator at every ``--rtols`` (``atol = rtol / 100``) on the same initial
conditions. The reference is the reference path (``--reference solve_ivp``: scipy's Radau at
rtol 1e-10, one trajectory at a time, about 20 s per Burgers trajectory) or the batched
simulator itself at rtol 1e-10, atol 1e-12 (``--reference batched``; checked against the
reference path by the test suite), which affords all 100 initial conditions. Per model and
tolerance: seconds (scaled to the 100 ICs), mean steps per IC, whether every trajectory's status and
failure verdict (final norm ≥ 1e-3) equal the reference's, the largest relative cost
difference (trajectories that reach ``x_f`` in both: the costs the protocol reports), and the
relative difference of the worst final norm. The last lines name the loosest tolerance at
which the whole panel meets the criteria of docs/closed-loop-tests.md (verdicts equal, costs
to 1e-4, worst final norms to 1e-2).

    python benchmarks/mc_tolerance.py [--models sqrnet:8:0 u_nn:16:0 ...]
        [--rtols 1e-8 1e-7 1e-6 1e-5] [--reference-count 100] [--models-dir data/bench-models]
        [--loose-after 50 --loose-rtol 1e-4]
"""

from __future__ import annotations

# first: pins the numeric libraries' instruction sets before they load (src/runtime.py)
import src  # noqa: F401

# isort: split

import argparse
import dataclasses
import time
from pathlib import Path

import numpy as np
import torch
from threadpoolctl import threadpool_limits

from src.config import solver_settings
from src.control import solve_lqr
from src.data.cache import fetch, monte_carlo_set
from src.data.dataset import DatasetSpec
from src.evaluation.monte_carlo import STABILITY_THRESHOLD
from src.models import Scaling, make_controller
from src.models.io import load_controller, save_controller
from src.problems import make_problem
from src.runtime import reuse_freed_memory
from src.simulation import ClosedLoop, simulate, simulate_reference
from src.simulation.simulate import SimulationSettings
from src.training import TrainSettings, train

DEFAULT_MODELS = ["u_qrnet:8:0", "qrnet:8:0", "sqrnet:8:0", "u_nn:8:0", "v_nn:16:0", "u_nn:64:0"]
COST_RTOL, NORM_RTOL = 1e-4, 1e-2


def trained(problem, lqr, spec: str, models_dir: Path, dtype: str, cache_dir: str):
    """The controller ``arch:ntraj:seed``, trained with the protocol's L-BFGS settings."""
    arch, ntraj, seed = spec.split(":")
    if arch == "lqr":
        return make_controller("lqr", problem, lqr)
    path = models_dir / f"{arch}-n{ntraj}-s{seed}-{dtype}.safetensors"
    if path.exists():
        return load_controller(path, problem, arch=arch)
    train_spec = DatasetSpec(problem, "train", int(seed), solver_settings("burgers"))
    data, _ = fetch(cache_dir, train_spec, int(ntraj), progress=False)
    scaling = Scaling.from_data(data.x, data.lam, data.u, data.V)
    model = make_controller(arch, problem, lqr, scaling, seed=int(seed))
    train(model, data, TrainSettings(dtype=dtype))
    path.parent.mkdir(parents=True, exist_ok=True)
    save_controller(model, path)
    return model


def compare(fast, ref) -> dict:
    """How far the batched simulation ``fast`` is from the reference ``ref``."""
    same_status = bool(np.all(fast.status == ref.status))
    failed_fast = ~(fast.final_norm < STABILITY_THRESHOLD)
    failed_ref = ~(ref.final_norm < STABILITY_THRESHOLD)
    # the costs the protocol reports: trajectories that reach x_f (a steady state elsewhere
    # accumulates cost at a constant rate, so its cost is as ill-conditioned as its stop time)
    both = fast.converged & ref.converged & ~failed_fast & ~failed_ref
    cost = np.abs(fast.cost[both] - ref.cost[both]) / np.abs(ref.cost[both])
    worst_fast, worst_ref = np.max(fast.final_norm), np.max(ref.final_norm)
    norm = abs(worst_fast - worst_ref) / worst_ref if np.isfinite(worst_ref) else 0.0
    return {
        "same_status": same_status,
        "same_verdicts": bool(np.all(failed_fast == failed_ref)),
        "cost": float(cost.max()) if cost.size else 0.0,
        "worst_norm": float(norm),
        "worst": float(worst_fast),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--models", nargs="+", default=["lqr:0:0", *DEFAULT_MODELS])
    parser.add_argument("--rtols", type=float, nargs="+", default=[1e-8, 1e-7, 1e-6, 1e-5])
    parser.add_argument("--reference-count", type=int, default=100)
    parser.add_argument("--reference", choices=["solve_ivp", "batched"], default="batched")
    parser.add_argument("--loose-after", type=float, default=150.0, help="eval.simulation's")
    parser.add_argument("--loose-rtol", type=float, default=1e-5, help="(loose_atol: /100)")
    parser.add_argument("--dtype", default="float32", help="training precision of the panel")
    parser.add_argument("--models-dir", default="data/bench-models")
    parser.add_argument("--cache-dir", default="data/cache")
    args = parser.parse_args()
    reuse_freed_memory()  # as the entry points do (src/runtime.py)
    problem = make_problem("burgers")
    lqr = solve_lqr(problem)
    mc_spec = DatasetSpec.monte_carlo(problem, 0, solver_settings("burgers"), 1.2)
    mc = monte_carlo_set(args.cache_dir, mc_spec, 100)
    threadpool_limits(1)
    torch.set_num_threads(1)
    k = max(1, min(args.reference_count, len(mc.x0)))
    x0, scale = mc.x0[:k], len(mc.x0) / k
    base = SimulationSettings(
        loose_after=args.loose_after, loose_rtol=args.loose_rtol, loose_atol=args.loose_rtol / 100
    )
    print(
        f"Burgers Monte Carlo, {k} of {len(mc.x0)} ICs (seconds scaled ×{scale:g}); reference: "
        + ("solve_ivp Radau" if args.reference == "solve_ivp" else "batched simulator")
        + " at rtol 1e-10; batched simulator at atol = rtol/100"
        + (
            f", from t = {base.loose_after:g} at rtol {base.loose_rtol:g}"
            if base.loose_after < base.t_final
            else ""
        )
    )
    print(
        f"{'model':16s} {'rtol':>7s} {'seconds':>8s} {'steps':>6s} {'status':>6s} "
        f"{'verdict':>7s} {'cost diff':>9s} {'worst diff':>10s} {'worst':>9s}"
    )
    meets: dict[float, bool] = dict.fromkeys(args.rtols, True)
    for spec in args.models:
        model = trained(problem, lqr, spec, Path(args.models_dir), args.dtype, args.cache_dir)
        loop = ClosedLoop.feedback(problem, model)
        start = time.perf_counter()
        if args.reference == "solve_ivp":
            ref = simulate_reference(loop, x0, base)
        else:
            tight = dataclasses.replace(base, rtol=1e-10, atol=1e-12, loose_after=base.t_final)
            ref = simulate(loop, x0, tight)
        ref_seconds = (time.perf_counter() - start) * scale
        names, counts = np.unique(ref.status, return_counts=True)
        statuses = ", ".join(f"{s} {c}" for s, c in zip(names, counts, strict=True))
        print(
            f"{spec:16s} {'ref':>7s} {ref_seconds:8.1f} {np.mean(ref.stats.n_steps):6.0f} "
            f"{'':6s} {'':7s} {'':9s} {'':10s} {np.max(ref.final_norm):9.3e}  ({statuses})"
        )
        for rtol in args.rtols:
            settings = dataclasses.replace(base, rtol=rtol, atol=rtol / 100)
            fast = simulate(loop, x0, settings)
            c = compare(fast, ref)
            ok = c["same_status"] and c["same_verdicts"]
            ok &= c["cost"] <= COST_RTOL and c["worst_norm"] <= NORM_RTOL
            meets[rtol] &= ok
            print(
                f"{'':16s} {rtol:7.0e} {fast.stats.seconds * scale:8.2f} "
                f"{np.mean(fast.stats.n_steps):6.0f} "
                f"{'same' if c['same_status'] else 'DIFF':>6s} "
                f"{'same' if c['same_verdicts'] else 'DIFF':>7s} {c['cost']:9.1e} "
                f"{c['worst_norm']:10.1e} {c['worst']:9.3e}" + ("" if ok else "  <- fails"),
                flush=True,
            )
    passing = [r for r in sorted(args.rtols) if meets[r]]
    print(f"\ntolerances meeting the criteria on every model: {passing or 'none'}")
    if passing:
        print(f"loosest: rtol {max(passing):g}, atol {max(passing) / 100:g}")


if __name__ == "__main__":
    main()
