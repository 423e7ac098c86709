"""``python -m src.trial.reevaluate <problem> <arch> <ntraj> <seed> [--cache-dir DIR]``: a
release trial loaded from its shipped model file (:func:`src.trial.load_shipped`), its record's
figures of merit printed beside the ones recomputed from it (:func:`src.trial.reevaluate`; the
test error where ``--cache-dir`` holds the test set). No training, no BVP solve.

``--pyfunc DIR`` also writes the controller as an MLflow pyfunc model into the new folder DIR
(``mlflow.pyfunc.load_model(DIR).predict(x)`` is ``u(x)``, without qrlab's code; the input
example is the shipped Monte Carlo set's first three initial conditions).

``python -m src.trial.reevaluate --ship-monte-carlo <problem> --cache-dir DIR`` writes the
problem's Monte Carlo set beside its models (``models/monte_carlo.npz``), which the
re-evaluation reads.
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

from src.cli import exit_invalid
from src.trial.shipped import (
    EXPERIMENTS,
    load_shipped,
    reevaluate,
    ship_monte_carlo,
    shipped_monte_carlo,
)


def main(argv: list[str] | None = None) -> None:
    """Load a release trial and print its record's figures beside those recomputed from the
    shipped model."""
    parser = argparse.ArgumentParser(description=main.__doc__.splitlines()[0])
    parser.add_argument("trial", nargs="*", help="problem arch ntraj seed")
    parser.add_argument("--cache-dir", default=None, help="a data cache holding the test set")
    parser.add_argument("--ship-monte-carlo", metavar="PROBLEM")
    parser.add_argument("--pyfunc", metavar="DIR", help="save it as an MLflow pyfunc model")
    parser.add_argument("--root", default=str(EXPERIMENTS), help="the release's experiments/")
    args = parser.parse_args(argv)
    if args.ship_monte_carlo:
        try:  # no records, or a set solved here that is not the one they name
            cache_dir = args.cache_dir or "data/cache"
            path = ship_monte_carlo(args.ship_monte_carlo, cache_dir, args.root)
        except (LookupError, ValueError) as exc:
            exit_invalid(exc)
        print(path)
        return
    if len(args.trial) != 4:
        parser.error("give problem, arch, ntraj and seed")
    problem, arch, ntraj, seed = args.trial
    if not (ntraj.isdigit() and seed.isdigit()):
        parser.error(f"ntraj and seed must be non-negative integers, got {ntraj!r}, {seed!r}")
    start = time.perf_counter()
    try:  # no such trial, or nothing shipped to check it with
        shipped = load_shipped(problem, arch, int(ntraj), int(seed), args.root)
        again = reevaluate(shipped, args.root, cache_dir=args.cache_dir)
    except (LookupError, FileNotFoundError, ValueError) as exc:
        exit_invalid(exc)
    commit = shipped.record["code"]["commit"][:12]
    print(f"{shipped.record['name']} ({shipped.path.name}, commit {commit})")
    for metric, (recorded, recomputed) in again.items():
        equal = recorded == recomputed or (math.isnan(recorded) and math.isnan(recomputed))
        same = "same" if equal else f"differs by {recomputed - recorded:+.3g}"
        print(f"  {metric:28s} recorded {recorded:<12.6g} recomputed {recomputed:<12.6g} {same}")
    print(f"  {time.perf_counter() - start:.1f} s, no training")
    if args.pyfunc:
        from src.tracking.controller_model import save_controller_model

        example = shipped_monte_carlo(Path(args.root) / problem / "models").x0[:3]
        saved = save_controller_model(shipped.controller, args.pyfunc, example)
        print(f"  MLflow pyfunc model: {saved}")


if __name__ == "__main__":
    main()
