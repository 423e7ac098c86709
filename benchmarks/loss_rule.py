"""What training to the loss rule costs against the 2000-iteration cap, from release records.

L-BFGS is deterministic, so a capped run is the rule's run stopped at iteration 2000: its
CPU time is the rule's up to there. Without a clock per iteration, a model's capped time is
taken as its CPU time × min(iterations, cap) / iterations (its iterations cost alike). Prints,
per architecture and size, the models, how many the cap would have stopped, the median
iterations and the ratio of CPU times; then the totals, how many models reached the safety
cap, and the cap at which 95 % of the models stop on the rule (the issue's fallback where the
rule costs more than 1.5× the capped run)::

    python benchmarks/loss_rule.py experiments/satellite/trials [--cap 2000]
"""

from __future__ import annotations

# first: pins the numeric libraries' instruction sets before they load (src/runtime.py)
import src  # noqa: F401

# isort: split
import argparse

import numpy as np
import pandas as pd

from src.tracking.records import read_records


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("records", nargs="+", help="records folders of rule-trained trials")
    parser.add_argument("--cap", type=int, default=2000, help="the cap to compare against")
    parser.add_argument("--share", type=float, default=0.95, help="models stopping on the rule")
    args = parser.parse_args()
    rows = []
    for folder in args.records:
        for r in read_records(folder):
            t = r["training"]
            if not t.get("iterations") or "cpu_seconds" not in t:
                continue  # LQR, or a record without CPU time
            rows.append(
                {
                    "arch": r["params"]["arch"]["name"],
                    "ntraj": r["params"]["ntraj"],
                    "iterations": t["iterations"],
                    "safety_cap": r["params"]["train"]["max_iter"],
                    "cpu": t["cpu_seconds"],
                    "capped_cpu": t["cpu_seconds"]
                    * min(t["iterations"], args.cap)
                    / t["iterations"],
                }
            )
    if not rows:
        raise SystemExit("no trained records with CPU times")
    table = pd.DataFrame(rows)
    print(
        f"{'arch':18s} {'traj':>5s} {'models':>6s} {'> cap':>6s} {'median it.':>10s} {'ratio':>6s}"
    )
    for (arch, ntraj), group in table.groupby(["arch", "ntraj"]):
        over = (group["iterations"] > args.cap).sum()
        ratio = group["cpu"].sum() / group["capped_cpu"].sum()
        print(
            f"{arch:18s} {ntraj:5d} {len(group):6d} {over:6d} "
            f"{group['iterations'].median():10.0f} {ratio:6.2f}"
        )
    at_safety = int((table["iterations"] >= table["safety_cap"]).sum())
    ratio = table["cpu"].sum() / table["capped_cpu"].sum()
    share_cap = int(np.ceil(np.quantile(table["iterations"], args.share)))
    print(
        f"\n{len(table)} models: {int((table['iterations'] > args.cap).sum())} would have stopped "
        f"at the cap of {args.cap}; {at_safety} reached the safety cap; CPU time "
        f"{table['cpu'].sum():.0f} s against {table['capped_cpu'].sum():.0f} s capped: "
        f"×{ratio:.2f}; {args.share:.0%} of the models stop on the rule by iteration {share_cap}"
    )


if __name__ == "__main__":
    main()
