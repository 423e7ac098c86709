"""Control models: ``û = σ(...)`` directly (`eq: ctrl-QRnet architecture`)."""

from __future__ import annotations

from src.models.network import Offset, OutputModel


class ControlModel(OutputModel):
    """``û = σ([u_f - Ke] + s_u ⊙ Ñ(x̃) [+ c_u])`` with ``Ñ: R^n → R^m``."""

    family = "control"


class ControlNN(ControlModel):
    """u-NN: ``û = σ(N(x))``."""

    name = "u_nn"
    lqr_term = False


class UQRnet(ControlModel):
    """u-QRnet (`eq: ctrl-QRnet architecture`): ``û = σ(u_f - Ke + N(x) - N(x_f))``."""

    name = "u_qrnet"
    offset = Offset.VALUE


class UJacQRnet(ControlModel):
    """``û = σ(u_f - Ke + N(x) - N(x_f) - ∂N/∂x(x_f)·e)``: ``∂û/∂x(x_f) = -K`` exactly."""

    name = "u_jac_qrnet"
    offset = Offset.JACOBIAN
