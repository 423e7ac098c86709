"""The protocol's iteration cap against training to the loss rule, model by model.

Reads trial sources (an MLflow store, ``sqlite:///…``, or a folder of trial records, each
optionally limited to some sizes, ``SOURCE@128``) holding the same trials (architecture,
size, seed, every other setting equal) trained under the protocol's cap and under a higher
one, where L-BFGS stops on the loss rule (``ftol``) instead, for example::

    python -m src.run -m experiment=paper_burgers ntraj=128 \\
        arch=v_nn,qrnet,lambda_qrnet,u_nn,u_qrnet seed=0 train.max_iter=30000 \\
        paths.records_dir=experiments/burgers/iteration_cap/trials
    python benchmarks/iteration_cap.py experiments/burgers/iteration_cap/trials \\
        experiments/burgers/trials@128

and prints, per pair, the iterations each used (``*``: stopped by the loss rule), the
relative test error of ``u``, the verdicts (locally / Monte Carlo stable), the worst final
norm, the mean extra cost and the training seconds; then how many verdicts changed and the
median ratio of the errors (higher cap over the cap). The cap is the smallest
``max_iter`` in the sources; every larger one is the higher cap.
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
PAIR = ["arch", "ntraj", "seed"]


def pairs(table: pd.DataFrame) -> pd.DataFrame:
    """One row per trial trained under two caps: the smaller cap's columns suffixed
    ``_cap``, the larger's ``_rule``."""
    table = table[table["arch"] != "lqr"].drop_duplicates("key")
    caps = sorted(table["max_iter"].dropna().unique())
    if len(caps) < 2:
        raise SystemExit(f"the sources hold one iteration cap only ({caps}): nothing to pair")
    low, high = table[table["max_iter"] == caps[0]], table[table["max_iter"] > caps[0]]
    return low.merge(high, on=PAIR, suffixes=("_cap", "_rule"))


def _verdict(row: pd.Series, column: str) -> str:
    before, after = (row[f"{column}_{arm}"] == 1.0 for arm in ("cap", "rule"))
    mark = "" if before == after else " !"
    return f"{'yes' if before else 'no':>3s}->{'yes' if after else 'no':3s}{mark:2s}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("sources", nargs="+", help="tracking URIs or record folders [@sizes]")
    args = parser.parse_args()
    os.environ.setdefault("MLFLOW_DISABLE_TELEMETRY", "true")
    table = pd.concat([source_table(s) for s in args.sources], ignore_index=True)
    paired = pairs(table)
    if paired.empty:
        raise SystemExit("no trial was trained under both caps")
    print(
        f"{'arch':13s} {'traj':>4s} {'seed':>4s} {'iterations':>13s} {'rel. error':>17s} "
        f"{'locally':>9s} {'Monte Carlo':>11s} {'worst final norm':>19s} "
        f"{'extra cost %':>15s} {'seconds':>11s}"
    )
    for _, r in paired.sort_values(PAIR).iterrows():
        star = "*" if r["train_converged_rule"] == 1.0 else " "
        print(
            f"{r['arch']:13s} {r['ntraj']:4d} {r['seed']:4d} "
            f"{r['train_iterations_cap']:5.0f}->{r['train_iterations_rule']:6.0f}{star} "
            f"{r[ERROR + '_cap']:.4f}->{r[ERROR + '_rule']:.4f} "
            f"{_verdict(r, 'locally_stable')} {_verdict(r, 'mc_stable'):>11s} "
            f"{r['worst_final_norm_cap']:8.1e}->{r['worst_final_norm_rule']:8.1e} "
            f"{r['mean_percent_extra_cost_cap']:6.3f}->{r['mean_percent_extra_cost_rule']:6.3f} "
            f"{r['train_seconds_cap']:4.0f}->{r['train_seconds_rule']:5.0f}"
        )
    changed = {
        column: int((paired[f"{column}_cap"] != paired[f"{column}_rule"]).sum())
        for column in ("locally_stable", "mc_stable")
    }
    ratio = paired[ERROR + "_rule"] / paired[ERROR + "_cap"]
    seconds = paired["train_seconds_rule"].sum() / paired["train_seconds_cap"].sum()
    print(
        f"\n{len(paired)} models; stopped by the loss rule under the higher cap: "
        f"{int((paired['train_converged_rule'] == 1.0).sum())}; verdicts changed: locally "
        f"{changed['locally_stable']}, Monte Carlo {changed['mc_stable']}; relative error, "
        f"higher cap over the cap: median ×{np.median(ratio):.3f} "
        f"[{ratio.min():.3f}, {ratio.max():.3f}]; training seconds ×{seconds:.2f}"
    )


if __name__ == "__main__":
    main()
