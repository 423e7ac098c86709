"""The protocol's training on a GPU against the same trials on CPU cores, side by side.

One seed of every architecture × size of the Burgers protocol (seed 0's training sets, the
first n trajectories of its 128-trajectory set from the dataset cache), each trained as a
trial trains it (float32, the loss rule, ``train.device``), ``--lanes`` trials at once: on
``--device cuda`` the lanes share the GPU, on ``--device cpu`` each is a process on one core.
Prints each trial's seconds, iterations and milliseconds per iteration, the lanes' wall time,
and the whole protocol's training extrapolated from it (``--seeds`` seeds per architecture and
size, the training seconds spread evenly over the same lanes; the data and the closed-loop
tests are not in it). Run both in one go on a machine with a GPU (the prepared check, under ten
minutes on an H100 with 16 cores), with the data set carried from here::

    python benchmarks/gpu_training.py --device cuda --lanes 4
    python benchmarks/gpu_training.py --device cpu --lanes 16

It needs torch, numpy and scipy only (no MLflow, Hydra or BVP solver): the models, the losses
and the optimiser are the platform's own.
"""

from __future__ import annotations

# first: pins the numeric libraries' instruction sets before they load (src/runtime.py)
import src  # noqa: F401

# isort: split

import argparse
import multiprocessing
import time
from pathlib import Path
from types import SimpleNamespace

ARCHS = ("v_nn", "qrnet", "sqrnet", "lambda_nn", "lambda_qrnet", "u_nn", "u_qrnet")
SIZES = (8, 16, 32, 64, 128)


def _subset(dataset, ntraj: int) -> SimpleNamespace:
    """The first ``ntraj`` trajectories of ``dataset``: the arrays the losses read."""
    rows = dataset.traj < ntraj
    return SimpleNamespace(**{k: getattr(dataset, k)[rows] for k in ("x", "lam", "u", "V")})


def _trial(job: tuple[str, int, int, str, int, str]) -> dict:
    """Train one model; its figures."""
    import torch

    from src.control import solve_lqr
    from src.data.dataset import load_dataset
    from src.models import Scaling, make_controller
    from src.problems import make_problem
    from src.training import TrainSettings, train

    arch, ntraj, seed, device, max_iter, path = job
    torch.set_num_threads(1)
    problem = make_problem("burgers")
    lqr = solve_lqr(problem)
    data = _subset(load_dataset(path), ntraj)
    scaling = Scaling.from_data(data.x, data.lam, data.u, data.V)
    model = make_controller(arch, problem, lqr, scaling, seed=seed)
    settings = TrainSettings(max_iter=max_iter, dtype="float32", device=device)
    result = train(model, data, settings, threads=1)
    return {
        "arch": arch,
        "ntraj": ntraj,
        "seconds": result.seconds,
        "iterations": result.iterations,
        "ms_per_iteration": 1e3 * result.seconds / max(result.iterations, 1),
        "final_loss": result.final_loss,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", default="cpu", help="cpu, cuda or cuda:<n>")
    parser.add_argument("--lanes", type=int, default=1, help="trials at once")
    parser.add_argument("--archs", nargs="+", default=list(ARCHS))
    parser.add_argument("--sizes", type=int, nargs="+", default=list(SIZES))
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--seeds", type=int, default=10, help="seeds of the protocol")
    parser.add_argument("--max-iter", type=int, default=30000, help="the safety cap")
    parser.add_argument(
        "--data",
        default=None,
        help="the 128-trajectory training set (default: seed 0's in data/cache/burgers/train)",
    )
    args = parser.parse_args()
    path = args.data or _default_set()
    jobs = [
        (arch, n, args.seed, args.device, args.max_iter, path)
        for n in sorted(args.sizes, reverse=True)  # the longest first
        for arch in args.archs
    ]
    start = time.perf_counter()
    with multiprocessing.get_context("spawn").Pool(args.lanes) as pool:
        rows = []
        for row in pool.imap_unordered(_trial, jobs):
            rows.append(row)
            print(
                f"{row['arch']:13s} n{row['ntraj']:<4d} {row['seconds']:8.1f} s "
                f"{row['iterations']:6d} iterations {row['ms_per_iteration']:7.2f} ms/iteration",
                flush=True,
            )
    wall = time.perf_counter() - start
    total = sum(r["seconds"] for r in rows)
    print(
        f"\n{len(rows)} trials on {args.device} in {args.lanes} lanes: {wall:.0f} s wall, "
        f"{total:.0f} s of training; the protocol ({args.seeds} seeds, "
        f"{len(rows) * args.seeds} models) in {args.lanes} lanes: about "
        f"{total * args.seeds / args.lanes / 60:.1f} min of training"
    )


def _default_set() -> str:
    found = sorted(Path("data/cache/burgers/train").glob("seed0-*/ntraj128.npz"))
    if not found:
        raise SystemExit("no 128-trajectory training set of seed 0 in data/cache (--data PATH)")
    return str(found[0])


if __name__ == "__main__":
    main()
