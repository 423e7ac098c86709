"""The generalised logistic saturation ``σ`` (`eq: saturation function`, `eq: c1 c2`)."""

from __future__ import annotations

import numpy as np


def saturation_constants(
    u_min: np.ndarray, u_max: np.ndarray, u_f: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """``(c1, c2)`` of `eq: c1 c2`, chosen so that ``σ(u_f) = u_f`` and ``σ'(u_f) = 1``."""
    u_min, u_max, u_f = (np.asarray(a, dtype=np.float64) for a in (u_min, u_max, u_f))
    if np.any(u_f <= u_min) or np.any(u_f >= u_max):
        raise ValueError("u_f must lie strictly inside the control bounds")
    c1 = (u_max - u_f) / (u_f - u_min)
    c2 = (u_max - u_min) / ((u_max - u_f) * (u_f - u_min))
    return c1, c2


def saturate(u: np.ndarray, u_min: np.ndarray, u_max: np.ndarray, u_f: np.ndarray) -> np.ndarray:
    """``σ(u) = u_min + (u_max - u_min) / (1 + c1 exp(-c2 (u - u_f)))``.

    `eq: saturation function`, with ``c1, c2`` of `eq: c1 c2`.
    """
    c1, c2 = saturation_constants(u_min, u_max, u_f)
    return u_min + (u_max - u_min) / (1.0 + c1 * np.exp(-c2 * (np.asarray(u) - u_f)))
