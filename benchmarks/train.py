"""Training benchmark on Burgers 64, one torch thread.

Per architecture and training-set size (trajectories of seed 0 from the dataset cache, solved
if missing): milliseconds per loss-and-gradient evaluation in float64 (``ms64``; the value
models' input gradient by autograd), in float64 through the written-out chain rule
(``ms64 cr``) and in float32 (``ms32``), measured side by side, and the ratio of each to the
u-QRnet's float64 evaluation of the same size; then, unless ``--evals-only``, L-BFGS iterations and
evaluations, seconds to train, final loss and stop reason at ``--dtype``, and the paper's
claim that models which output λ or u train faster than the value models, as a ratio of
median seconds.

    python benchmarks/train.py [--sizes 8 32 128] [--archs u_qrnet v_nn ...] [--max-iter 2000]
        [--dtype float32] [--evals-only] [--cache-dir data/cache]

``--pinning`` measures what pinning the instruction sets to AVX2 costs (src/runtime.py): per
architecture and size, a process with the pinning (the platform's default) and one without
(``QRLAB_UNPINNED=1``) each time ``--max-iter`` L-BFGS iterations in float32 (CPU seconds per
iteration) and one loss-and-gradient evaluation, in alternating order over ``--rounds``
rounds, side by side; the ratio is pinned / unpinned, and ``same bits`` says whether the two
trained the same weights (on an AVX2 machine they may; on an AVX-512 one they do not)::

    python benchmarks/train.py --pinning --sizes 128 --max-iter 100 --rounds 2
"""

from __future__ import annotations

# first: pins the numeric libraries' instruction sets before they load (src/runtime.py)
import src  # noqa: F401

# isort: split

import argparse
import copy
import hashlib
import json
import os
import subprocess
import sys
import time

import numpy as np
import torch

from src.config import solver_settings
from src.control import solve_lqr
from src.data.cache import DatasetCache
from src.data.dataset import DatasetSpec
from src.models import ARCHITECTURES, Scaling, make_controller
from src.models.value import InputGradient
from src.problems import make_problem
from src.runtime import PINNED_INSTRUCTION_SETS, UNPINNED_ENV, reuse_freed_memory
from src.training import TrainSettings, loss_and_gradient, train, training_tensors
from src.training.lbfgs import DTYPES

FAMILY_OF = {"value": "value models", "costate": "λ/u models", "control": "λ/u models"}


def ms_per_evaluation(model, tensors, repeats: int = 5) -> float:
    """Median milliseconds of one loss-and-gradient evaluation."""
    params = [p for p in model.parameters() if p.requires_grad]
    times = []
    for _ in range(repeats + 1):
        start = time.perf_counter()
        loss_and_gradient(model, tensors, params)
        times.append(time.perf_counter() - start)
    return 1e3 * float(np.median(times[1:]))


def variants(model) -> dict[str, object]:
    """The model in float64 as trained by default (value models' input gradient by
    autograd), in float64 through the written-out chain rule, and in float32."""
    chain_rule = copy.deepcopy(model)
    if hasattr(chain_rule, "training_input_gradient"):
        chain_rule.training_input_gradient = InputGradient.CHAIN_RULE
    return {
        "ms64": model,
        "ms64 cr": chain_rule,
        "ms32": copy.deepcopy(model).to(DTYPES["float32"]),
    }


def _measure_one(arch: str, size: int, max_iter: int, cache_dir: str) -> dict:
    """One process's figures: CPU seconds per iteration of a float32 training run, ms per
    loss-and-gradient evaluation, and a digest of the trained weights."""
    from src.runtime import instruction_sets_in_force

    problem = make_problem("burgers")
    lqr = solve_lqr(problem)
    spec = DatasetSpec(problem, "train", 0, solver_settings("burgers"))
    data, _ = DatasetCache(cache_dir, spec).get(size, n_jobs=1, progress=False)
    scaling = Scaling.from_data(data.x, data.lam, data.u, data.V)
    model = make_controller(arch, problem, lqr, scaling, seed=0)
    single = copy.deepcopy(model).to(DTYPES["float32"])
    ms = ms_per_evaluation(single, training_tensors(single, data))
    result = train(model, data, TrainSettings(max_iter=max_iter, dtype="float32"))
    weights = b"".join(p.detach().numpy().tobytes() for p in model.parameters())
    return {
        "pinned": instruction_sets_in_force()["pinned"],
        "ms": ms,
        "cpu_per_iteration": result.cpu_seconds / max(result.iterations, 1),
        "iterations": result.iterations,
        "weights": hashlib.sha256(weights).hexdigest(),
    }


