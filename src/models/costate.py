"""Costate models: ``λ̂(x)`` and ``û = u*(x; λ̂)`` (`eq: grad-QRnet control`)."""

from __future__ import annotations

from src.models.network import Offset, OutputModel


class CostateModel(OutputModel):
    """``λ̂ = [2Pe] + s_λ ⊙ Ñ(x̃) [+ c_λ]`` with ``Ñ: R^n → R^n``; ``û = u*(x; λ̂)``."""

    family = "costate"


class CostateNN(CostateModel):
    """``λ̂ = N(x)``."""

    name = "lambda_nn"
    lqr_term = False


class LambdaQRnet(CostateModel):
    """λ-QRnet (`eq: grad-QRnet architecture`): ``λ̂ = 2Pe + N(x) - N(x_f)``."""

    name = "lambda_qrnet"
    offset = Offset.VALUE


class LambdaJacQRnet(CostateModel):
    """``λ̂ = 2Pe + N(x) - N(x_f) - ∂N/∂x(x_f)·e``: ``∂λ̂/∂x(x_f) = 2P`` exactly."""

    name = "lambda_jac_qrnet"
    offset = Offset.JACOBIAN
