"""Fig. 1's data: one closed-loop simulation of a trained model, replayed beside the optimal
open-loop trajectory from the same initial condition.

The example is the paper's: a standard network with no LQR term (V-NN or u-NN) that fails the
Monte Carlo test, the most accurate such one (it tracks the optimal trajectory for a while
before it goes unstable), started from its worst Monte Carlo initial condition. Where no plain
network fails, it is the model with the largest worst-case final norm (the least stable).
What the replay needs (:class:`ExampleSource`) comes from the trial's record
(:mod:`src.tracking.records`) or its run's ``result.json``; the model from the run's
``model/`` artifact or from a copy kept beside the figures (``<name>-<key>.safetensors``), which is
how the figure is redrawn from committed results alone.
"""

from __future__ import annotations

import json
import logging
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from src.analysis.aggregate import REFERENCE_ARCH
from src.analysis.claims import PLAIN_NETWORKS
from src.analysis.figures import ERROR_AXIS
from src.control import solve_lqr
from src.data.solver import make_solver, solver_settings_from_dict
from src.data.trajectory import BVPFailure, Trajectory
from src.evaluation.monte_carlo import worst_index
from src.evaluation.pictures import replay_trajectory
from src.files import file_sha256
from src.models.io import MODEL_SUFFIX, load_controller
from src.problems import problem_from_config
from src.problems.base import OptimalControlProblem
from src.simulation.simulate import SimulationSettings
from src.simulation.solution import SimulatedTrajectory
from src.tracking import Tracker
from src.tracking.records import find_record

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ExampleSource:
    """Trial ``name`` (key ``key``): its params, its worst Monte Carlo IC and model file."""

    name: str
    key: str
    params: dict[str, Any]
    index: int
    x0: np.ndarray
    model: Path


@dataclass
class ClosedLoopExample:
    """A recorded closed-loop trajectory of trial ``name`` from Monte Carlo IC ``index``, and
    the optimal open-loop trajectory from the same IC (``None`` where its BVP failed)."""

    name: str
    index: int
    problem: OptimalControlProblem
    trajectory: SimulatedTrajectory
    status: str
    optimal: Trajectory | None = None


def least_stable_run(table: pd.DataFrame) -> pd.Series:
    """The trained model with the largest worst-case final norm."""
    models = table[(table["arch"] != REFERENCE_ARCH) & table["worst_final_norm"].notna()]
    if models.empty:
        raise ValueError("no trained model with a Monte Carlo result")
    return models.loc[models["worst_final_norm"].idxmax()]


def example_run(table: pd.DataFrame) -> pd.Series:
    """Fig. 1's trial: the most accurate (smallest relative test error of the control) plain
    network (:data:`PLAIN_NETWORKS`) that fails the Monte Carlo test, else
    :func:`least_stable_run`."""
    if "mc_stable" not in table or ERROR_AXIS not in table:
        return least_stable_run(table)
    plain = table["arch"].isin(PLAIN_NETWORKS) & (table["mc_stable"] == 0.0)
    failed = table[plain & table[ERROR_AXIS].notna()]
    if failed.empty:
        return least_stable_run(table)
    return failed.loc[failed[ERROR_AXIS].idxmin()]


def kept_model(kept_dir: str | Path, name: str, key: str) -> Path:
    """Where a replayed trial's model is kept beside the figures."""
    return Path(kept_dir) / f"{name}-{key}{MODEL_SUFFIX}"


