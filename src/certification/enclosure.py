"""Interval enclosures of a trained closed loop ``F(x) = f(x, û(x))`` and of its Jacobian.

The enclosures are of the controller's formula in exact arithmetic — the network's tanh
layers on scaled inputs, the QRnet offsets, LQR's term, the clip or the saturation ``σ`` —
read off the model's own weights and buffers. Its floating-point evaluation differs from that
by rounding (about 1e-15 relative), far below the scale of any set certified.

Certified are the output models whose construction makes ``x_f`` an equilibrium
(`prop: new QRnet equilibrium`): λ-QRnet, u-QRnet and their jac variants. For the others
``F(x_f) ≠ 0`` in general (the plain networks), or ``û`` needs the network's Hessian over a
box (the value models), which these enclosures do not carry.
"""

from __future__ import annotations

import numpy as np

from src.certification.interval import Interval
from src.models.base import Controller, _constant_input_matrix
from src.models.mlp import MLP
from src.models.network import Offset, OutputModel
from src.problems.base import OptimalControlProblem


def _array(t) -> np.ndarray:
    return t.detach().cpu().numpy().astype(np.float64)


class NetworkEnclosure:
    """Bounds of an MLP ``N((x - c)/h)`` and of its Jacobian ``∂N/∂x`` over boxes of ``x``."""

    def __init__(self, network: MLP, center: np.ndarray, half_range: np.ndarray) -> None:
        self.weights = [_array(layer.weight) for layer in network.layers]
        self.biases = [_array(layer.bias) for layer in network.layers]
        self.center = np.asarray(center, dtype=np.float64)
        self.half_range = np.asarray(half_range, dtype=np.float64)

    def value(self, x: Interval) -> Interval:
        """``N`` over boxes ``x`` ``(N, n)``: ``(N, k)``."""
        h = (x - self.center) / self.half_range
        for W, b in zip(self.weights[:-1], self.biases[:-1], strict=True):
            h = (h.matmul(W.T) + b).tanh()
        return h.matmul(self.weights[-1].T) + self.biases[-1]

    def value_and_jacobian(self, x: Interval) -> tuple[Interval, Interval]:
        """``N`` ``(N, k)`` and ``∂N/∂x`` ``(N, k, n)`` over boxes ``x``, by forward
        propagation of the Jacobian with ``tanh' = 1 - tanh²`` over each layer's box."""
        h = (x - self.center) / self.half_range
        jac: Interval | None = None
        for W, b in zip(self.weights[:-1], self.biases[:-1], strict=True):
            h = (h.matmul(W.T) + b).tanh()
            slope = (1.0 - h.square())[:, :, None]
            if jac is None:
                jac = slope * (W / self.half_range)[None]
            else:
                jac = slope * jac.rmatmul(W)
        return h.matmul(self.weights[-1].T) + self.biases[-1], jac.rmatmul(self.weights[-1])


