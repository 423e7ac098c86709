"""The optimal control problem interface (paper `eq: OCP`).

Every problem is an infinite-horizon regulation problem with running cost
``L(x, u) = q(x - x_f) + (u - u_f)^T R (u - u_f)`` (`eq: quadratic cost`). Concrete problems
implement a handful of batched primitives; the Pontryagin quantities used by the BVP solvers
(the Hamiltonian, the costate dynamics and the Jacobian of the Hamiltonian system) are derived
here once for all problems.

All arrays are batched: states ``x`` have shape ``(N, n)``, controls ``u`` ``(N, m)``,
costates ``lam`` ``(N, n)``; Jacobians ``(N, rows, cols)``. Everything is float64 numpy.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any, ClassVar

import numpy as np


def as_batch(a: np.ndarray, dim: int, name: str) -> np.ndarray:
    """Return ``a`` as a float64 array of shape ``(N, dim)``; a 1-d input becomes ``N = 1``."""
    a = np.asarray(a, dtype=np.float64)
    if a.ndim == 1:
        a = a[None, :]
    if a.ndim != 2 or a.shape[1] != dim:
        raise ValueError(f"{name} must have shape (N, {dim}) or ({dim},), got {a.shape}")
    return a


#: Relative steps of :func:`central_jacobian`: ``ε^(1/3)`` balances truncation against
#: rounding for a first derivative; a derivative of a finite-difference derivative (whose own
#: error is about ``ε^(2/3)``) balances at about ``ε^(2/9)``.
FIRST_STEP = float(np.finfo(float).eps ** (1 / 3))
SECOND_STEP = float(np.finfo(float).eps ** (2 / 9))


def central_jacobian(fun, z: np.ndarray, step: float = FIRST_STEP) -> np.ndarray:
    """``∂fun/∂z`` ``(N, rows, d)`` of a batched ``fun: (N, d) -> (N, rows)`` by central
    differences, the step of coordinate ``j`` being ``step · max(1, |z_j|)``."""
    z = np.asarray(z, dtype=np.float64)
    h = step * np.maximum(1.0, np.abs(z))
    columns = []
    for j in range(z.shape[1]):
        up, down = z.copy(), z.copy()
        up[:, j] += h[:, j]
        down[:, j] -= h[:, j]
        width = up[:, j] - down[:, j]  # the step as represented, not as asked for
        columns.append((np.asarray(fun(up)) - np.asarray(fun(down))) / width[:, None])
    return np.stack(columns, axis=2)


class OptimalControlProblem(ABC):
    """An infinite-horizon optimal control problem with a quadratic-type running cost.

    Subclasses set ``name``, ``n_states``, ``n_controls``, ``x_f``, ``u_f``, ``R``,
    ``u_min``/``u_max`` (``None`` when unbounded) and implement the abstract primitives: the
    dynamics, the state cost, the sampler and the config. The derivatives the BVP solvers
    need (``jac_x``, ``jac_u``, ``state_cost_grad``, ``state_cost_hess``,
    ``costate_curvature``) default to central differences, accurate to about 1e-9 (first)
    and 1e-6 (second, of a finite-difference first) relative; a problem overrides them with
    closed forms where it has them (faster, exact), tested against these defaults.
    """

    name: str = "problem"
    n_states: int
    n_controls: int
    x_f: np.ndarray
    u_f: np.ndarray
    R: np.ndarray
    u_min: np.ndarray | None = None
    u_max: np.ndarray | None = None
    #: The states' names in figures (``None``: ``x1 … xn``).
    state_names: tuple[str, ...] | None = None

    # ------------------------------------------------------------------ primitives
    @abstractmethod
    def dynamics(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """``f(x, u)``, shape ``(N, n)``."""

    def jac_x(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """``∂f/∂x``, shape ``(N, n, n)``; by default central differences of
        :meth:`dynamics` (:func:`central_jacobian`), override with the closed form."""
        x, u = as_batch(x, self.n_states, "x"), as_batch(u, self.n_controls, "u")
        return central_jacobian(lambda z: self.dynamics(z, u), x)

    def jac_u(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """``∂f/∂u``, shape ``(N, n, m)``; by default central differences of :meth:`dynamics`."""
        x, u = as_batch(x, self.n_states, "x"), as_batch(u, self.n_controls, "u")
        return central_jacobian(lambda v: self.dynamics(x, v), u)

    @abstractmethod
    def state_cost(self, x: np.ndarray) -> np.ndarray:
        """``q(x - x_f)``, shape ``(N,)``."""

    def state_cost_grad(self, x: np.ndarray) -> np.ndarray:
        """``∂q/∂x``, shape ``(N, n)``; by default central differences of :meth:`state_cost`."""
        x = as_batch(x, self.n_states, "x")
        return central_jacobian(lambda z: self.state_cost(z)[:, None], x)[:, 0, :]

    def state_cost_hess(self, x: np.ndarray) -> np.ndarray:
        """``∂²q/∂x²``, shape ``(N, n, n)``; by default central differences of
        :meth:`state_cost_grad` (symmetrised)."""
        x = as_batch(x, self.n_states, "x")
        hess = central_jacobian(self.state_cost_grad, x, SECOND_STEP)
        return 0.5 * (hess + hess.transpose(0, 2, 1))

    def costate_curvature(self, x: np.ndarray, u: np.ndarray, lam: np.ndarray) -> np.ndarray:
        """``Σ_k λ_k ∂²f_k/∂x²``, shape ``(N, n, n)``; by default central differences of
        :meth:`dynamics_vjp` ``(∂f/∂x)^T λ`` in ``x`` (symmetrised)."""
        x, u = as_batch(x, self.n_states, "x"), as_batch(u, self.n_controls, "u")
        lam = as_batch(lam, self.n_states, "lam")
        curvature = central_jacobian(lambda z: self.dynamics_vjp(z, u, lam), x, SECOND_STEP)
        return 0.5 * (curvature + curvature.transpose(0, 2, 1))

    @abstractmethod
    def sample_initial_conditions(self, rng: np.random.Generator, count: int) -> np.ndarray:
        """Draw ``count`` initial conditions from the problem's distribution, ``(count, n)``."""

    @abstractmethod
    def config(self) -> dict[str, Any]:
        """The parameters that define the problem, every one (the keys use
        :func:`~src.problems.problem_identity` of it)."""

    #: Parameters added after keys had been made from :meth:`config`, each with the value the
    #: problem had before it existed: at that value the keys leave it out, since what they
    #: name is what was computed before (:func:`~src.problems.problem_identity`).
    implicit_parameters: ClassVar[dict[str, Any]] = {}

    # ------------------------------------------------------------ optional overrides
    def norm(self, x: np.ndarray) -> np.ndarray:
        """The norm the paper writes ``‖x - x_f‖``; Euclidean unless a problem overrides it."""
        e = as_batch(x, self.n_states, "x") - self.x_f
        return np.sqrt(np.sum(e * e, axis=1))

    def norm_matrix(self) -> np.ndarray:
        """``M`` with ``‖x - x_f‖² = eᵀMe`` for :meth:`norm` (the identity unless a problem's
        norm is another quadratic form): certified ellipsoids are measured in it."""
        return np.eye(self.n_states)

    def sampler_bounds(self) -> np.ndarray:
        """The box ``(d, 2)`` of the coefficients the sampler draws uniformly; the initial
        condition is :meth:`from_coefficients` of them. A problem without it cannot be
        searched over (:mod:`src.analysis.section5.worst_case`)."""
        raise NotImplementedError(f"{self.name} does not name its sampler's coefficients")

    def from_coefficients(self, coefficients: np.ndarray) -> np.ndarray:
        """The initial conditions ``(N, n)`` of sampler coefficients ``(N, d)``."""
        raise NotImplementedError(f"{self.name} does not name its sampler's coefficients")

    def sample_at_norm(self, rng: np.random.Generator, count: int, radius: float) -> np.ndarray:
        """Initial conditions from the problem's distribution rescaled to ``‖x0 - x_f‖ = radius``.

        The Monte Carlo tests of the paper start at ``‖x0‖ = 1.2`` (`sec: numerical
        semi-global stability`).
        """
        x0 = self.sample_initial_conditions(rng, count)
        e = x0 - self.x_f
        return self.x_f + e * (radius / self.norm(x0))[:, None]

    def lqr_coordinates(self) -> np.ndarray | None:
        """Orthonormal columns ``T`` ``(n, r)`` spanning the coordinates the LQR is solved on
        (:func:`~src.control.solve_lqr`), or ``None``: all of them. By default those of
        :meth:`chart_coordinates`: the normal of a state manifold (a unit quaternion's scalar
        part) is a mode neither stabilisable nor detectable. A problem with another such
        mode names the coordinates without it."""
        return self.chart_coordinates()

    def chart_coordinates(self) -> np.ndarray | None:
        """Orthonormal columns ``C`` ``(n, r)`` whose coordinates ``z = Cᵀx`` chart the states
        near ``x_f`` when the dynamics keep them on an ``r``-dimensional manifold (a unit
        quaternion's sphere), with :meth:`lift` back to the state; ``None`` (the default): the
        state is free. The closed-loop tests find equilibria and eigenvalues in the chart."""
        return None

    def lift(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The state ``x`` ``(n,)`` on the manifold with chart coordinates ``z`` ``(r,)``, and
        ``∂x/∂z`` ``(n, r)``; only for a problem with :meth:`chart_coordinates`."""
        raise NotImplementedError(f"{self.name} has no state manifold to lift to")

    def constraint_violation(self, x: np.ndarray) -> np.ndarray:
        """How far each state is off the manifold of :meth:`chart_coordinates`, ``(N,)``
        (zero for a free state)."""
        return np.zeros(as_batch(x, self.n_states, "x").shape[0])

    def project(self, x: np.ndarray) -> np.ndarray:
        """The states moved onto that manifold, ``(N, n)`` (a free state is left as it is)."""
        return as_batch(x, self.n_states, "x")

    def dynamics_vjp(self, x: np.ndarray, u: np.ndarray, lam: np.ndarray) -> np.ndarray:
        """``(∂f/∂x)^T λ``, shape ``(N, n)``; override to avoid forming ``∂f/∂x``."""
        return np.einsum("nki,nk->ni", self.jac_x(x, u), lam)

    def control_cross_curvature(self, x: np.ndarray, u: np.ndarray, lam: np.ndarray) -> np.ndarray:
        """``Σ_k λ_k ∂²f_k/∂x∂u``, shape ``(N, n, m)``; zero for control-affine ``B(x) = B``."""
        return np.zeros((x.shape[0], self.n_states, self.n_controls))

    def dynamics_enclosure(self, x: Any, u: Any) -> Any:
        """Bounds ``(N, n)`` of ``f`` over sets of states ``x`` ``(N, n)`` and controls ``u``
        ``(N, m)``, written with the operators that :class:`~src.certification.interval.
        Interval` and :class:`~src.certification.affine.Affine` share (so one method serves
        both); needed to certify a region of attraction (:mod:`src.certification`)."""
        raise NotImplementedError(f"{self.name} has no interval enclosure of its dynamics")

    def jac_x_enclosure(self, x: Any) -> Any:
        """Bounds ``(N, n, n)`` of ``∂f/∂x`` over boxes of states (the problems certified
        are control-affine with a constant input matrix, so it does not depend on ``u``)."""
        raise NotImplementedError(f"{self.name} has no interval enclosure of its Jacobian")

    def symbolic_dynamics(self, X, U):
        """``f`` on CasADi matrices whose columns are points; needed by the direct method."""
        raise NotImplementedError(f"{self.name} has no symbolic dynamics for the direct method")

    def symbolic_state_cost(self, X):
        """``q(x - x_f)`` per column of a CasADi matrix; needed by the direct method."""
        raise NotImplementedError(f"{self.name} has no symbolic cost for the direct method")

    @property
    def bounded(self) -> bool:
        """Whether the control has box bounds."""
        return self.u_min is not None

    # ----------------------------------------------------------------- the control
    def optimal_control(self, x: np.ndarray, lam: np.ndarray) -> np.ndarray:
        """``u*(x; λ)`` of `eq: Hamiltonian minimization condition`, shape ``(N, m)``.

        For control-affine dynamics and the quadratic control cost the minimiser is
        ``u_f - R⁻¹ (∂f/∂u)^T λ / 2``, clipped to the box bounds (exact for diagonal ``R``).
        """
        x = as_batch(x, self.n_states, "x")
        lam = as_batch(lam, self.n_states, "lam")
        fu = self.jac_u(x, np.broadcast_to(self.u_f, (x.shape[0], self.n_controls)))
        u = self.u_f - 0.5 * np.einsum("ij,njk,nk->ni", self._R_inv, fu.transpose(0, 2, 1), lam)
        if self.bounded:
            u = np.clip(u, self.u_min, self.u_max)
        return u

    def optimal_control_jac(self, x: np.ndarray, lam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(∂u*/∂x, ∂u*/∂λ)`` of :meth:`optimal_control`, shapes ``(N, m, n)`` each.

        Zero rows where a bound is active (the clipped control does not move).
        """
        x = as_batch(x, self.n_states, "x")
        lam = as_batch(lam, self.n_states, "lam")
        fu = self.jac_u(x, np.broadcast_to(self.u_f, (x.shape[0], self.n_controls)))
        du_dlam = -0.5 * np.einsum("ij,njk->nik", self._R_inv, fu.transpose(0, 2, 1))
        du_dx = np.zeros((x.shape[0], self.n_controls, self.n_states))
        if self.bounded:
            u_free = self.u_f - 0.5 * np.einsum(
                "ij,njk,nk->ni", self._R_inv, fu.transpose(0, 2, 1), lam
            )
            active = (u_free < self.u_min) | (u_free > self.u_max)
            du_dlam = np.where(active[:, :, None], 0.0, du_dlam)
        return du_dx, du_dlam

    # ------------------------------------------------------------ cost and Pontryagin
    @property
    def _R_inv(self) -> np.ndarray:
        return np.linalg.inv(self.R)

    def running_cost(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """``L(x, u)`` of `eq: quadratic cost`, shape ``(N,)``."""
        x = as_batch(x, self.n_states, "x")
        u = as_batch(u, self.n_controls, "u")
        du = u - self.u_f
        return self.state_cost(x) + np.einsum("ni,ij,nj->n", du, self.R, du)

    def running_cost_grad(self, x: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(L_x, L_u)``, shapes ``(N, n)`` and ``(N, m)``."""
        x = as_batch(x, self.n_states, "x")
        u = as_batch(u, self.n_controls, "u")
        return self.state_cost_grad(x), 2.0 * (u - self.u_f) @ self.R.T

    def hamiltonian(self, x: np.ndarray, lam: np.ndarray, u: np.ndarray) -> np.ndarray:
        """``H = L + λ^T f`` (`eq: Hamiltonian`), shape ``(N,)``."""
        x = as_batch(x, self.n_states, "x")
        return self.running_cost(x, u) + np.sum(lam * self.dynamics(x, u), axis=1)

    def costate_dynamics(self, x: np.ndarray, lam: np.ndarray, u: np.ndarray) -> np.ndarray:
        """``λ̇ = -H_x(x, λ, u)`` of `eq: BVP`, shape ``(N, n)``."""
        lx, _ = self.running_cost_grad(x, u)
        return -(lx + self.dynamics_vjp(x, u, lam))

    def hamiltonian_system(
        self, x: np.ndarray, lam: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Right-hand side of `eq: BVP` augmented with the cost-to-go ``V̇ = -L``.

        Returns ``(ẋ, λ̇, V̇, u*)`` evaluated at ``u = u*(x; λ)``.
        """
        u = self.optimal_control(x, lam)
        return (
            self.dynamics(x, u),
            self.costate_dynamics(x, lam, u),
            -self.running_cost(x, u),
            u,
        )

    def hamiltonian_jac(self, x: np.ndarray, lam: np.ndarray) -> np.ndarray:
        """Jacobian of ``[ẋ; λ̇]`` with respect to ``[x; λ]``, shape ``(N, 2n, 2n)``.

        With ``u = u*(x; λ)``: ``∂ẋ/∂x = f_x + f_u u*_x``, ``∂ẋ/∂λ = f_u u*_λ``,
        ``∂λ̇/∂x = -(H_xx + H_xu u*_x)``, ``∂λ̇/∂λ = -(f_x^T + H_xu u*_λ)``.
        """
        n = self.n_states
        u = self.optimal_control(x, lam)
        fx = self.jac_x(x, u)
        fu = self.jac_u(x, u)
        ux, ul = self.optimal_control_jac(x, lam)
        hxx = self.state_cost_hess(x) + self.costate_curvature(x, u, lam)
        hxu = self.control_cross_curvature(x, u, lam)
        jac = np.empty((x.shape[0], 2 * n, 2 * n))
        jac[:, :n, :n] = fx + fu @ ux
        jac[:, :n, n:] = fu @ ul
        jac[:, n:, :n] = -(hxx + hxu @ ux)
        jac[:, n:, n:] = -(fx.transpose(0, 2, 1) + hxu @ ul)
        return jac

    def hamiltonian_jac_blocks(
        self, x: np.ndarray, lam: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """``(A, F, d)`` with :meth:`hamiltonian_jac` ``= [[A, -F Fᵀ], [-diag(d), -Aᵀ]]``,
        or ``None`` (the default) where the Jacobian has no such form.

        The form holds for a constant input matrix, an unbounded control and a diagonal
        ``H_xx``: ``A = f_x`` ``(N, n, n)``, ``F Fᵀ = f_u R⁻¹ f_uᵀ / 2`` (``F`` ``(n, m)``),
        ``d = diag H_xx`` ``(N, n)``. The collocation solver then multiplies Jacobians with
        two ``n³`` products instead of one ``(2n)³``.
        """
        return None

    def hamiltonian_system_jac(self, x: np.ndarray, lam: np.ndarray) -> np.ndarray:
        """Jacobian of ``[ẋ; λ̇; V̇]`` with respect to ``[x; λ; V]``, shape ``(N, 2n+1, 2n+1)``.

        :meth:`hamiltonian_jac` bordered by ``∂V̇/∂(x, λ) = -(L_x + L_u u*_x, L_u u*_λ)``.
        """
        n = self.n_states
        u = self.optimal_control(x, lam)
        ux, ul = self.optimal_control_jac(x, lam)
        lx, lu = self.running_cost_grad(x, u)
        jac = np.zeros((x.shape[0], 2 * n + 1, 2 * n + 1))
        jac[:, : 2 * n, : 2 * n] = self.hamiltonian_jac(x, lam)
        jac[:, 2 * n, :n] = -(lx + np.einsum("nj,nji->ni", lu, ux))
        jac[:, 2 * n, n : 2 * n] = -np.einsum("nj,nji->ni", lu, ul)
        return jac

    # ---------------------------------------------------------------- linearisation
    def linearize(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(A, B, Q, R)`` of `eq: linearized dynamics` at ``(x_f, u_f)``; ``Q = ∂²q/∂x² / 2``.

        The factor ½ makes ``x^T Q x`` the quadratic part of ``q`` (paper's convention:
        ``q(e) ≈ e^T Q e``).
        """
        x = self.x_f[None, :]
        u = self.u_f[None, :]
        return (
            self.jac_x(x, u)[0],
            self.jac_u(x, u)[0],
            0.5 * self.state_cost_hess(x)[0],
            self.R.copy(),
        )

    def __repr__(self) -> str:
        params = ", ".join(f"{k}={v!r}" for k, v in self.config().items() if k != "name")
        return f"{type(self).__name__}({params})"
