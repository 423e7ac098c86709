# first: pins the numeric libraries' instruction sets before numpy loads (src/runtime.py), so
# that the tests compute with the kernels of a trial's process, workers included
import src  # noqa: F401

# isort: split

import json
import os
from pathlib import Path

import numpy as np
import pytest

os.environ.setdefault("MLFLOW_DISABLE_TELEMETRY", "true")


#: A small Van der Pol trial as ``python -m src.run`` overrides: 3 training trajectories, 6 test,
#: 6 Monte Carlo ICs, 40 iterations.
SMALL = [
    "problem=van_der_pol",
    "ntraj=3",
    "eval.test_ntraj=6",
    "eval.mc_count=6",
    "train.max_iter=40",
    "progress=false",
]

#: Independently solved optimal costs, with their provenance (``tests/data/optimal_costs.json``).
REFERENCE_COSTS = Path(__file__).resolve().parent / "data" / "optimal_costs.json"


def reference_costs() -> dict:
    """The reference optimal costs per problem (see the file's ``provenance``)."""
    return json.loads(REFERENCE_COSTS.read_text())


def small_trial_spec(
    arch: str = "u_qrnet",
    *,
    problem: dict | None = None,
    seed: int = 1,
    max_iter: int = 40,
    test_ntraj: int = 6,
    mc_count: int = 6,
    **evaluation,
):
    """A Van der Pol trial that runs in seconds: 3 training trajectories, a 2 × 8 network
    (none for LQR), ``max_iter`` L-BFGS iterations, small test and Monte Carlo sets."""
    from src.evaluation import EvaluationSpec
    from src.training import TrainSettings
    from src.trial import TrialSpec

    return TrialSpec(
        problem=problem or {"name": "van_der_pol"},
        arch={"name": arch} if arch == "lqr" else {"name": arch, "hidden_layers": 2, "neurons": 8},
        ntraj=3,
        seed=seed,
        train=TrainSettings(max_iter=max_iter),
        evaluation=EvaluationSpec(test_ntraj=test_ntraj, mc_count=mc_count, **evaluation),
    )


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(1234)


def finite_difference_jacobian(fun, x: np.ndarray, eps: float = 1e-6) -> np.ndarray:
    """Central differences of ``fun: (N, k) -> (N, r)`` at every row of ``x``: ``(N, r, k)``."""
    cols = []
    for j in range(x.shape[1]):
        step = np.zeros_like(x)
        step[:, j] = eps
        cols.append((fun(x + step) - fun(x - step)) / (2 * eps))
    return np.stack(cols, axis=-1)


def _datasets(tmp_path_factory, problem_name: str, n_train: int, n_test: int, **params):
    from src.config import solver_settings
    from src.data.cache import fetch
    from src.data.dataset import DatasetSpec
    from src.problems import make_problem

    root = tmp_path_factory.mktemp(f"data-{problem_name}")
    problem = make_problem(problem_name, **params)
    get = {}
    for split, count in (("train", n_train), ("test", n_test)):
        spec = DatasetSpec(problem, split, 0, solver_settings(problem_name))
        get[split], _ = fetch(root, spec, count, progress=False)
    return problem, get["train"], get["test"]


@pytest.fixture(scope="session")
def van_der_pol_data(tmp_path_factory):
    """Van der Pol: (problem, 8 training trajectories, 4 test trajectories)."""
    return _datasets(tmp_path_factory, "van_der_pol", 8, 4)


@pytest.fixture(scope="session")
def burgers_data(tmp_path_factory):
    """Burgers 64: (problem, 4 training trajectories, 4 test trajectories)."""
    return _datasets(tmp_path_factory, "burgers", 4, 4)
