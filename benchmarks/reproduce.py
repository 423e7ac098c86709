"""Two runs of the same trials, side by side: what a rerun on another machine reproduces.

For every trial key found in both record folders (the same settings, so the same key), prints
the relative test error, the stability verdicts, the mean extra cost, the iterations and the
training seconds of each run, and then the verdicts that differ and the largest relative
change of the error and the extra cost::

    python benchmarks/reproduce.py experiments/burgers/reproduced/trials experiments/burgers/trials

Where both records name their model file (the release's), ``bits`` says whether the two
model files are the same bytes (their sha256), and ``data`` whether the training sets were
(their arrays' sha256). With the instruction sets pinned (src/runtime.py) a retraining on
any x86 machine should give the same bits; unpinned, another processor's kernels round
float32 sums differently and L-BFGS carries that to another model (docs/reproducibility.md).
"""

from __future__ import annotations

# first: pins the numeric libraries' instruction sets before they load (src/runtime.py)
import src  # noqa: F401

# isort: split

import argparse

import numpy as np

from src.tracking.records import read_records

VERDICTS = ("locally_stable", "mc_stable")


def _same(new: dict, old: dict, entry: str, field: str) -> str:
    """``same`` / ``diff`` of a record entry's field in both records, ``-`` where one lacks it."""
    a, b = (r.get(entry, {}).get(field) for r in (new, old))
    return "-" if a is None or b is None else ("same" if a == b else "diff")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("rerun", help="records folder of the rerun")
    parser.add_argument("original", help="records folder holding the same keys")
    args = parser.parse_args()
    original = {r["key"]: r for r in read_records(args.original)}
    pairs = [(r, original[r["key"]]) for r in read_records(args.rerun) if r["key"] in original]
    if not pairs:
        raise SystemExit("no trial key is in both folders")
    print(
        f"{'trial':30s} {'error':>15s} {'loc.':>5s} {'MC':>5s} {'extra cost %':>15s} "
        f"{'iterations':>11s} {'seconds':>9s}  bits  data"
    )
    changes, differing, bits = {"error": [], "extra cost": []}, [], []
    for new, old in sorted(pairs, key=lambda p: p[0]["name"]):
        a, b = new["metrics"], old["metrics"]
        print(
            f"{new['name']:30s} {a['u_relative_mean_l2']:7.4f} {b['u_relative_mean_l2']:7.4f} "
            f"{a['locally_stable']:.0f}/{b['locally_stable']:.0f}   "
            f"{a['mc_stable']:.0f}/{b['mc_stable']:.0f}  "
            f"{a['mean_percent_extra_cost']:7.3f} {b['mean_percent_extra_cost']:7.3f} "
            f"{a['train_iterations']:5.0f}/{b['train_iterations']:<5.0f} "
            f"{a['train_seconds']:4.0f}/{b['train_seconds']:<4.0f}  "
            f"{_same(new, old, 'model', 'sha256'):4s}  {_same(new, old, 'data', 'training')}"
        )
        bits.append(_same(new, old, "model", "sha256"))
        differing += [f"{new['name']} {v}" for v in VERDICTS if a[v] != b[v]]
        for label, metric in (
            ("error", "u_relative_mean_l2"),
            ("extra cost", "mean_percent_extra_cost"),
        ):
            if np.isfinite(a[metric]) and np.isfinite(b[metric]):
                changes[label].append(abs(a[metric] - b[metric]) / abs(b[metric]))
    print(
        f"\n{len(pairs)} trials in both (rerun / original); verdicts that differ: "
        f"{', '.join(differing) or 'none'}"
    )
    for label, values in changes.items():
        print(
            f"relative change of the {label}: median {np.median(values):.1%}, "
            f"largest {np.max(values):.1%} ({len(values)} trials)"
        )
    if any(b != "-" for b in bits):
        print(f"model files the same bytes: {bits.count('same')} of {len(bits)}")
    machines = {str(r.get("environment")) for r, _ in pairs}
    print(f"rerun's machine: {', '.join(sorted(machines))}")


if __name__ == "__main__":
    main()
