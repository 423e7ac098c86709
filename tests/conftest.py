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