class ClosedLoopEnclosure:
    """Bounds of ``û``, ``F(x) = f(x, û(x))`` and ``∂F/∂x`` over boxes of states.

    Parameters
    ----------
    problem
        The plant: it provides :meth:`~src.problems.base.OptimalControlProblem.
        dynamics_enclosure` and :meth:`~src.problems.base.OptimalControlProblem.
        jac_x_enclosure`.
    controller
        An output model with the ``value`` or ``jacobian`` offset.
    """

    def __init__(self, problem: OptimalControlProblem, controller: Controller) -> None:
        if not certifiable(controller):
            raise ValueError(
                f"{controller.name}: only the output models that make x_f an equilibrium "
                "(λ-QRnet, u-QRnet and their jac variants) are certified"
            )
        self.problem = problem
        self.family = controller.family
        self.offset = controller.offset
        self.network = NetworkEnclosure(
            controller.net, _array(controller.scale_x_center), _array(controller.scale_x_half_range)
        )
        self.x_f = _array(controller.x_f)
        self.u_f = _array(controller.u_f)
        self.P, self.K = _array(controller.P), _array(controller.K)
        self.G = _array(controller.costate_to_control)
        self.B = _constant_input_matrix(problem)
        self.bounded = controller.bounded
        if self.bounded:
            self.u_min, self.u_max = _array(controller.u_min), _array(controller.u_max)
            self.c1, self.c2 = _array(controller.c1), _array(controller.c2)
        if self.family == "costate":
            self.out_half_range = _array(controller.scale_lam_half_range)
        else:
            self.out_half_range = _array(controller.scale_u_half_range)
        # N(x_f) and ∂N/∂x(x_f) as exact reals lie in these (point-box) enclosures
        self.at_f, self.jac_f = self.network.value_and_jacobian(Interval.point(self.x_f[None]))

    # ------------------------------------------------------------------ pieces
    def _offset_network(self, x: Interval, jacobian: bool) -> tuple[Interval, Interval | None]:
        """``s ⊙ (N(x) - N(x_f) [- ∂N/∂x(x_f)·e])`` and its Jacobian (where asked)."""
        if jacobian:
            net, jac = self.network.value_and_jacobian(x)
        else:
            net, jac = self.network.value(x), None
        net = net - self.at_f
        if self.offset is Offset.JACOBIAN:
            e = x - self.x_f
            net = net - (self.jac_f * e[:, None, :]).sum(-1)
            if jac is not None:
                jac = jac - self.jac_f
        s = self.out_half_range
        return net * s, None if jac is None else jac * s[None, :, None]

    def _pre_control(self, x: Interval, jacobian: bool) -> tuple[Interval, Interval | None]:
        """The control before its clip (λ models) or saturation (u models), ``(N, m)``, and its
        Jacobian ``(N, m, n)``."""
        e = x - self.x_f
        net, jac = self._offset_network(x, jacobian)
        if self.family == "costate":
            lam = e.matmul(2.0 * self.P) + net
            pre = self.u_f - lam.matmul(self.G)
            if jac is None:
                return pre, None
            jac_lam = jac + 2.0 * self.P.T
            return pre, -jac_lam.rmatmul(self.G.T)
        pre = self.u_f - e.matmul(self.K.T) + net
        return pre, None if jac is None else jac - self.K

    def _saturate(self, v):
        """``σ(v)`` of `eq: saturation function`."""
        return v.saturate(self.u_min, self.u_max, self.u_f, self.c1, self.c2)

    def control(self, x: Interval) -> Interval:
        """``û`` over boxes ``x`` ``(N, n)``: ``(N, m)``."""
        pre, _ = self._pre_control(x, jacobian=False)
        if not self.bounded:
            return pre
        if self.family == "costate":
            return pre.clip(self.u_min, self.u_max)
        return self._saturate(pre)

    def control_and_jacobian(self, x: Interval) -> tuple[Interval, Interval]:
        """``û`` ``(N, m)`` and ``∂û/∂x`` ``(N, m, n)`` (Clarke's, where ``û`` is clipped)."""
        pre, jac = self._pre_control(x, jacobian=True)
        if not self.bounded:
            return pre, jac
        if self.family == "costate":
            slope = pre.clip_derivative(self.u_min, self.u_max)
            return pre.clip(self.u_min, self.u_max), jac * slope[:, :, None]
        u = self._saturate(pre)
        # σ' = c2 (σ - u_min)(u_max - σ) / (u_max - u_min), over the range of σ
        s = self._saturate(pre.to_interval())
        slope = (s - self.u_min) * (self.u_max - s) * self.c2 / (self.u_max - self.u_min)
        return u, jac * slope[:, :, None]

    def field(self, x: Interval) -> Interval:
        """``F(x) = f(x, û(x))`` over boxes: ``(N, n)``."""
        return self.problem.dynamics_enclosure(x, self.control(x))

    def field_and_jacobian(self, x: Interval) -> tuple[Interval, Interval]:
        """``F`` ``(N, n)`` and ``∂F/∂x = f_x + B ∂û/∂x`` ``(N, n, n)`` over boxes."""
        u, jac_u = self.control_and_jacobian(x)
        F = self.problem.dynamics_enclosure(x, u)
        return F, self.problem.jac_x_enclosure(x) + jac_u.rmatmul(self.B)


def certifiable(controller: Controller) -> bool:
    """Whether :class:`ClosedLoopEnclosure` covers ``controller``."""
    return isinstance(controller, OutputModel) and controller.offset in (
        Offset.VALUE,
        Offset.JACOBIAN,
    )
