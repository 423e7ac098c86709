"""Fig. 1's data: one closed-loop simulation of a trained model, replayed.

The example is the model with the largest worst-case final norm (the least stable), started
from its worst Monte Carlo initial condition, so it shows the failure Fig. 1 illustrates when
there is one. What the replay needs (:class:`ExampleSource`) comes from the trial's record
(:mod:`src.tracking.records`) or its run's ``result.json``; the model from the run's
``model/`` artifact or from a copy kept beside the figures (``<name>-<key>.safetensors``), which is
how the figure is redrawn from committed results alone.
"""

from __future__ import annotations

import json
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from src.analysis.aggregate import REFERENCE_ARCH
from src.evaluation.figures import replay_trajectory
from src.evaluation.monte_carlo import worst_index
from src.evaluation.simulate import SimulatedTrajectory, SimulationSettings
from src.models.io import MODEL_SUFFIX, load_controller
from src.problems import problem_from_config
from src.problems.base import OptimalControlProblem
from src.tracking import Tracker
from src.tracking.records import find_record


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
    """A recorded closed-loop trajectory of trial ``name`` from Monte Carlo IC ``index``."""

    name: str
    index: int
    problem: OptimalControlProblem
    trajectory: SimulatedTrajectory
    status: str


def least_stable_run(table: pd.DataFrame) -> pd.Series:
    """The trained model with the largest worst-case final norm."""
    models = table[(table["arch"] != REFERENCE_ARCH) & table["worst_final_norm"].notna()]
    if models.empty:
        raise ValueError("no trained model with a Monte Carlo result")
    return models.loc[models["worst_final_norm"].idxmax()]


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
    (or its run's ``result.json``), the model from its run (downloaded into ``work_dir``)
    or kept under ``kept_dir``. A trial with neither is a ``ValueError``."""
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
    if kept.exists():
        model = kept
    elif in_store:
        models = list(Path(_download(tracker, run_id, "model", work_dir)).glob(f"*{MODEL_SUFFIX}"))
        if len(models) != 1:
            raise ValueError(f"run {run_id} has {len(models)} model files, not one")
        model = models[0]
    else:
        raise ValueError(f"{name}: no model file (not in the store, none kept in {kept_dir})")
    return ExampleSource(name, key, params, int(index), x0, model)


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


def replay(source: ExampleSource) -> ClosedLoopExample:
    """Simulate ``source``'s model from its worst Monte Carlo IC, recording the trajectory."""
    problem = problem_from_config(source.params["problem"])
    controller = load_controller(source.model, problem)
    evaluation = source.params.get("eval") or source.params["evaluation"]  # older records
    settings = SimulationSettings(**evaluation["simulation"])
    sim = replay_trajectory(problem, controller, source.x0, settings)
    return ClosedLoopExample(
        source.name, source.index, problem, sim.trajectories[0], str(sim.status[0])
    )
