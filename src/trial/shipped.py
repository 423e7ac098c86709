"""The released controllers: every protocol trial's model file, shipped beside its record.

``experiments/<problem>/trials/<name>-<key>.json`` is a trial's record and
``experiments/<problem>/models/<name>-<model key>.safetensors`` the model it judged (the
record names the file and its sha256). One call gives a trained controller back::

    from src.trial import load_shipped
    shipped = load_shipped("burgers", "u_qrnet", ntraj=32, seed=0)
    shipped.controller.control(x)   # u(x): numpy, x of shape (batch, 64)

:func:`reevaluate` puts it through the record's closed-loop tests again, without training or
solving: the linearisation and the Monte Carlo test from the Monte Carlo set shipped beside
the models (``models/monte_carlo.npz``: its initial conditions and optimal costs), the test
error where the test set is in a data cache (``python -m src.data experiment=paper_<problem>``
solves it); ``python -m src.trial.reevaluate`` does both from the command line.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from src.data.cache import DatasetCache
from src.data.dataset import DatasetSpec, MonteCarloSet, digest_arrays, load_npz, save_npz
from src.evaluation.accuracy import accuracy
from src.evaluation.monte_carlo import monte_carlo_optimality, monte_carlo_stability
from src.evaluation.stability import linear_stability
from src.files import atomic_write, file_sha256
from src.models.base import Controller
from src.models.io import CorruptModelFile, load_controller
from src.problems import problem_from_config
from src.problems.base import OptimalControlProblem
from src.provenance import REPOSITORY
from src.runtime import limited_threads
from src.simulation import ClosedLoop, simulate
from src.tracking.records import read_record
from src.trial.spec import TrialSpec, spec_from_params

#: Where the release's problems keep their records (``trials/``) and models (``models/``).
EXPERIMENTS = REPOSITORY / "experiments"
#: The Monte Carlo set of a problem's protocol, shipped in its ``models/`` folder.
MONTE_CARLO_FILE = "monte_carlo.npz"


@dataclass(frozen=True)
class Shipped:
    """A shipped trial: its controller (float64), its verified record, the problem it
    controls, the trial's spec (whose key is the record's) and the model file."""

    controller: Controller
    record: dict[str, Any]
    problem: OptimalControlProblem
    spec: TrialSpec
    path: Path


def spec_of_record(record: dict[str, Any]) -> TrialSpec:
    """The trial a record describes, checked: its key must be the record's."""
    spec = spec_from_params(record["params"])
    if spec.key() != record["key"]:
        raise ValueError(f"record {record['name']}: its params give key {spec.key()}")
    return spec


def shipped_record(
    problem: str, arch: str, ntraj: int, seed: int, root: str | Path = EXPERIMENTS
) -> dict[str, Any]:
    """The verified record of ``<arch>-<problem>-n<ntraj>-s<seed>`` in the release."""
    name = f"{arch}-{problem}-n{ntraj}-s{seed}"
    folder = Path(root) / problem / "trials"
    found = sorted(folder.glob(f"{name}-*.json"))
    if len(found) != 1:
        what = "no record" if not found else f"{len(found)} records"
        raise LookupError(f"{what} of trial {name} in {folder}")
    return read_record(found[0])


def load_shipped(
    problem: str, arch: str, ntraj: int, seed: int, root: str | Path = EXPERIMENTS
) -> Shipped:
    """The release's trained controller of a trial, from the model file its record names,
    verified by the record's sha256 of the file (and the file's own checksum)."""
    record = shipped_record(problem, arch, ntraj, seed, root)
    if "model" not in record:
        raise LookupError(f"record {record['name']} predates shipped models (no model entry)")
    path = Path(root) / problem / "models" / record["model"]["file"]
    if not path.exists():
        raise FileNotFoundError(f"{path}: the model file of record {record['name']} is missing")
    if file_sha256(path) != record["model"]["sha256"]:
        raise CorruptModelFile(f"{path}: not the model file its record judged (sha256)")
    spec = spec_of_record(record)
    plant = problem_from_config(spec.problem)
    controller = load_controller(path, plant, arch=arch)
    return Shipped(controller, record, plant, spec, path)


def save_monte_carlo(folder: str | Path, monte_carlo: MonteCarloSet) -> Path:
    """Ship a protocol's Monte Carlo set (initial conditions and optimal costs) in
    ``folder``, with a sidecar holding its sha256."""
    path = Path(folder) / MONTE_CARLO_FILE
    arrays = {"x0": np.asarray(monte_carlo.x0), "V0": np.asarray(monte_carlo.V0)}
    meta = {"radius": monte_carlo.radius, "seed": monte_carlo.seed}
    text = json.dumps({**meta, "sha256": digest_arrays(arrays, meta)}).encode()
    atomic_write(path.with_suffix(".json"), lambda f: f.write(text))
    save_npz(path, arrays)
    return path


