"""The closed loop ``ẋ = f(x, û(t, x))`` with its running cost, batched, and its Jacobian.

The simulators integrate the augmented state ``z = [x, c]`` with ``ċ = L(x, û)``, so the
accumulated cost is integrated (and error-controlled) with the state. Its Jacobian is
``[[f_x + f_u ∂û/∂x, 0], [L_x + L_u ∂û/∂x, 0]]`` (`eq: general linearized closed loop model`
in the upper-left block).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from src.problems.base import OptimalControlProblem

#: ``(t (N,), x (N, n)) -> (N, m)`` and its Jacobian ``-> (N, m, n)``.
ControlLaw = Callable[[np.ndarray, np.ndarray], np.ndarray]


class FeedbackController(Protocol):
    """What the evaluation needs from a controller (every :class:`~src.models.Controller`)."""

    def control(self, x: np.ndarray) -> np.ndarray: ...

    def control_jacobian(self, x: np.ndarray) -> np.ndarray: ...


@dataclass
class ClosedLoop:
    """A problem closed by a control law ``û(t, x)``; :meth:`feedback` for ``û(x)``."""

    problem: OptimalControlProblem
    control: ControlLaw
    control_jacobian: ControlLaw

    @classmethod
    def feedback(cls, problem: OptimalControlProblem, controller: FeedbackController) -> ClosedLoop:
        """The closed loop of a state feedback ``û(x)``."""
        return cls(
            problem,
            lambda _t, x: controller.control(x),
            lambda _t, x: controller.control_jacobian(x),
        )

    @property
    def n_states(self) -> int:
        return self.problem.n_states

    def dynamics(self, t: np.ndarray, x: np.ndarray) -> np.ndarray:
        """``f(x, û(t, x))``, shape ``(N, n)``."""
        return self.problem.dynamics(x, self.control(t, x))

    def augmented(self, t: np.ndarray, z: np.ndarray) -> np.ndarray:
        """``[f(x, û); L(x, û)]`` for ``z = [x, c]``, shape ``(N, n + 1)``."""
        x = z[:, : self.n_states]
        u = self.control(t, x)
        out = np.empty_like(z)
        out[:, : self.n_states] = self.problem.dynamics(x, u)
        out[:, self.n_states] = self.problem.running_cost(x, u)
        return out

    def _linearization(self, t: np.ndarray, x: np.ndarray):
        """``(û, ∂û/∂x, f_x + f_u ∂û/∂x)`` at ``x``."""
        u = self.control(t, x)
        du = self.control_jacobian(t, x)
        return u, du, self.problem.jac_x(x, u) + self.problem.jac_u(x, u) @ du

    def jacobian(self, t: np.ndarray, x: np.ndarray) -> np.ndarray:
        """The closed-loop Jacobian ``f_x + f_u ∂û/∂x`` (`eq: general linearized closed loop
        model`), shape ``(N, n, n)``."""
        return self._linearization(t, x)[2]

    def augmented_jacobian(self, t: np.ndarray, z: np.ndarray) -> np.ndarray:
        """Jacobian of :meth:`augmented`, shape ``(N, n + 1, n + 1)``."""
        n = self.n_states
        x = z[:, :n]
        u, du, closed = self._linearization(t, x)
        lx, lu = self.problem.running_cost_grad(x, u)
        out = np.zeros((z.shape[0], n + 1, n + 1))
        out[:, :n, :n] = closed
        out[:, n, :n] = lx + np.einsum("nj,nji->ni", lu, du)
        return out
