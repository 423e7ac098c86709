import json
import os
from pathlib import Path

import numpy as np
import pytest

os.environ.setdefault("MLFLOW_DISABLE_TELEMETRY", "true")


def reference_costs() -> dict:
    """``shared/reference/optimal_costs.json`` beside the checkout; ``$QRLAB_SHARED`` overrides."""
    shared = Path(os.environ.get("QRLAB_SHARED", Path(__file__).resolve().parents[2] / "shared"))
    path = shared / "reference" / "optimal_costs.json"
    if not path.exists():
        raise FileNotFoundError(f"reference costs not found at {path}; set QRLAB_SHARED")
    return json.loads(path.read_text())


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
    from src.data.cache import DatasetCache
    from src.data.solver import SolverSettings
    from src.problems import make_problem

    root = tmp_path_factory.mktemp(f"data-{problem_name}")
    problem = make_problem(problem_name, **params)
    get = {}
    for split, count in (("train", n_train), ("test", n_test)):
        cache = DatasetCache(root, problem, split, 0, SolverSettings())
        get[split], _ = cache.get(count, n_jobs=1, progress=False)
    return problem, get["train"], get["test"]


@pytest.fixture(scope="session")
def van_der_pol_data(tmp_path_factory):
    """Van der Pol: (problem, 8 training trajectories, 4 test trajectories)."""
    return _datasets(tmp_path_factory, "van_der_pol", 8, 4)


@pytest.fixture(scope="session")
def burgers_data(tmp_path_factory):
    """Burgers 64: (problem, 4 training trajectories, 4 test trajectories)."""
    return _datasets(tmp_path_factory, "burgers", 4, 4)
