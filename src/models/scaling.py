"""Affine scaling of inputs and targets to ``[-1, 1]`` from the training data (protocol §3).

Per component ``z̃ = (z - center) / half_range`` with the training set's min/max; the value
is scaled as ``Ṽ = 2V/V_max - 1``. A component with no spread keeps ``half_range = 1``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def _center_half_range(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    lo, hi = a.min(axis=0), a.max(axis=0)
    half = 0.5 * (hi - lo)
    return 0.5 * (hi + lo), np.where(half > 0.0, half, 1.0)


@dataclass(frozen=True)
class Scaling:
    """Centers and half ranges of ``x``, ``λ``, ``u`` and the largest ``V`` of a data set."""

    x_center: np.ndarray
    x_half_range: np.ndarray
    lam_center: np.ndarray
    lam_half_range: np.ndarray
    u_center: np.ndarray
    u_half_range: np.ndarray
    V_max: float

    @classmethod
    def from_data(cls, x: np.ndarray, lam: np.ndarray, u: np.ndarray, V: np.ndarray) -> Scaling:
        """Fit to training samples (shapes ``(N, n)``, ``(N, n)``, ``(N, m)``, ``(N,)``)."""
        if x.shape[0] == 0:
            raise ValueError("cannot fit the scaling to an empty data set")
        V_max = float(np.max(V))
        x_c, x_h = _center_half_range(x)
        lam_c, lam_h = _center_half_range(lam)
        u_c, u_h = _center_half_range(u)
        return cls(x_c, x_h, lam_c, lam_h, u_c, u_h, V_max if V_max > 0.0 else 1.0)

    @classmethod
    def identity(cls, n_states: int, n_controls: int) -> Scaling:
        """No scaling (models built before any data is seen, e.g. to be loaded into)."""
        zeros, ones = np.zeros(n_states), np.ones(n_states)
        return cls(zeros, ones, zeros, ones, np.zeros(n_controls), np.ones(n_controls), 2.0)

    def to_dict(self) -> dict[str, list[float] | float]:
        return {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in vars(self).items()}