def shipped_monte_carlo(folder: str | Path) -> MonteCarloSet:
    """The Monte Carlo set shipped in ``folder``, verified against its sidecar."""
    path = Path(folder) / MONTE_CARLO_FILE
    if not path.exists():
        raise FileNotFoundError(
            f"{path}: this release ships no Monte Carlo set yet (python -m "
            "src.trial.reevaluate --ship-monte-carlo <problem> ships it from the data cache)"
        )
    arrays = load_npz(path, ("x0", "V0"))
    sidecar = json.loads(path.with_suffix(".json").read_text())
    meta = {"radius": sidecar.get("radius"), "seed": sidecar.get("seed")}
    if sidecar.get("sha256") != digest_arrays(arrays, meta):
        raise CorruptModelFile(f"{path}: content does not match its sidecar")
    return MonteCarloSet(arrays["x0"], arrays["V0"], float(meta["radius"]), int(meta["seed"]))


def reevaluate(
    shipped: Shipped, root: str | Path = EXPERIMENTS, cache_dir: str | Path | None = None
) -> dict[str, tuple[float, float]]:
    """The record's figures of merit recomputed from the shipped model, as ``{metric:
    (recorded, recomputed)}``: the most positive closed-loop eigenvalue and the Monte Carlo
    test (worst final norm, failures, mean extra cost) on the shipped Monte Carlo set, and the
    relative test error where ``cache_dir`` holds the test set (left out otherwise)."""
    spec, record = shipped.spec, shipped.record
    ev = spec.evaluation
    mc = shipped_monte_carlo(Path(root) / spec.problem["name"] / "models")
    if (mc.x0.shape[0], mc.radius, mc.seed) != (ev.mc_count, ev.mc_radius, ev.mc_seed):
        raise ValueError("the shipped Monte Carlo set is not the record's (count, radius, seed)")
    worst = record["monte_carlo"].get("worst_index")
    if worst is not None and not np.array_equal(mc.x0[worst], record["monte_carlo"]["worst_x0"]):
        raise ValueError("the shipped Monte Carlo set is not the one the record was tested on")
    with limited_threads(1):  # a trial's threads: the record's bits
        lin = linear_stability(shipped.problem, shipped.controller)
        loop = ClosedLoop.feedback(shipped.problem, shipped.controller)
        sim = simulate(loop, mc.x0, ev.simulation)
    stability = monte_carlo_stability(sim)
    optimality = monte_carlo_optimality(sim, mc.V0, stability.stable)
    again = {
        "max_real_eigenvalue": lin.max_real,
        "worst_final_norm": stability.worst_final_norm,
        "n_failed": float(stability.n_failed),
        "mean_percent_extra_cost": optimality.mean,
    }
    if cache_dir is not None:
        test_spec = DatasetSpec(shipped.problem, "test", ev.test_seed, spec.solver)
        test = DatasetCache(cache_dir, test_spec).cached(ev.test_ntraj)
        if test is not None:
            if digest_arrays(test.arrays()) != record.get("data", {}).get("test"):
                raise ValueError(f"{cache_dir}: its test set is not the one the record names")
            with limited_threads(1):
                again.update(accuracy(shipped.controller, test).metrics())
    metrics = record["metrics"]
    return {k: (float(metrics[k]), float(v)) for k, v in again.items() if k in metrics}


def ship_monte_carlo(problem: str, cache_dir: str | Path, root: str | Path = EXPERIMENTS) -> Path:
    """Write ``<root>/<problem>/models/monte_carlo.npz`` from the data cache: the Monte Carlo
    set the problem's records were tested on (read from the first record's settings; solved
    where the cache lacks it). Refused (nothing written) unless the set's digest is the one
    every record names, so a set solved on another machine ships only if it is the same bits."""
    records = sorted((Path(root) / problem / "trials").glob("*.json"))
    if not records:
        raise LookupError(f"no records of {problem} in {root}")
    spec = spec_of_record(read_record(records[0]))
    plant = problem_from_config(spec.problem)
    ev = spec.evaluation
    mc_spec = DatasetSpec.monte_carlo(plant, ev.mc_seed, spec.solver, ev.mc_radius)
    dataset, path = DatasetCache(cache_dir, mc_spec).get(ev.mc_count, progress=False)
    named = {read_record(r).get("data", {}).get("monte_carlo") for r in records}
    digest = digest_arrays(dataset.arrays())
    if named != {digest}:
        raise ValueError(
            f"{path}: its digest {digest[:12]} is not the one the records of {problem} name "
            f"({', '.join(sorted(str(d)[:12] for d in named))})"
        )
    return save_monte_carlo(Path(root) / problem / "models", MonteCarloSet.from_dataset(dataset))
