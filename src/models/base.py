"""The controller interface shared by every architecture (protocol §3).

A controller is a ``torch.nn.Module`` in float64 that maps states to a prediction
``(û, λ̂, V̂)`` — ``λ̂`` and ``V̂`` where the architecture has them — from which the
training loss of `eq: NN optimization` is formed. Callers outside torch use the numpy methods
:meth:`Controller.control`, :meth:`~Controller.costate`, :meth:`~Controller.value` and
:meth:`~Controller.control_jacobian` (batched, ``(N, n)`` in).

Everything a controller needs from its problem is copied into buffers at construction (the
goal ``(x_f, u_f)``, LQR's ``P`` and ``K``, the input matrix for ``u*``, the control bounds
and the data scaling), so a saved state dict reproduces it without the problem's code paths.
"""

from __future__ import annotations

from functools import cached_property
from typing import Any, ClassVar, NamedTuple

import numpy as np
import torch
from torch import nn

from src.control.lqr import LQR
from src.control.saturation import saturation_constants
from src.models.scaling import Scaling
from src.problems.base import OptimalControlProblem, as_batch


class LQRTerms:
    """LQR's ``V = eᵀPe`` ``(N,)``, ``λ = 2Pe`` ``(N, n)`` and unsaturated ``u = u_f - Ke``
    ``(N, m)`` (`eq: LQR value`, `eq: LQR control`) at states ``x``, each computed when first
    read and kept.

    They are the parameter-free part of the QRnet-type models: training builds them once for
    its states (L-BFGS evaluates the loss on the same states thousands of times), so they are
    constants there; built from states that require gradients, they carry the input
    derivatives that ``control_jacobian`` needs.
    """

    def __init__(
        self,
        x: torch.Tensor,
        x_f: torch.Tensor,
        u_f: torch.Tensor,
        P: torch.Tensor,
        K: torch.Tensor,
    ) -> None:
        self.x, self._x_f, self._u_f, self._P, self._K = x, x_f, u_f, P, K

    @cached_property
    def costate(self) -> torch.Tensor:
        # as x P - x_f P, so that no copy of e = x - x_f is made
        return 2.0 * (self.x @ self._P - self._x_f @ self._P)

    @cached_property
    def value(self) -> torch.Tensor:
        return 0.5 * torch.sum(self.costate * (self.x - self._x_f), dim=1)

    @cached_property
    def control(self) -> torch.Tensor:
        return (self._u_f + self._x_f @ self._K.T) - self.x @ self._K.T


class Prediction(NamedTuple):
    """``u`` ``(N, m)``; ``lam`` ``(N, n)`` and ``V`` ``(N,)`` or ``None`` if not modelled."""

    u: torch.Tensor
    lam: torch.Tensor | None
    V: torch.Tensor | None


def _constant_input_matrix(problem: OptimalControlProblem) -> np.ndarray:
    """``∂f/∂u``, checked to be the same at ``x_f`` and at sampled states."""
    u = problem.u_f[None, :]
    B = problem.jac_u(problem.x_f[None, :], u)[0]
    x = problem.sample_initial_conditions(np.random.default_rng(0), 4)
    if not np.allclose(problem.jac_u(x, np.repeat(u, 4, axis=0)), B, rtol=1e-12, atol=1e-12):
        raise ValueError(
            f"{problem.name}: the controllers' u*(x; λ) assumes a constant input matrix ∂f/∂u"
        )
    return B


