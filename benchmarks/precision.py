"""Float32- against float64-trained controllers on a panel of trials.

Reads the panel from trial sources (an MLflow store, ``sqlite:///…``, or a folder of trial
records), each optionally limited to some sizes (``SOURCE@8,32``), holding the same trials
trained in each precision (every other setting equal), for example::

    python -m src.run -m ntraj=128,32,8 \\
        arch=v_nn,qrnet,sqrnet,lambda_nn,lambda_qrnet,u_nn,u_qrnet seed=0,1,2 \\
        train.dtype=float64,float32 tracking.uri=sqlite:///panel.db \\
        tracking.artifact_location=panel-artifacts progress=false
    python benchmarks/precision.py sqlite:///panel.db

or the committed panel (experiments/burgers/precision/README.md)::

    python benchmarks/precision.py experiments/burgers/precision/trials \\
        experiments/burgers/trials@128 --seeds 0,1,2

and prints, per architecture and size, each precision's median relative test error (with its
seed-to-seed range), the fractions locally and Monte Carlo stable, the median extra cost of
the stable models, iterations and training seconds; then, per architecture, the decision
rule of experiments/burgers/precision/README.md: the median test errors agree when they
differ by no more than the wider of the two seed ranges (at every size with at least two
seeds in each precision), and the fractions stable agree when they differ by no more than
two binomial standard errors of the difference (``2·sqrt(2 p̄(1 - p̄)/n)``, ``p̄`` the
pooled fraction; equal where ``p̄`` is 0 or 1).
"""

from __future__ import annotations

# first: pins the numeric libraries' instruction sets before they load (src/runtime.py)
import src  # noqa: F401

# isort: split

import argparse
import os

import numpy as np
import pandas as pd

from src.tracking.results import source_table

ERROR = "u_relative_mean_l2"


def fractions_agree(a: pd.Series, b: pd.Series) -> tuple[bool, float]:
    """Whether two fractions of 0/1 outcomes agree within two standard errors."""
    n = min(len(a), len(b))
    pooled = (a.sum() + b.sum()) / (len(a) + len(b))
    bound = 2.0 * np.sqrt(2.0 * pooled * (1.0 - pooled) / n)
    return bool(abs(a.mean() - b.mean()) <= bound + 1e-12), float(bound)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "sources",
        nargs="+",
        help="tracking URIs (sqlite:///panel.db) or record folders, each [@size,size…]",
    )
    parser.add_argument("--seeds", help="only these seeds, e.g. 0,1,2")
    args = parser.parse_args()
    os.environ.setdefault("MLFLOW_DISABLE_TELEMETRY", "true")
    table = pd.concat([source_table(source) for source in args.sources], ignore_index=True)
    table = table.drop_duplicates("key")  # a trial found in two sources counts once
    if args.seeds:
        table = table[table["seed"].isin([int(s) for s in args.seeds.split(",")])]
    table = table[table["arch"] != "lqr"]
    tables = {dtype: table[table["dtype"] == dtype] for dtype in ("float64", "float32")}
    print(
        f"{'arch':14s} {'traj':>4s} {'dtype':7s} {'n':>2s} {'median rel. error':>26s} "
        f"{'loc.':>5s} {'MC':>5s} {'extra cost %':>12s} {'iters':>6s} {'seconds':>8s}"
    )
    archs = sorted(set(tables["float64"]["arch"]) & set(tables["float32"]["arch"]))
    sizes = sorted(set(tables["float64"]["ntraj"]) & set(tables["float32"]["ntraj"]))
    verdicts = []
    for arch in archs:
        for size in sizes:
            for dtype, table in tables.items():
                t = table[(table["arch"] == arch) & (table["ntraj"] == size)]
                if t.empty:
                    continue
                stable = t[t["mc_stable"] == 1.0]
                cost = stable["mean_percent_extra_cost"].median() if len(stable) else np.nan
                print(
                    f"{arch:14s} {size:4d} {dtype:7s} {len(t):2d} "
                    f"{t[ERROR].median():9.4f} [{t[ERROR].min():.4f}, {t[ERROR].max():.4f}] "
                    f"{t['locally_stable'].mean():5.2f} {t['mc_stable'].mean():5.2f} "
                    f"{cost:12.3f} {t['train_iterations'].median():6.0f} "
                    f"{t['train_seconds'].median():8.1f}"
                )
        a = tables["float64"][tables["float64"]["arch"] == arch]
        b = tables["float32"][tables["float32"]["arch"] == arch]
        errors_agree, compared = True, []
        for size in sizes:
            ea, eb = (t[t["ntraj"] == size][ERROR] for t in (a, b))
            if min(len(ea), len(eb)) < 2:  # no seed-to-seed spread to compare against
                continue
            compared.append(size)
            spread = max(ea.max() - ea.min(), eb.max() - eb.min())
            errors_agree &= bool(abs(ea.median() - eb.median()) <= spread)
        local, local_bound = fractions_agree(a["locally_stable"], b["locally_stable"])
        mc, mc_bound = fractions_agree(a["mc_stable"], b["mc_stable"])
        ok = errors_agree and local and mc and bool(compared)
        verdicts.append(ok)
        print(
            f"  {arch}: fraction locally stable {a['locally_stable'].mean():.2f} (float64) / "
            f"{b['locally_stable'].mean():.2f} (float32), bound ±{local_bound:.2f}; "
            f"Monte Carlo stable {a['mc_stable'].mean():.2f} / {b['mc_stable'].mean():.2f}, "
            f"bound ±{mc_bound:.2f}; median errors within the seed spread at sizes "
            f"{compared}: {errors_agree} -> {'agree' if ok else 'DISAGREE'}"
        )
        time64, time32 = a["train_seconds"].sum(), b["train_seconds"].sum()
        print(
            f"  {arch}: training seconds float64 {time64:.0f}, float32 {time32:.0f} "
            f"(×{time64 / time32:.2f})"
        )
    thin = [
        f"{arch} n{size}"
        for arch in archs
        for size in sizes
        if min(sum((t["arch"] == arch) & (t["ntraj"] == size)) for t in tables.values()) < 3
    ]
    if thin:
        print(f"\nfewer than 3 seeds in a precision (the panel is incomplete): {', '.join(thin)}")
    if not all(verdicts):
        print("\nfloat32 must not be the default: some architecture disagrees")
    elif thin:
        print("\nevery architecture agrees so far; the decision waits for the whole panel")
    else:
        print("\nfloat32 may be the default: every architecture agrees")


if __name__ == "__main__":
    main()
