"""A linear-quadratic problem, whose optimal feedback is LQR: closed forms for the tests."""

import numpy as np

from src.problems.base import OptimalControlProblem


class LinearQuadratic(OptimalControlProblem):
    """``ẋ = Ax + Bu``, ``L = x^T Q x + u^T R u``: the BVP's closed form is LQR."""

    name = "linear_quadratic"
    n_states, n_controls = 3, 1

    def __init__(self, weights=None):
        self.A = np.array([[0.3, 1.0, 0.0], [0.0, -0.5, 1.0], [0.2, 0.0, -1.0]])
        self.B = np.array([[0.0], [0.0], [1.0]])
        self.Qm = np.diag([1.0, 0.5, 0.25])
        self.R = np.array([[0.7]])
        self.x_f, self.u_f = np.zeros(3), np.zeros(1)
        self.weights = np.ones(3) if weights is None else np.asarray(weights, dtype=float)

    def config(self):
        return {"name": self.name}

    def dynamics(self, x, u):
        return x @ self.A.T + u @ self.B.T

    def jac_x(self, x, u):
        return np.broadcast_to(self.A, (x.shape[0], 3, 3)).copy()

    def jac_u(self, x, u):
        return np.broadcast_to(self.B, (x.shape[0], 3, 1)).copy()

    def state_cost(self, x):
        return np.einsum("ni,ij,nj->n", x, self.Qm, x)

    def state_cost_grad(self, x):
        return 2 * x @ self.Qm

    def state_cost_hess(self, x):
        return np.broadcast_to(2 * self.Qm, (x.shape[0], 3, 3)).copy()

    def costate_curvature(self, x, u, lam):
        return np.zeros((x.shape[0], 3, 3))

    def sample_initial_conditions(self, rng, count):
        return rng.uniform(-1, 1, size=(count, 3))

    def norm(self, x):
        """A weighted Euclidean norm, ``sqrt(Σ w_i e_i²)`` (Euclidean by default)."""
        e = np.atleast_2d(x) - self.x_f
        return np.sqrt(np.sum(self.weights * e * e, axis=1))


class LinearPlant(OptimalControlProblem):
    """``ẋ = A x + B u``, ``L = |x|² + |u|²`` for any ``A``, ``B`` (a non-normal ``A`` makes a
    stable loop swing out before it settles)."""

    name = "linear_plant"

    def __init__(self, A, B):
        self.A, self.B = np.atleast_2d(A).astype(float), np.atleast_2d(B).astype(float)
        self.n_states, self.n_controls = self.B.shape
        self.R = np.eye(self.n_controls)
        self.x_f, self.u_f = np.zeros(self.n_states), np.zeros(self.n_controls)

    def config(self):
        return {"name": self.name}

    def dynamics(self, x, u):
        return x @ self.A.T + u @ self.B.T

    def jac_x(self, x, u):
        return np.broadcast_to(self.A, (x.shape[0], *self.A.shape)).copy()

    def jac_u(self, x, u):
        return np.broadcast_to(self.B, (x.shape[0], *self.B.shape)).copy()

    def state_cost(self, x):
        return np.sum(x * x, axis=1)

    def state_cost_grad(self, x):
        return 2 * x

    def state_cost_hess(self, x):
        return np.broadcast_to(2 * np.eye(self.n_states), (x.shape[0], *self.A.shape)).copy()

    def costate_curvature(self, x, u, lam):
        return np.zeros((x.shape[0], *self.A.shape))

    def sample_initial_conditions(self, rng, count):
        return rng.uniform(-1, 1, size=(count, self.n_states))


class ScalarPlant(LinearPlant):
    """``ẋ = a x + b u``, ``L = x² + u²``: delay and sampling margins in closed form."""

    name = "scalar_plant"

    def __init__(self, a=1.0, b=1.0):
        self.a, self.b = float(a), float(b)
        super().__init__([[self.a]], [[self.b]])

    def config(self):
        return {"name": self.name, "a": self.a, "b": self.b}


class LinearFeedback:
    """``û(x) = K x``."""

    def __init__(self, K):
        self.K = np.atleast_2d(np.asarray(K, dtype=float))

    def control(self, x):
        return x @ self.K.T

    def control_jacobian(self, x):
        return np.broadcast_to(self.K, (x.shape[0], *self.K.shape)).copy()
