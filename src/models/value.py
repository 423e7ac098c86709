"""Value-function models: ``V̂(x)``, ``λ̂ = ∇V̂`` by autograd, ``û = u*(x; ∇V̂)`` (protocol §3)."""

from __future__ import annotations

from enum import StrEnum
from typing import Any, ClassVar

import torch

from src.models.base import LQRTerms, Prediction
from src.models.network import NetworkController


class InputGradient(StrEnum):
    """How a value model forms ``∇N``, the input gradient of its network."""

    #: ``torch.autograd.grad`` of :meth:`ValueModel.network`.
    AUTOGRAD = "autograd"
    #: The chain rule written out (:meth:`MLP.value_and_input_gradient`), no graph built.
    CHAIN_RULE = "chain_rule"


class ValueModel(NetworkController):
    """Common part of ``v_nn``, ``qrnet`` and ``sqrnet``: the MLP ``N: R^n → R`` on scaled
    inputs and the gradient of :meth:`value_of` inside the prediction."""

    family = "value"

    def __init__(self, problem, lqr, scaling, value_weight: float = 0.2, **kwargs: Any) -> None:
        super().__init__(problem, lqr, scaling, 1, value_weight=value_weight, **kwargs)

    #: Whether the raw output is read as a scaled value ``2V/V_max - 1`` (else dimensionless).
    output_in_value_units: ClassVar[bool] = True

    def network(self, x: torch.Tensor) -> torch.Tensor:
        """``N(x)``, shape ``(N,)``."""
        raw = self.net(x, self.scale_x_center, self.scale_x_half_range)[:, 0]
        if not self.output_in_value_units:
            return raw
        return 0.5 * self.scale_V_max * (raw + 1.0)

    def combine(
        self,
        lqr: LQRTerms,
        net: torch.Tensor,
        net_grad: torch.Tensor,
        directions: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """``(V̂, ∇V̂)`` from the network term ``net`` and its gradient ``net_grad``; with
        ``directions``, ``net_grad`` and the returned gradient are directional derivatives."""
        return net, net_grad

    #: How ``∇N`` is formed in training and in evaluation. The loss's parameter gradient is
    #: cheaper by autograd's double backward than through the written-out chain rule, a
    #: prediction cheaper without building a graph (docs/training.md).
    training_input_gradient: InputGradient = InputGradient.AUTOGRAD
    evaluation_input_gradient: InputGradient = InputGradient.CHAIN_RULE

    def _network_and_gradient(
        self,
        x: torch.Tensor,
        create_graph: bool,
        method: InputGradient,
        directions: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``(x, N(x), ∇N(x))``, or ``∇N(x) · directions``, by ``method`` (an
        :class:`InputGradient` or its value); by autograd ``x`` comes back requiring its
        gradient."""
        if InputGradient(method) is InputGradient.CHAIN_RULE:
            raw, grad = self.net.value_and_input_gradient(
                x, self.scale_x_center, self.scale_x_half_range, directions
            )
            if not self.output_in_value_units:
                return x, raw, grad
            half = 0.5 * self.scale_V_max
            return x, half * (raw + 1.0), half * grad
        with torch.enable_grad():
            if not x.requires_grad:
                x = x.detach().requires_grad_(True)
            net = self.network(x)
            (net_grad,) = torch.autograd.grad(net.sum(), x, create_graph=create_graph)
        return x, net, net_grad if directions is None else net_grad @ directions

    def predict(
        self, x: torch.Tensor, create_graph: bool = False, lqr: LQRTerms | None = None
    ) -> Prediction:
        return self._predict(x, create_graph, lqr, self.evaluation_input_gradient)

    def _predict(
        self, x: torch.Tensor, create_graph: bool, lqr: LQRTerms | None, method: InputGradient
    ) -> Prediction:
        x, net, net_grad = self._network_and_gradient(x, create_graph, method)
        # built from x as marked here, so that the LQR terms carry their input derivatives
        V, lam = self.combine(self.lqr_terms(x) if lqr is None else lqr, net, net_grad)
        return Prediction(self.optimal_control(lam), lam, V)

    def training_prediction(self, x: torch.Tensor, costate: bool, lqr: LQRTerms) -> Prediction:
        """Without the λ loss, ``û`` from ``∇V̂ · G`` alone (``m`` columns, not ``n``): the
        written-out LQR terms then cost ``(N, m)`` arrays in the backward pass, not ``(N, n)``."""
        method = self.training_input_gradient
        if costate:
            return self._predict(x, True, lqr, method)
        G = self.costate_to_control
        _, net, net_grad_G = self._network_and_gradient(x, True, method, directions=G)
        V, lam_G = self.combine(lqr, net, net_grad_G, G)
        return Prediction(self.optimal_control_of_projection(lam_G), None, V)


class ValueNN(ValueModel):
    """Standard NN: ``V̂ = N(x)``."""

    name = "v_nn"


class _LogLQR(ValueModel):
    """Models with the trainable ``γ > 0`` of ``log(1 + γ V^LQR)/γ`` (``γ = exp(log γ)``).

    The log term's gradient ``2Pe / (1 + γ V^LQR)`` is written out rather than left to
    autograd, from the LQR terms (constants while training).
    """

    def __init__(self, *args: Any, gamma: float = 1.0, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        if gamma <= 0:
            raise ValueError(f"gamma must be positive, got {gamma}")
        self.gamma_init = float(gamma)
        self.log_gamma = torch.nn.Parameter(torch.tensor(float(gamma), dtype=torch.float64).log())

    def hyperparameters(self) -> dict[str, Any]:
        return {**super().hyperparameters(), "gamma": self.gamma_init}

    def log_lqr(
        self, lqr: LQRTerms, directions: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """``(log(1 + γ V^LQR)/γ, 2Pe / (1 + γ V^LQR))``, the gradient projected on
        ``directions`` ``(n, k)`` where given."""
        gamma = torch.exp(self.log_gamma)
        value = torch.log1p(gamma * lqr.value) / gamma
        grad = lqr.costate if directions is None else lqr.costate @ directions
        return value, grad / (1.0 + gamma * lqr.value)[:, None]


class QRnet(_LogLQR):
    """QRnet (`eq: QRnet`): ``V̂ = log(1 + γ V^LQR)/γ + N(x)``."""

    name = "qrnet"

    def combine(self, lqr, net, net_grad, directions=None):
        value, grad = self.log_lqr(lqr, directions)
        return value + net, grad + net_grad


class SQRnet(_LogLQR):
    """sQRnet (`eq: sQRnet`): ``V̂ = log(1 + γ V^LQR)/γ · (1 + N(x))``, ``N`` dimensionless.

    ``∇V̂(x_f) = 0``, so ``x_f`` is an equilibrium of the closed loop.
    """

    name = "sqrnet"
    output_in_value_units = False

    def combine(self, lqr, net, net_grad, directions=None):
        value, grad = self.log_lqr(lqr, directions)
        factor = 1.0 + net
        return value * factor, grad * factor[:, None] + value[:, None] * net_grad
