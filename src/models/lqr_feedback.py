"""The LQR controller ``u = u_f - K e`` (`eq: LQR control`), the reference of every test."""

from __future__ import annotations

import torch

from src.models.base import Controller, LQRTerms, Prediction


class LQRController(Controller):
    """``û = u_f - K e`` (clipped to the bounds where the problem has them, as an actuator
    would), ``λ̂ = 2Pe``, ``V̂ = eᵀPe``. No trainable parameters."""

    name = "lqr"
    family = "lqr"

    def predict(
        self, x: torch.Tensor, create_graph: bool = False, lqr: LQRTerms | None = None
    ) -> Prediction:
        lqr = self.lqr_terms(x) if lqr is None else lqr
        u = lqr.control
        if self.bounded:
            u = torch.clamp(u, self.u_min, self.u_max)
        return Prediction(u, lqr.costate, lqr.value)
