"""Where the protocol's time goes: a trial's phases, timed, extrapolated to the protocol.

Runs a sample of trials (every architecture × ``--sizes``, seed ``--seed``) through
:func:`src.trial.run_trial` exactly as a sweep job does (a temporary SQLite MLflow store and
models folder, one thread), and reads each trial's phases off its metrics: data (the training,
test and Monte Carlo sets from the cache), training, accuracy, equilibrium and eigenvalues,
Monte Carlo simulation, the run's pictures (the worst Monte Carlo trajectory simulated again
included) and the controller's export as an MLflow model; "logging and overhead" is the rest
of the trial's wall time. With ``--store`` it runs nothing and reads the finished runs of a
sweep instead (the median over seeds per architecture and size; ``--dtype`` picks one training
precision of a mixed store; the overhead is the run's wall time in MLflow less its phases).
Then it extrapolates the full protocol (``--protocol-sizes`` × ``--protocol-seeds`` per
architecture, LQR once per size): a phase's seconds at a size not sampled are interpolated
linearly in ``log(size)`` between the sampled sizes (and held constant beyond them). The
figures are core-seconds; the sweep runs one job per core, so the wall time is about their sum
divided by the cores.

    python benchmarks/protocol.py [--sizes 8 32 128] [--archs ...] [--seed 0]
        [--set train.dtype=float32 eval.simulation.rtol=1e-6 ...] [--cache-dir data/cache]
    python benchmarks/protocol.py --store sqlite:///panel.db [--dtype float32]

``--set`` takes the sweep's own overrides (any ``train.*`` or ``eval.*`` setting), so the same
script times the protocol before and after a change of settings; run two at once, one per
core, to compare them side by side.
"""

from __future__ import annotations

# first: pins the numeric libraries' instruction sets before they load (src/runtime.py)
import src  # noqa: F401

# isort: split

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from src.config import compose_config
from src.models import ARCHITECTURES
from src.run import spec_from_config
from src.runtime import reuse_freed_memory
from src.tracking import Tracker, TrackingSettings, run_metrics
from src.trial import TrialRuntime, run_trial

PHASES = {
    "data": "seconds_data",
    "training": "train_seconds",
    "accuracy": "seconds_accuracy",
    "equilibrium + eigenvalues": "seconds_linear_stability",
    "Monte Carlo": "seconds_monte_carlo",
    "pictures": "seconds_pictures",
    "controller export": "seconds_controller_export",
}
OVERHEAD = "logging and overhead"


def trial_phases(overrides: list[str], store: Path, models: Path, cache_dir: str) -> dict:
    """Run one trial from scratch; its phases in seconds and its metrics."""
    spec = spec_from_config(compose_config("config", overrides))
    settings = TrackingSettings(uri=f"sqlite:///{store}", artifact_location=str(models) + "-runs")
    tracker = Tracker(settings)
    start = time.perf_counter()
    outcome = run_trial(spec, tracker, TrialRuntime(cache_dir, models, n_jobs=1, progress=False))
    wall = time.perf_counter() - start
    if outcome.status != "finished":
        raise RuntimeError(f"{spec.name}: {outcome.status} {outcome.error}")
    return {"phases": phases_of(outcome.metrics, wall), "metrics": outcome.metrics, "wall": wall}


def phases_of(metrics: dict[str, float], wall: float) -> dict[str, float]:
    phases = {phase: float(metrics.get(key, 0.0)) for phase, key in PHASES.items()}
    phases[OVERHEAD] = wall - sum(phases.values())
    return phases


def stored_sample(uri: str, dtype: str | None) -> dict[str, dict[int, dict[str, float]]]:
    """Median phases per architecture and size of a store's finished runs."""
    tracker = Tracker(TrackingSettings(uri=uri), create=False)
    rows: dict[tuple[str, int], list[dict[str, float]]] = {}
    for run in tracker.runs(status="FINISHED"):
        params = run.data.params
        if dtype is not None and params.get("train.dtype", dtype) != dtype:
            continue
        wall = (run.info.end_time - run.info.start_time) / 1e3
        key = (params["arch.name"], int(params["ntraj"]))
        rows.setdefault(key, []).append(phases_of(run_metrics(run), wall))
    sample: dict[str, dict[int, dict[str, float]]] = {}
    for (arch, size), phases in sorted(rows.items()):
        sample.setdefault(arch, {})[size] = {
            n: float(np.median([p[n] for p in phases])) for n in phases[0]
        }
    return sample


