"""``python -m src.trial.reevaluate <problem> <arch> <ntraj> <seed> [--cache-dir DIR]``: a
release trial loaded from its shipped model file (:func:`src.trial.load_shipped`), its record's
figures of merit printed beside the ones recomputed from it (:func:`src.trial.reevaluate`; the
test error where ``--cache-dir`` holds the test set). No training, no BVP solve.

``python -m src.trial.reevaluate --ship-monte-carlo <problem> --cache-dir DIR`` writes the
problem's Monte Carlo set beside its models (``models/monte_carlo.npz``), which the
re-evaluation reads.
"""

from __future__ import annotations

import argparse
import time

from src.trial.shipped import load_shipped, reevaluate, ship_monte_carlo


def main(argv: list[str] | None = None) -> None:
    """Load a release trial and print its record's figures beside those recomputed from the
    shipped model."""
    parser = argparse.ArgumentParser(description=main.__doc__.splitlines()[0])
    parser.add_argument("trial", nargs="*", help="problem arch ntraj seed")
    parser.add_argument("--cache-dir", default=None, help="a data cache holding the test set")
    parser.add_argument("--ship-monte-carlo", metavar="PROBLEM")
    args = parser.parse_args(argv)
    if args.ship_monte_carlo:
        print(ship_monte_carlo(args.ship_monte_carlo, args.cache_dir or "data/cache"))
        return
    if len(args.trial) != 4:
        parser.error("give problem, arch, ntraj and seed")
    problem, arch, ntraj, seed = args.trial
    start = time.perf_counter()
    shipped = load_shipped(problem, arch, int(ntraj), int(seed))
    again = reevaluate(shipped, cache_dir=args.cache_dir)
    commit = shipped.record["code"]["commit"][:12]
    print(f"{shipped.record['name']} ({shipped.path.name}, commit {commit})")
    for metric, (recorded, recomputed) in again.items():
        same = "same" if recorded == recomputed else f"differs by {recomputed - recorded:+.3g}"
        print(f"  {metric:28s} recorded {recorded:<12.6g} recomputed {recomputed:<12.6g} {same}")
    print(f"  {time.perf_counter() - start:.1f} s, no training")


if __name__ == "__main__":
    main()
