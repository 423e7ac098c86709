"""The LQR controller ``u = u_f - K e`` (`eq: LQR control`), the reference of every test."""

from __future__ import annotations

import torch

from src.models.base import Controller, Prediction


class LQRController(Controller):
    """``û = u_f - K e`` (clipped to the bounds where the problem has them, as an actuator
    would), ``λ̂ = 2Pe``, ``V̂ = eᵀPe``. No trainable parameters."""

    name = "lqr"
    family = "lqr"

    def predict(self, x: torch.Tensor, create_graph: bool = False) -> Prediction:
        e = self.error(x)
        u = self.u_f - e @ self.K.T
        if self.bounded:
            u = torch.clamp(u, self.u_min, self.u_max)
        return Prediction(u, 2.0 * e @ self.P, self.lqr_value(x))
