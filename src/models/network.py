"""The models around one MLP on scaled inputs, and the output models: ``λ̂`` or ``û`` read off
the network directly, with the offsets that make ``x_f`` an equilibrium
(`prop: new QRnet equilibrium`)."""

from __future__ import annotations

from enum import StrEnum
from typing import Any, ClassVar

import torch

from src.models.base import Controller, LQRTerms, Prediction
from src.models.mlp import MLP


class Offset(StrEnum):
    """What an output model subtracts from ``N(x)``."""

    #: Nothing: ``N(x)`` (the plain networks).
    NONE = "none"
    #: ``N(x_f)``: ``x_f`` is an equilibrium (λ-QRnet, u-QRnet).
    VALUE = "value"
    #: ``N(x_f) + ∂N/∂x(x_f)·e``: the linearisation at ``x_f`` is exactly the LQR term.
    JACOBIAN = "jacobian"


class NetworkController(Controller):
    """A controller around one MLP ``N: R^n → R^k`` (``k = n_out``) on scaled inputs."""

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


class OutputModel(NetworkController):
    """``y = [LQR term] + s ⊙ Ñ(x̃) [+ c]``, with ``y`` the costate (family ``costate``:
    ``λ̂``, LQR term ``2Pe``, then ``û = u*(x; λ̂)``, `eq: grad-QRnet control`) or the control
    (family ``control``: ``û = σ(y)``, LQR term ``u_f - Ke``, `eq: ctrl-QRnet architecture`);
    ``s``, ``c`` are the training set's half range and center of ``y``, the center taking the
    LQR term's place in the plain networks."""

    #: Set by subclasses: ``costate`` or ``control``.
    family: ClassVar[str]
    offset: ClassVar[Offset] = Offset.NONE
    #: Whether the LQR term is added (QRnet-type) or the network's output is offset by ``c``.
    lqr_term: ClassVar[bool] = True

    def __init__(self, problem, lqr, scaling, **kwargs: Any) -> None:
        if self.family not in ("costate", "control"):
            raise TypeError(f"{type(self).__name__}: family must be 'costate' or 'control'")
        n_out = problem.n_states if self.family == "costate" else problem.n_controls
        super().__init__(problem, lqr, scaling, n_out, **kwargs)

    def network(self, x: torch.Tensor) -> torch.Tensor:
        """``Ñ(x̃)`` minus the offset, in scaled output units, shape ``(N, k)``."""
        center, half_range = self.scale_x_center, self.scale_x_half_range
        out = self.net(x, center, half_range)
        if self.offset is Offset.NONE:
            return out
        z_f = self.scale_input(self.x_f)
        if self.offset is Offset.VALUE:
            return out - self.net(z_f[None, :])
        at_f, jac_f = self.net.jacobian_at(z_f)
        # ∂Ñ/∂x̃(x̃_f)·(x̃ - x̃_f) with x̃ - x̃_f = (x - x_f)/half_range, as x @ (J/h)ᵀ - x_f @ (J/h)ᵀ
        jac_x = (jac_f / half_range).T
        return out - (at_f - self.x_f @ jac_x) - x @ jac_x

    def predict(
        self, x: torch.Tensor, create_graph: bool = False, lqr: LQRTerms | None = None
    ) -> Prediction:
        costate = self.family == "costate"
        if costate:
            center, half_range = self.scale_lam_center, self.scale_lam_half_range
        else:
            center, half_range = self.scale_u_center, self.scale_u_half_range
        net = self.network(x) * half_range
        if self.lqr_term:
            terms = self.lqr_terms(x) if lqr is None else lqr
            y = (terms.costate if costate else terms.control) + net
        else:
            y = center + net
        if costate:
            return Prediction(self.optimal_control(y), y, None)
        return Prediction(self.saturate(y), None, None)
