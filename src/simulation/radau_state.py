"""The per-trajectory state of the batched Radau IIA integrator (:mod:`src.simulation.radau`):
every array's first axis is the active trajectories, so that taking trajectories out and
putting them back is one indexing of every field."""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np
import torch


@dataclass
class RadauState:
    """The per-trajectory arrays of :class:`BatchedRadau`, first axis the active trajectories.

    ``index``: positions in the original batch; ``t``, ``y``, ``f``: current points; ``h``: the
    next step to try; ``h_old``, ``err_old``: the last accepted step and its error (Gustafsson's
    predictor); ``J``, ``jac_current``: the Jacobian and whether it is fresh at ``(t, y)``;
    ``lu_*``, ``piv_*``: the factorisations of the Newton matrices, made for ``lu_h``;
    ``rejected``, ``n_steps``, ``n_rejected``: step counters; ``has_step``, ``t_old``,
    ``h_step``, ``y_old``, ``Z``: the last accepted step (dense output, Newton predictor).
    """

    index: np.ndarray
    t: np.ndarray
    y: np.ndarray
    f: np.ndarray
    h: np.ndarray
    h_old: np.ndarray
    err_old: np.ndarray
    J: np.ndarray
    jac_current: np.ndarray
    lu_h: np.ndarray
    lu_real: torch.Tensor
    piv_real: torch.Tensor
    lu_complex: torch.Tensor
    piv_complex: torch.Tensor
    rejected: np.ndarray
    n_steps: np.ndarray
    n_rejected: np.ndarray
    has_step: np.ndarray
    t_old: np.ndarray
    h_step: np.ndarray
    y_old: np.ndarray
    Z: np.ndarray

    @classmethod
    def concatenate(cls, states: list[RadauState]) -> RadauState:
        """The trajectories of ``states`` together, in that order."""
        return cls(
            **{
                f.name: torch.cat(values)
                if isinstance(values[0], torch.Tensor)
                else np.concatenate(values)
                for f in fields(cls)
                for values in ([getattr(s, f.name) for s in states],)
            }
        )

    def take(self, keep: np.ndarray) -> RadauState:
        """The trajectories where ``keep`` is true, every field alike."""
        keep_t = torch.from_numpy(keep)
        return RadauState(
            **{
                f.name: value[keep_t] if isinstance(value, torch.Tensor) else value[keep]
                for f in fields(self)
                for value in (getattr(self, f.name),)
            }
        )
