"""Control models: ``û = σ(...)`` directly (`eq: ctrl-QRnet architecture`)."""

from __future__ import annotations

import torch

from src.models.base import LQRTerms, Prediction
from src.models.network import NetworkController


class ControlModel(NetworkController):
    """``û = σ([u_f - Ke] + s_u ⊙ Ñ(x̃) [+ c_u])`` with ``Ñ: R^n → R^m``."""

    family = "control"
    lqr_term = True

    def __init__(self, problem, lqr, scaling, **kwargs) -> None:
        super().__init__(problem, lqr, scaling, problem.n_controls, **kwargs)

    def predict(
        self, x: torch.Tensor, create_graph: bool = False, lqr: LQRTerms | None = None
    ) -> Prediction:
        net = self.network(x) * self.scale_u_half_range
        if self.lqr_term:
            v = (self.lqr_terms(x) if lqr is None else lqr).control + net
        else:
            v = self.scale_u_center + net
        return Prediction(self.saturate(v), None, None)


class ControlNN(ControlModel):
    """u-NN: ``û = σ(N(x))``."""

    name = "u_nn"
    lqr_term = False


class UQRnet(ControlModel):
    """u-QRnet (`eq: ctrl-QRnet architecture`): ``û = σ(u_f - Ke + N(x) - N(x_f))``."""

    name = "u_qrnet"
    offset = "value"


class UJacQRnet(ControlModel):
    """``û = σ(u_f - Ke + N(x) - N(x_f) - ∂N/∂x(x_f)·e)``: ``∂û/∂x(x_f) = -K`` exactly."""

    name = "u_jac_qrnet"
    offset = "jacobian"