def pinning_cost(args: argparse.Namespace) -> None:
    """Pinned against unpinned processes side by side (see the module's docstring)."""
    print(
        f"Burgers 64, seed 0, float32, {args.max_iter} L-BFGS iterations per run, one thread; "
        f"{args.rounds} rounds, pinned and unpinned in alternating order; ratio = pinned / "
        "unpinned (medians)"
    )
    print(
        f"{'arch':18s} {'traj':>5s} {'ms/eval':>17s} {'ratio':>6s} {'CPU ms/iter':>17s} "
        f"{'ratio':>6s}  same bits"
    )
    ratios = []
    for size in args.sizes:
        for arch in args.archs:
            runs: dict[bool, list[dict]] = {True: [], False: []}
            for r in range(args.rounds):
                for pinned in (True, False) if r % 2 == 0 else (False, True):
                    # the parent's pinning variables are in its environment: a clean one
                    unset = (*PINNED_INSTRUCTION_SETS, UNPINNED_ENV)
                    env = {k: v for k, v in os.environ.items() if k not in unset}
                    # set before the child starts: its imports load every library pinned
                    env.update(PINNED_INSTRUCTION_SETS if pinned else {UNPINNED_ENV: "1"})
                    command = [
                        sys.executable,
                        __file__,
                        "--child",
                        arch,
                        str(size),
                        "--max-iter",
                        str(args.max_iter),
                        "--cache-dir",
                        args.cache_dir,
                    ]
                    done = subprocess.run(
                        command, env=env, capture_output=True, text=True, check=True
                    )
                    row = json.loads(done.stdout.strip().splitlines()[-1])
                    assert row["pinned"] == pinned, "the child's pinning is not what was asked"
                    runs[pinned].append(row)
            med = {
                k: {f: float(np.median([r[f] for r in v])) for f in ("ms", "cpu_per_iteration")}
                for k, v in runs.items()
            }
            same = {r["weights"] for r in runs[True]} == {r["weights"] for r in runs[False]}
            ms_ratio = med[True]["ms"] / med[False]["ms"]
            it_ratio = med[True]["cpu_per_iteration"] / med[False]["cpu_per_iteration"]
            ratios.append(it_ratio)
            print(
                f"{arch:18s} {size:5d} {med[True]['ms']:7.2f}/{med[False]['ms']:<7.2f}   "
                f"{ms_ratio:6.3f} {1e3 * med[True]['cpu_per_iteration']:7.2f}/"
                f"{1e3 * med[False]['cpu_per_iteration']:<7.2f}   {it_ratio:6.3f}  {same}",
                flush=True,
            )
    print(
        f"median ratio of CPU time per iteration, pinned / unpinned: {np.median(ratios):.3f} "
        f"[{min(ratios):.3f}, {max(ratios):.3f}]"
    )


