"""The multilayer perceptron ``N(x; θ)`` of every network controller (protocol §3)."""

from __future__ import annotations

from itertools import pairwise

import torch
from torch import nn


class MLP(nn.Module):
    """``hidden_layers`` tanh layers of ``neurons`` units and a linear output, float64.

    Weights are Glorot-normal and biases zero (protocol §3), drawn from ``generator``.
    """

    def __init__(
        self,
        n_in: int,
        n_out: int,
        hidden_layers: int = 5,
        neurons: int = 32,
        generator: torch.Generator | None = None,
    ) -> None:
        super().__init__()
        if min(n_in, n_out, hidden_layers, neurons) < 1:
            raise ValueError(
                f"MLP sizes must be positive: n_in={n_in}, n_out={n_out}, "
                f"hidden_layers={hidden_layers}, neurons={neurons}"
            )
        sizes = [n_in] + [neurons] * hidden_layers + [n_out]
        self.layers = nn.ModuleList(
            nn.Linear(a, b, dtype=torch.float64) for a, b in pairwise(sizes)
        )
        for layer in self.layers:
            nn.init.xavier_normal_(layer.weight, generator=generator)
            nn.init.zeros_(layer.bias)

    def forward(
        self,
        x: torch.Tensor,
        center: torch.Tensor | None = None,
        half_range: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """``N((x - center) / half_range)``; the input scaling is folded into the first
        layer's weights so that no scaled copy of a large batch is made."""
        # unpacked, not sliced: a slice of a ModuleList builds a new ModuleList on every call
        first, *hidden, last = self.layers
        if center is None:
            h = torch.tanh(first(x))
        else:
            weight, bias = self._scaled_input_layer(center, half_range)
            h = torch.tanh(torch.addmm(bias, x, weight.T))
        for layer in hidden:
            h = torch.tanh(layer(h))
        return last(h)

    def _scaled_input_layer(
        self, center: torch.Tensor, half_range: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """The first layer's weight and bias acting on ``x`` itself: ``(x - c)/h`` folded in."""
        first = self.layers[0]
        weight = first.weight / half_range
        return weight, first.bias - weight @ center

    def value_and_input_gradient(
        self,
        x: torch.Tensor,
        center: torch.Tensor,
        half_range: torch.Tensor,
        directions: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """``(N(x̃), ∂N/∂x)`` of a scalar network, shapes ``(N,)`` and ``(N, n_in)``, or
        ``∂N/∂x · directions`` ``(N, k)`` where ``directions`` ``(n_in, k)`` is given.

        The chain rule is written out (one forward pass, then one backward sweep with
        ``tanh' = 1 - tanh²``) in ordinary differentiable operations, so a loss of the
        gradient costs autograd one backward pass in ``θ`` instead of a double backward.
        """
        _, *hidden, last = self.layers
        if last.out_features != 1:
            raise ValueError("the input gradient is written out for a scalar network only")
        weight, bias = self._scaled_input_layer(center, half_range)
        h = torch.tanh(torch.addmm(bias, x, weight.T))
        outputs = [h]
        for layer in hidden:
            h = torch.tanh(layer(h))
            outputs.append(h)
        value = last(h)[:, 0]
        grad = (1.0 - h * h) * last.weight
        for layer, h in zip(reversed(hidden), reversed(outputs[:-1]), strict=True):
            grad = (grad @ layer.weight) * (1.0 - h * h)
        return value, grad @ (weight if directions is None else weight @ directions)

    def jacobian_at(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``(N(x), ∂N/∂x(x))`` at one point ``x`` of shape ``(n_in,)``, by forward propagation
        of the identity (differentiable in ``θ``; used by the jac variants at ``x_f``)."""
        h = x
        jac = torch.eye(x.numel(), dtype=x.dtype, device=x.device)
        *tanh_layers, last = self.layers
        for layer in tanh_layers:
            h = torch.tanh(layer(h))
            jac = (1.0 - h * h)[:, None] * (layer.weight @ jac)
        return last(h), last.weight @ jac
