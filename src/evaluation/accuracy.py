"""Test accuracy (`sec: test accuracy`, protocol §4.1): mean and max ℓ² errors on a test set.

For the control, ``mean ℓ²`` (`eq: ML2`), ``max ℓ²`` (`eq: max L2`, the paper's ``δ_N``) and
the relative mean ℓ² (the mean error over ``max ‖u*‖₂`` on the test set), the x-axis of the
paper's scatter figures. The same three for ``λ`` and for ``V`` (absolute errors) where the
model predicts them; ``None`` where it does not.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass

import numpy as np

from src.evaluation.base import Bench, ClosedLoopTest, Outcome
from src.models.base import Controller


@dataclass
class ErrorStats:
    """``mean`` and ``max`` of the per-point ℓ² errors, and ``relative`` = mean / max ‖target‖."""

    mean: float
    max: float
    relative: float

    @classmethod
    def of(cls, prediction: np.ndarray, target: np.ndarray) -> ErrorStats:
        prediction = prediction.reshape(prediction.shape[0], -1)
        target = target.reshape(target.shape[0], -1)
        errors = np.linalg.norm(prediction - target, axis=1)
        scale = float(np.max(np.linalg.norm(target, axis=1)))
        mean = float(np.mean(errors))
        return cls(mean, float(np.max(errors)), mean / scale if scale > 0 else np.inf)


@dataclass
class Accuracy(Outcome):
    """Test errors of a controller: control always, costate and value where modelled."""

    n_points: int
    u: ErrorStats
    lam: ErrorStats | None
    V: ErrorStats | None

    def metrics(self) -> dict[str, float]:
        """Flat ``{"u_mean_l2": ..., "lam_max_l2": ..., ...}`` for logging."""
        out: dict[str, float] = {"n_test_points": float(self.n_points)}
        for name in ("u", "lam", "V"):
            stats = getattr(self, name)
            if stats is not None:
                for key, value in asdict(stats).items():
                    out[f"{name}_{key}_l2" if key != "relative" else f"{name}_relative_mean_l2"] = (
                        value
                    )
        return out


def accuracy(controller: Controller, test_set, chunk: int = 16384) -> Accuracy:
    """Errors of ``controller`` on ``test_set`` (anything with ``x, u, lam, V`` arrays).

    Evaluated in chunks of ``chunk`` points, so the 66,060-point test set of the paper does
    not hold a whole autograd graph at once.
    """
    x = np.asarray(test_set.x)
    if x.shape[0] == 0:
        raise ValueError("the test set is empty")
    parts = [controller.predict_arrays(x[i : i + chunk]) for i in range(0, x.shape[0], chunk)]

    def stats(k: int, target: np.ndarray) -> ErrorStats | None:
        if parts[0][k] is None:
            return None
        return ErrorStats.of(np.concatenate([p[k] for p in parts]), np.asarray(target))

    return Accuracy(
        n_points=int(x.shape[0]),
        u=stats(0, test_set.u),
        lam=stats(1, test_set.lam),
        V=stats(2, test_set.V),
    )


@dataclass(frozen=True)
class AccuracyTest(ClosedLoopTest):
    """Protocol §4.1: :func:`accuracy` on the test set."""

    name = "accuracy"
    protocol = True

    def run(self, bench: Bench, earlier: Mapping[str, Outcome]) -> Accuracy:
        return accuracy(bench.controller, bench.sets.test)