def interpolate(sizes: list[int], values: list[float], at: int) -> float:
    """``values`` at ``at``, linear in ``log(size)`` between the sampled sizes."""
    return float(np.interp(np.log(at), np.log(sizes), values))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[8, 32, 128])
    parser.add_argument("--archs", nargs="+", default=sorted(ARCHITECTURES))
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--problem", default="burgers")
    parser.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE")
    parser.add_argument("--protocol-sizes", type=int, nargs="+", default=[8, 16, 32, 64, 128])
    parser.add_argument("--protocol-seeds", type=int, default=10)
    parser.add_argument("--cores", type=int, default=2)
    parser.add_argument("--cache-dir", default="data/cache")
    parser.add_argument("--store", help="read a sweep's runs from this tracking URI instead")
    parser.add_argument("--dtype", help="with --store: the runs of this training precision")
    args = parser.parse_args()
    reuse_freed_memory()  # as the entry points do (src/runtime.py)
    os.environ.setdefault("MLFLOW_DISABLE_TELEMETRY", "true")
    names = [*PHASES, OVERHEAD]
    if args.store:
        sample = stored_sample(args.store, args.dtype)
        print(f"runs of {args.store}" + (f", trained in {args.dtype}" if args.dtype else ""))
        print(f"{'arch':18s} {'traj':>5s} " + " ".join(f"{n[:10]:>10s}" for n in names))
        for arch, by_size in sample.items():
            for size, phases in by_size.items():
                cells = " ".join(f"{phases[n]:10.2f}" for n in names)
                print(f"{arch:18s} {size:5d} {cells}")
    else:
        sample = run_sample(args, names)
    extrapolate(sample, names, args)


def run_sample(args: argparse.Namespace, names: list[str]) -> dict:
    """Run the sample trials from scratch; their phases per architecture and size."""
    sizes = sorted(args.sizes)
    cache_dir = str(Path(args.cache_dir).resolve())
    print(
        f"{args.problem}: sample of {len(args.archs)} architectures × sizes {sizes}, seed "
        f"{args.seed}, one thread; settings: {' '.join(args.set) or 'the defaults'}"
    )
    print(f"{'arch':18s} {'traj':>5s} " + " ".join(f"{n[:10]:>10s}" for n in names) + "  iters")
    sample: dict[str, dict[int, dict[str, float]]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        store, models = Path(tmp) / "mlflow.db", Path(tmp) / "models"
        for arch in args.archs:
            for size in sizes if arch != "lqr" else sizes[:1]:
                overrides = [
                    f"problem={args.problem}",
                    f"arch={arch}",
                    f"ntraj={size}",
                    f"seed={args.seed}",
                    "threads=1",
                    "progress=false",
                    *args.set,
                ]
                result = trial_phases(overrides, store, models, cache_dir)
                sample.setdefault(arch, {})[size] = result["phases"]
                print(
                    f"{arch:18s} {size:5d} "
                    + " ".join(f"{result['phases'][n]:10.2f}" for n in names)
                    + f"  {int(result['metrics'].get('train_iterations', 0)):5d}",
                    flush=True,
                )
    return sample


def extrapolate(sample: dict, names: list[str], args: argparse.Namespace) -> None:
    """Print the protocol's core-seconds per phase extrapolated from ``sample``."""
    totals = dict.fromkeys(names, 0.0)
    for arch, by_size in sample.items():
        measured = sorted(by_size)
        trials = 1 if arch == "lqr" else args.protocol_seeds
        for size in args.protocol_sizes:
            for n in names:
                values = [by_size[s][n] for s in measured]
                totals[n] += trials * interpolate(measured, values, size)
    grand = sum(totals.values())
    print(
        f"\nprotocol extrapolated ({len(args.protocol_sizes)} sizes × {args.protocol_seeds} seeds "
        f"per architecture, LQR once per size), core-seconds per phase:"
    )
    for n in names:
        print(f"  {n:28s} {totals[n]:9.0f}  ({100 * totals[n] / grand:4.1f} %)")
    print(
        f"  {'total':28s} {grand:9.0f}  -> {grand / args.cores / 60:.1f} min on "
        f"{args.cores} cores (sweep only; the data sets come before it)"
    )


if __name__ == "__main__":
    main()
