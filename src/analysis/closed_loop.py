"""Fig. 1's data: one closed-loop simulation of a tracked model, replayed from its run.

The run's ``result.json`` holds its problem, simulation settings and Monte Carlo initial
conditions with their final norms; its ``model/`` artifact is the trained controller. The
example is the model with the largest worst-case final norm (the least stable), started from
its worst initial condition, so it shows the failure Fig. 1 illustrates when there is one.
"""

from __future__ import annotations

import json
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from src.analysis.aggregate import REFERENCE_ARCH
from src.evaluation import ClosedLoop
from src.evaluation.simulate import SimulatedTrajectory, SimulationSettings, simulate
from src.models.io import load_controller
from src.problems import make_problem
from src.problems.base import OptimalControlProblem
from src.tracking import Tracker


@dataclass
class ClosedLoopExample:
    """A recorded closed-loop trajectory of run ``name`` from Monte Carlo IC ``index``."""

    name: str
    run_id: str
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


def replay(tracker: Tracker, run_id: str) -> ClosedLoopExample:
    """Simulate run ``run_id``'s model from its worst Monte Carlo IC, recording it."""
    run = tracker.client.get_run(run_id)
    with tempfile.TemporaryDirectory() as tmp:
        try:
            result = json.loads(
                Path(tracker.client.download_artifacts(run_id, "result.json", tmp)).read_text()
            )
            model_files = list(
                Path(tracker.client.download_artifacts(run_id, "model", tmp)).glob("*.pt")
            )
        except Exception as exc:  # the store's errors vary by backend; all mean "not there"
            raise ValueError(f"run {run_id} has no readable artifacts: {exc}") from exc
        if len(model_files) != 1:
            raise ValueError(f"run {run_id} has {len(model_files)} model files, not one")
        problem_params = dict(result["params"]["problem"])
        problem = make_problem(problem_params.pop("name"), **problem_params)
        controller = load_controller(model_files[0], problem)
    mc = result["monte_carlo"]
    if "x0" not in mc:
        raise ValueError(f"run {run_id} predates the initial conditions in its result.json")
    index = int(np.argmax(mc["final_norm"]))
    settings = SimulationSettings(**result["params"]["evaluation"]["simulation"])
    x0 = np.asarray(mc["x0"], dtype=np.float64)[index : index + 1]
    sim = simulate(ClosedLoop.feedback(problem, controller), x0, settings, record=True)
    return ClosedLoopExample(
        run.info.run_name, run_id, index, problem, sim.trajectories[0], str(sim.status[0])
    )