def main() -> None:
    if len(sys.argv) > 1 and sys.argv[1] == "--child":
        parser = argparse.ArgumentParser()
        parser.add_argument("--child", nargs=2, metavar=("ARCH", "SIZE"))
        parser.add_argument("--max-iter", type=int)
        parser.add_argument("--cache-dir")
        child = parser.parse_args()
        torch.set_num_threads(1)
        reuse_freed_memory()
        row = _measure_one(child.child[0], int(child.child[1]), child.max_iter, child.cache_dir)
        print(json.dumps(row))
        return
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[8, 32, 128])
    parser.add_argument("--archs", nargs="+", default=sorted(set(ARCHITECTURES) - {"lqr"}))
    parser.add_argument("--max-iter", type=int, default=2000)
    parser.add_argument("--evals-only", action="store_true", help="skip the training runs")
    parser.add_argument("--dtype", default="float32", choices=sorted(DTYPES))
    parser.add_argument("--cache-dir", default="data/cache")
    parser.add_argument("--n-jobs", type=int, default=2, help="workers to solve missing data")
    parser.add_argument("--pinning", action="store_true", help="pinned against unpinned")
    parser.add_argument("--rounds", type=int, default=2, help="--pinning: pairs of processes")
    args = parser.parse_args()
    if args.pinning:
        pinning_cost(args)
        return
    torch.set_num_threads(1)
    # as the entry points do: keep freed activations in the heap (src/runtime.py)
    print(f"glibc malloc thresholds raised: {reuse_freed_memory()}")

    problem = make_problem("burgers")
    lqr = solve_lqr(problem)
    cache = DatasetCache(
        args.cache_dir, DatasetSpec(problem, "train", 0, solver_settings("burgers"))
    )
    rows = []
    print(
        f"Burgers 64, training sets of seed 0, one torch thread, max_iter={args.max_iter}, "
        f"training in {args.dtype}; (×) = ms / u_qrnet's ms64 at the size"
    )
    header = (
        f"{'arch':18s} {'traj':>5s} {'points':>7s} {'ms64':>13s} {'ms64 cr':>13s} {'ms32':>13s} "
        f"{'iters':>6s} {'evals':>6s} {'seconds':>8s} {'final loss':>11s}  stop"
    )
    print(header)
    for size in args.sizes:
        data, _ = cache.get(size, n_jobs=args.n_jobs, progress=True)
        scaling = Scaling.from_data(data.x, data.lam, data.u, data.V)
        unit = None
        for arch in sorted(args.archs, key=lambda a: a != "u_qrnet"):
            model = make_controller(arch, problem, lqr, scaling, seed=0)
            times = {
                label: ms_per_evaluation(variant, training_tensors(variant, data))
                for label, variant in variants(model).items()
            }
            unit = unit or times["ms64"]
            ms = times[{"float32": "ms32", "float64": "ms64"}[args.dtype]]
            row = {"arch": arch, "size": size, "ms": ms, "family": model.family}
            if not args.evals_only:
                settings = TrainSettings(max_iter=args.max_iter, dtype=args.dtype)
                result = train(model, data, settings)
                row.update(
                    iters=result.iterations,
                    evals=result.evaluations,
                    seconds=result.seconds,
                    loss=result.final_loss,
                    stop=result.stop_reason,
                )
            rows.append(row)
            cells = " ".join(f"{t:7.1f} ({t / unit:3.1f})" for t in times.values())
            print(
                f"{arch:18s} {size:5d} {data.n_points:7d} {cells} "
                f"{row.get('iters', 0):6d} {row.get('evals', 0):6d} "
                f"{row.get('seconds', np.nan):8.1f} {row.get('loss', np.nan):11.3e}  "
                f"{row.get('stop', '')}",
                flush=True,
            )
    for size in args.sizes:
        of_size = [r for r in rows if r["size"] == size]
        for key, label in (("ms", "ms per evaluation"), ("seconds", "seconds to train")):
            groups = {}
            for r in of_size:
                if key in r:
                    groups.setdefault(FAMILY_OF[r["family"]], []).append(r[key])
            if len(groups) == 2:
                value, direct = (np.median(groups[k]) for k in ("value models", "λ/u models"))
                verdict = "holds" if direct < value else "does not hold"
                print(
                    f"{size:4d} traj, median {label}: value models {value:.1f}, "
                    f"λ/u models {direct:.1f} -> ratio {value / direct:.2f} "
                    f"(the paper's 'λ/u models train faster' {verdict})"
                )


if __name__ == "__main__":
    main()
