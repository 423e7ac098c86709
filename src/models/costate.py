"""Costate models: ``λ̂(x)`` and ``û = u*(x; λ̂)`` (`eq: grad-QRnet control`)."""

from __future__ import annotations

import torch

from src.models.base import LQRTerms, Prediction
from src.models.network import NetworkController


class CostateModel(NetworkController):
    """``λ̂ = [2Pe] + s_λ ⊙ Ñ(x̃) [+ c_λ]`` with ``Ñ: R^n → R^n``; ``û = u*(x; λ̂)``."""

    family = "costate"
    #: Whether ``2Pe`` is added (QRnet-type) or the network's output is offset by ``c_λ``.
    lqr_term = True

    def __init__(self, problem, lqr, scaling, **kwargs) -> None:
        super().__init__(problem, lqr, scaling, problem.n_states, **kwargs)

    def predict(
        self, x: torch.Tensor, create_graph: bool = False, lqr: LQRTerms | None = None
    ) -> Prediction:
        net = self.network(x) * self.scale_lam_half_range
        if self.lqr_term:
            lam = (self.lqr_terms(x) if lqr is None else lqr).costate + net
        else:
            lam = self.scale_lam_center + net
        return Prediction(self.optimal_control(lam), lam, None)


class CostateNN(CostateModel):
    """``λ̂ = N(x)``."""

    name = "lambda_nn"
    lqr_term = False


class LambdaQRnet(CostateModel):
    """λ-QRnet (`eq: grad-QRnet architecture`): ``λ̂ = 2Pe + N(x) - N(x_f)``."""

    name = "lambda_qrnet"
    offset = "value"


class LambdaJacQRnet(CostateModel):
    """``λ̂ = 2Pe + N(x) - N(x_f) - ∂N/∂x(x_f)·e``: ``∂λ̂/∂x(x_f) = 2P`` exactly."""

    name = "lambda_jac_qrnet"
    offset = "jacobian"