def example_source(
    row: pd.Series,
    tracker: Tracker | None,
    records_dir: str | Path | None,
    kept_dir: str | Path,
    work_dir: str | Path,
) -> ExampleSource:
    """What replaying the trial of results-table ``row`` needs: the worst IC from its record
    (or its run's ``result.json``), the model kept under ``kept_dir``, shipped beside the
    records (``../models/``) or from its run (downloaded into ``work_dir``). A trial with
    neither is a ``ValueError``."""
    name, key, run_id = row["name"], row["key"], row.get("run_id")
    record = None if records_dir is None else find_record(records_dir, name, key)
    in_store = tracker is not None and isinstance(run_id, str) and run_id
    if record is not None and "worst_x0" in record["monte_carlo"]:
        params, mc = record["params"], record["monte_carlo"]
        index, x0 = mc["worst_index"], np.asarray(mc["worst_x0"], dtype=np.float64)
    elif in_store:
        result = json.loads(Path(_download(tracker, run_id, "result.json", work_dir)).read_text())
        params, mc = result["params"], result["monte_carlo"]
        if "x0" not in mc:
            raise ValueError(f"run {run_id} predates the initial conditions in its result.json")
        index = worst_index(mc["final_norm"])
        x0 = np.asarray(mc["x0"], dtype=np.float64)[index]
    else:
        raise ValueError(f"{name}: neither a record nor a run to replay it from")
    kept = kept_model(kept_dir, name, key)
    shipped = _shipped_model(record, records_dir)
    if kept.exists():
        model = kept
    elif shipped is not None:
        model = shipped
    elif in_store:
        models = list(Path(_download(tracker, run_id, "model", work_dir)).glob(f"*{MODEL_SUFFIX}"))
        if len(models) != 1:
            raise ValueError(f"run {run_id} has {len(models)} model files, not one")
        model = models[0]
    else:
        raise ValueError(f"{name}: no model file (not in the store, none kept in {kept_dir})")
    return ExampleSource(name, key, params, int(index), x0, model)


def _shipped_model(record: dict[str, Any] | None, records_dir: str | Path | None) -> Path | None:
    """The model file a record names in the ``models/`` folder beside its ``trials/`` (a
    release's layout, :mod:`src.trial.shipped`), if it is there and is the file the record
    judged (sha256)."""
    if record is None or records_dir is None or "model" not in record:
        return None
    path = Path(records_dir).parent / "models" / record["model"]["file"]
    if path.is_file() and file_sha256(path) == record["model"]["sha256"]:
        return path
    return None


def _download(tracker: Tracker, run_id: str, artifact: str, work_dir: str | Path) -> str:
    try:
        return tracker.client.download_artifacts(run_id, artifact, str(work_dir))
    except Exception as exc:  # the store's errors vary by backend; all mean "not there"
        raise ValueError(f"run {run_id} has no readable artifacts: {exc}") from exc


def keep_model(source: ExampleSource, kept_dir: str | Path) -> Path:
    """Keep ``source``'s model under ``kept_dir`` as the only one there (the figure's)."""
    kept_dir = Path(kept_dir)
    kept_dir.mkdir(parents=True, exist_ok=True)
    target = kept_model(kept_dir, source.name, source.key)
    if source.model.resolve() != target.resolve():
        shutil.copyfile(source.model, target)
    for other in kept_dir.glob(f"*{MODEL_SUFFIX}"):
        if other != target:
            other.unlink()
    return target


def replay(source: ExampleSource, optimal: bool = True) -> ClosedLoopExample:
    """Simulate ``source``'s model from its worst Monte Carlo IC, recording the trajectory;
    with ``optimal``, solve the open-loop OCP from that IC too (the trial's BVP solver)."""
    problem = problem_from_config(source.params["problem"])
    controller = load_controller(source.model, problem)
    evaluation = source.params.get("eval") or source.params["evaluation"]  # older records
    settings = SimulationSettings(**evaluation["simulation"])
    sim = replay_trajectory(problem, controller, source.x0, settings)
    solved = None
    if optimal and "solver" in source.params:
        solver = make_solver(
            problem, solve_lqr(problem), solver_settings_from_dict(source.params["solver"])
        )
        try:
            solved = solver.solve(source.x0)
        except BVPFailure as exc:
            log.warning("Fig. 1 without the optimal trajectory: %s", exc)
    return ClosedLoopExample(
        source.name, source.index, problem, sim.trajectories[0], str(sim.status[0]), solved
    )