class Controller(nn.Module):
    """Base class: buffers of the problem, LQR and scaling; numpy evaluation; the loss.

    Subclasses set ``name`` and ``family`` and implement :meth:`predict`.

    Parameters
    ----------
    problem, lqr
        The problem and its LQR (``P``, ``K`` at ``(x_f, u_f)``).
    scaling
        Input/target scaling fitted to the training data.
    value_weight, costate_weight
        Weights of the value loss and of ``loss_λ`` added to the control loss where the
        model predicts ``V`` / ``λ``.
    """

    name: ClassVar[str] = "controller"
    #: ``lqr``, ``value`` (V̂ → ∇V̂ → u*), ``costate`` (λ̂ → u*) or ``control`` (û directly).
    family: ClassVar[str] = ""

    def __init__(
        self,
        problem: OptimalControlProblem,
        lqr: LQR,
        scaling: Scaling,
        value_weight: float = 0.0,
        costate_weight: float = 0.0,
    ) -> None:
        super().__init__()
        if value_weight < 0 or costate_weight < 0:
            raise ValueError("loss weights must be non-negative")
        self.n_states, self.n_controls = problem.n_states, problem.n_controls
        self.problem_config = problem.config()
        self.value_weight, self.costate_weight = float(value_weight), float(costate_weight)
        self.bounded = problem.bounded

        def buffer(name: str, value: Any) -> None:
            # a copy: loading a state dict writes into buffers, never into the problem's arrays
            self.register_buffer(name, torch.tensor(np.asarray(value), dtype=torch.float64))

        buffer("x_f", problem.x_f)
        buffer("u_f", problem.u_f)
        buffer("P", lqr.P)
        buffer("K", lqr.K)
        # u*(x; λ) = u_f - ½ R⁻¹ Bᵀ λ  (eq: Hamiltonian minimization condition), as λ @ G.
        B = _constant_input_matrix(problem)
        buffer("costate_to_control", 0.5 * np.linalg.solve(problem.R, B.T).T)
        if self.bounded:
            c1, c2 = saturation_constants(problem.u_min, problem.u_max, problem.u_f)
            buffer("u_min", problem.u_min)
            buffer("u_max", problem.u_max)
            buffer("c1", c1)
            buffer("c2", c2)
        # the scaling is kept in buffers only: saved and loaded with the weights
        buffer("scale_x_center", scaling.x_center)
        buffer("scale_x_half_range", scaling.x_half_range)
        buffer("scale_lam_center", scaling.lam_center)
        buffer("scale_lam_half_range", scaling.lam_half_range)
        buffer("scale_u_center", scaling.u_center)
        buffer("scale_u_half_range", scaling.u_half_range)
        buffer("scale_V_max", scaling.V_max)

    @property
    def scaling(self) -> Scaling:
        """The scaling of inputs and targets (protocol §3), read off the buffers."""

        def array(t: torch.Tensor) -> np.ndarray:
            return t.detach().cpu().numpy().astype(np.float64)

        return Scaling(
            x_center=array(self.scale_x_center),
            x_half_range=array(self.scale_x_half_range),
            lam_center=array(self.scale_lam_center),
            lam_half_range=array(self.scale_lam_half_range),
            u_center=array(self.scale_u_center),
            u_half_range=array(self.scale_u_half_range),
            V_max=float(self.scale_V_max),
        )

    # ------------------------------------------------------------------ building blocks
    def hyperparameters(self) -> dict[str, Any]:
        """Constructor arguments besides problem, LQR and scaling (saved with the model)."""
        return {"value_weight": self.value_weight, "costate_weight": self.costate_weight}

    def scale_input(self, x: torch.Tensor) -> torch.Tensor:
        return (x - self.scale_x_center) / self.scale_x_half_range

    def lqr_terms(self, x: torch.Tensor) -> LQRTerms:
        """LQR's value, costate and control at ``x`` (each computed when first read)."""
        return LQRTerms(x, self.x_f, self.u_f, self.P, self.K)

    def optimal_control(self, lam: torch.Tensor) -> torch.Tensor:
        """``u*(x; λ)``, clipped to the bounds where the problem has them."""
        return self.optimal_control_of_projection(lam @ self.costate_to_control)

    def optimal_control_of_projection(self, lam_G: torch.Tensor) -> torch.Tensor:
        """``u*`` from ``λ G`` with ``G = ½ B R⁻ᵀ`` (``costate_to_control``), all it reads of
        ``λ``: value models train on these ``m`` directional derivatives alone."""
        u = self.u_f - lam_G
        if self.bounded:
            u = torch.clamp(u, self.u_min, self.u_max)
        return u

    def saturate(self, v: torch.Tensor) -> torch.Tensor:
        """``σ`` of `eq: saturation function` where the control is bounded, else identity."""
        if not self.bounded:
            return v
        return self.u_min + (self.u_max - self.u_min) / (
            1.0 + self.c1 * torch.exp(-self.c2 * (v - self.u_f))
        )

    def predict(
        self, x: torch.Tensor, create_graph: bool = False, lqr: LQRTerms | None = None
    ) -> Prediction:
        """``(û, λ̂, V̂)`` at states ``x`` ``(N, n)``; ``create_graph`` keeps the graph of
        input derivatives (value models) for a further derivative; ``lqr``: the LQR terms
        at ``x`` if already built (else built here)."""
        raise NotImplementedError

    # ------------------------------------------------------------------------ training
    def training_prediction(self, x: torch.Tensor, costate: bool, lqr: LQRTerms) -> Prediction:
        """The prediction the loss differentiates in the parameters; ``costate``: whether
        the loss reads ``λ̂``. Models may skip what the loss does not read (``λ̂`` of the
        value models); the default is :meth:`predict` with its input-derivative graph."""
        return self.predict(x, create_graph=True, lqr=lqr)

    def loss(
        self,
        x: torch.Tensor,
        u: torch.Tensor,
        lam: torch.Tensor | None = None,
        V: torch.Tensor | None = None,
        lqr: LQRTerms | None = None,
    ) -> torch.Tensor:
        """Control loss of `eq: NN optimization` in scaled units, plus the weighted value
        loss and ``loss_λ`` where the model predicts them; ``lqr``: the LQR terms at ``x``
        kept from one evaluation to the next (built here if not given)."""
        costate = bool(self.costate_weight) and lam is not None
        pred = self.training_prediction(x, costate, self.lqr_terms(x) if lqr is None else lqr)
        total = torch.mean(torch.sum(((pred.u - u) / self.scale_u_half_range) ** 2, dim=1))
        if self.value_weight and pred.V is not None and V is not None:
            total = total + self.value_weight * torch.mean(
                ((pred.V - V) * (2.0 / self.scale_V_max)) ** 2
            )
        if self.costate_weight and pred.lam is not None and lam is not None:
            total = total + self.costate_weight * torch.mean(
                torch.sum(((pred.lam - lam) / self.scale_lam_half_range) ** 2, dim=1)
            )
        return total

    # ---------------------------------------------------------------- numpy interface
    def _states(self, x: np.ndarray) -> torch.Tensor:
        return torch.as_tensor(as_batch(x, self.n_states, "x"), device=self.x_f.device)

    def predict_arrays(self, x: np.ndarray) -> Prediction:
        """``(û, λ̂, V̂)`` as numpy arrays from one forward pass (``None`` where not modelled)."""
        with torch.no_grad():
            pred = self.predict(self._states(x))
        return Prediction(*(None if a is None else a.detach().cpu().numpy() for a in pred))

    def control(self, x: np.ndarray) -> np.ndarray:
        """``û(x)``, shape ``(N, m)``."""
        return self.predict_arrays(x).u

    def costate(self, x: np.ndarray) -> np.ndarray:
        """``λ̂(x)``, shape ``(N, n)``; only for models that predict it."""
        lam = self.predict_arrays(x).lam
        if lam is None:
            raise ValueError(f"{self.name} does not model the costate")
        return lam

    def value(self, x: np.ndarray) -> np.ndarray:
        """``V̂(x)``, shape ``(N,)``; only for models that predict it."""
        V = self.predict_arrays(x).V
        if V is None:
            raise ValueError(f"{self.name} does not model the value function")
        return V

    def control_jacobian(self, x: np.ndarray) -> np.ndarray:
        """``∂û/∂x``, shape ``(N, m, n)``, by autograd (one backward pass per control)."""
        xt = self._states(x).clone().requires_grad_(True)
        with torch.enable_grad():
            u = self.predict(xt, create_graph=True).u
            rows = []
            for k in range(u.shape[1]):
                (row,) = torch.autograd.grad(
                    u[:, k].sum(), xt, retain_graph=k + 1 < u.shape[1], allow_unused=True
                )
                rows.append(torch.zeros_like(xt) if row is None else row)
        return torch.stack(rows, dim=1).detach().cpu().numpy()
