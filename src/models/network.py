"""The network part shared by the costate and control models: ``N`` on scaled inputs, with
the offsets that make ``x_f`` an equilibrium (`prop: new QRnet equilibrium`)."""

from __future__ import annotations

from typing import Any

import torch

from src.models.base import Controller
from src.models.mlp import MLP

#: What is subtracted from ``N(x)``: nothing, ``N(x_f)``, or ``N(x_f) + ∂N/∂x(x_f)·e``.
OFFSETS = ("none", "value", "jacobian")


class NetworkController(Controller):
    """A controller around one MLP ``N: R^n → R^k`` evaluated on scaled inputs.

    ``offset = "value"`` subtracts ``N(x_f)``; ``"jacobian"`` also subtracts the network's own
    linear part at ``x_f``, so the linearisation at ``x_f`` is exactly the LQR term.
    """

    #: Set by subclasses.
    offset: str = "none"

    def __init__(
        self,
        problem,
        lqr,
        scaling,
        n_out: int,
        hidden_layers: int = 5,
        neurons: int = 32,
        value_weight: float = 0.0,
        costate_weight: float = 0.0,
        generator: torch.Generator | None = None,
    ) -> None:
        super().__init__(problem, lqr, scaling, value_weight, costate_weight)
        self.hidden_layers, self.neurons = int(hidden_layers), int(neurons)
        self.net = MLP(problem.n_states, n_out, self.hidden_layers, self.neurons, generator)

    def hyperparameters(self) -> dict[str, Any]:
        return {
            **super().hyperparameters(),
            "hidden_layers": self.hidden_layers,
            "neurons": self.neurons,
        }

    def network(self, x: torch.Tensor) -> torch.Tensor:
        """``Ñ(x̃)`` minus the offset, in scaled output units, shape ``(N, k)``."""
        center, half_range = self.scale_x_center, self.scale_x_half_range
        out = self.net(x, center, half_range)
        if self.offset == "none":
            return out
        z_f = self.scale_input(self.x_f)
        if self.offset == "value":
            return out - self.net(z_f[None, :])
        at_f, jac_f = self.net.jacobian_at(z_f)
        # ∂Ñ/∂x̃(x̃_f)·(x̃ - x̃_f) with x̃ - x̃_f = (x - x_f)/half_range, as x @ (J/h)ᵀ - x_f @ (J/h)ᵀ
        jac_x = (jac_f / half_range).T
        return out - (at_f - self.x_f @ jac_x) - x @ jac_x
