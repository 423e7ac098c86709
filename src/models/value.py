"""Value-function models: ``V̂(x)``, ``λ̂ = ∇V̂`` by autograd, ``û = u*(x; ∇V̂)`` (SPEC 3)."""

from __future__ import annotations

from typing import Any

import torch

from src.models.base import Controller, Prediction
from src.models.mlp import MLP


class ValueModel(Controller):
    """Common part of ``v_nn``, ``qrnet`` and ``sqrnet``: the MLP ``N: R^n → R`` on scaled
    inputs and the gradient of :meth:`value_of` inside the prediction."""

    family = "value"

    def __init__(
        self,
        problem,
        lqr,
        scaling,
        hidden_layers: int = 5,
        neurons: int = 32,
        value_weight: float = 0.2,
        costate_weight: float = 0.0,
        generator: torch.Generator | None = None,
    ) -> None:
        super().__init__(problem, lqr, scaling, value_weight, costate_weight)
        self.hidden_layers, self.neurons = int(hidden_layers), int(neurons)
        self.net = MLP(problem.n_states, 1, self.hidden_layers, self.neurons, generator)

    def hyperparameters(self) -> dict[str, Any]:
        return {
            **super().hyperparameters(),
            "hidden_layers": self.hidden_layers,
            "neurons": self.neurons,
        }

    def network(self, x: torch.Tensor) -> torch.Tensor:
        """``N(x)`` in value units: the raw output read as a scaled value ``2V/V_max - 1``."""
        raw = self.net(x, self.scale_x_center, self.scale_x_half_range)[:, 0]
        return 0.5 * self.scale_V_max * (raw + 1.0)

    def combine(
        self, x: torch.Tensor, net: torch.Tensor, net_grad: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """``(V̂, ∇V̂)`` from the network term ``net = network(x)`` and its gradient."""
        return net, net_grad

    def predict(self, x: torch.Tensor, create_graph: bool = False) -> Prediction:
        with torch.enable_grad():
            if not x.requires_grad:
                x = x.detach().requires_grad_(True)
            net = self.network(x)
            (net_grad,) = torch.autograd.grad(net.sum(), x, create_graph=create_graph)
        V, lam = self.combine(x, net, net_grad)
        return Prediction(self.optimal_control(lam), lam, V)


class ValueNN(ValueModel):
    """Standard NN: ``V̂ = N(x)``."""

    name = "v_nn"


class _LogLQR(ValueModel):
    """Models with the trainable ``γ > 0`` of ``log(1 + γ V^LQR)/γ`` (``γ = exp(log γ)``).

    The log term's gradient ``2Pe / (1 + γ V^LQR)`` is written out rather than left to
    autograd: one ``x P`` product serves the value, the gradient and their derivatives.
    """

    def __init__(self, *args: Any, gamma: float = 1.0, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        if gamma <= 0:
            raise ValueError(f"gamma must be positive, got {gamma}")
        self.gamma_init = float(gamma)
        self.log_gamma = torch.nn.Parameter(torch.tensor(float(gamma), dtype=torch.float64).log())

    def hyperparameters(self) -> dict[str, Any]:
        return {**super().hyperparameters(), "gamma": self.gamma_init}

    def log_lqr(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``(log(1 + γ eᵀPe)/γ, 2Pe / (1 + γ eᵀPe))``."""
        gamma = torch.exp(self.log_gamma)
        Pe = x @ self.P - self.x_f @ self.P
        lqr_value = torch.sum(Pe * (x - self.x_f), dim=1)
        value = torch.log1p(gamma * lqr_value) / gamma
        return value, 2.0 * Pe / (1.0 + gamma * lqr_value)[:, None]


class QRnet(_LogLQR):
    """QRnet (`eq: QRnet`): ``V̂ = log(1 + γ V^LQR)/γ + N(x)``."""

    name = "qrnet"

    def combine(self, x, net, net_grad):
        value, grad = self.log_lqr(x)
        return value + net, grad + net_grad


class SQRnet(_LogLQR):
    """sQRnet (`eq: sQRnet`): ``V̂ = log(1 + γ V^LQR)/γ · (1 + N(x))``, ``N`` dimensionless.

    ``∇V̂(x_f) = 0``, so ``x_f`` is an equilibrium of the closed loop.
    """

    name = "sqrnet"

    def network(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x, self.scale_x_center, self.scale_x_half_range)[:, 0]

    def combine(self, x, net, net_grad):
        value, grad = self.log_lqr(x)
        factor = 1.0 + net
        return value * factor, grad * factor[:, None] + value[:, None] * net_grad
