import numpy as np
import pytest
from conftest import finite_difference_jacobian as fd
from conftest import reference_costs

from src.problems import PROBLEMS, make_problem

CASES = [("burgers", {}), ("burgers", {"n_states": 8}), ("van_der_pol", {}), ("satellite", {})]


def _points(problem, rng, count=5):
    x = problem.sample_initial_conditions(rng, count)
    u = rng.normal(size=(count, problem.n_controls)) * 0.3
    lam = rng.normal(size=(count, problem.n_states)) * 0.2
    return x, u, lam


@pytest.mark.parametrize(("name", "params"), CASES)
def test_dynamics_jacobians_match_finite_differences(name, params, rng):
    p = make_problem(name, **params)
    x, u, _ = _points(p, rng)
    np.testing.assert_allclose(
        p.jac_x(x, u), fd(lambda z: p.dynamics(z, u), x), rtol=1e-6, atol=1e-6
    )
    np.testing.assert_allclose(
        p.jac_u(x, u), fd(lambda w: p.dynamics(x, w), u), rtol=1e-6, atol=1e-7
    )


@pytest.mark.parametrize(("name", "params"), CASES)
def test_dynamics_vjp_is_the_transposed_jacobian(name, params, rng):
    p = make_problem(name, **params)
    x, u, lam = _points(p, rng)
    expected = np.einsum("nki,nk->ni", p.jac_x(x, u), lam)
    np.testing.assert_allclose(p.dynamics_vjp(x, u, lam), expected, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize(("name", "params"), CASES)
def test_cost_derivatives_match_finite_differences(name, params, rng):
    p = make_problem(name, **params)
    x, u, lam = _points(p, rng)
    lx, lu = p.running_cost_grad(x, u)
    np.testing.assert_allclose(lx, fd(lambda z: p.running_cost(z, u)[:, None], x)[:, 0], atol=1e-8)
    np.testing.assert_allclose(lu, fd(lambda w: p.running_cost(x, w)[:, None], u)[:, 0], atol=1e-8)
    np.testing.assert_allclose(p.state_cost_hess(x), fd(p.state_cost_grad, x), atol=1e-7)
    # λ̇ = -H_x and the costate curvature Σ λ_k ∂²f_k/∂x² as derivatives of the Hamiltonian.
    np.testing.assert_allclose(
        p.costate_dynamics(x, lam, u),
        -fd(lambda z: p.hamiltonian(z, lam, u)[:, None], x)[:, 0],
        atol=1e-7,
    )
    curvature = fd(lambda z: np.einsum("nki,nk->ni", p.jac_x(z, u), lam), x)
    np.testing.assert_allclose(p.costate_curvature(x, u, lam), curvature, atol=1e-6)


@pytest.mark.parametrize(("name", "params"), CASES)
def test_hamiltonian_system_jacobian_matches_finite_differences(name, params, rng):
    p = make_problem(name, **params)
    x, _, lam = _points(p, rng)
    if p.bounded:  # keep away from the kink of the clipped control
        lam = lam * 0.1
    n = p.n_states
    y = np.hstack([x, lam])

    def field(z):
        dx, dl, dv, _ = p.hamiltonian_system(z[:, :n], z[:, n:])
        return np.hstack([dx, dl, dv[:, None]])

    jac = p.hamiltonian_system_jac(x, lam)
    np.testing.assert_allclose(jac[:, :, : 2 * n], fd(field, y), rtol=1e-6, atol=1e-6)
    assert np.all(jac[:, :, 2 * n] == 0.0)


@pytest.mark.parametrize(("name", "params"), CASES)
def test_optimal_control_minimises_the_hamiltonian(name, params, rng):
    p = make_problem(name, **params)
    x, _, lam = _points(p, rng, count=20)
    lam = lam * 30.0  # large costates drive the Van der Pol control onto its bound
    u_star = p.optimal_control(x, lam)
    h_star = p.hamiltonian(x, lam, u_star)
    for _ in range(20):
        u = u_star + rng.normal(scale=0.1, size=u_star.shape)
        if p.bounded:
            u = np.clip(u, p.u_min, p.u_max)
        assert np.all(p.hamiltonian(x, lam, u) >= h_star - 1e-12)
    ux, ul = p.optimal_control_jac(x, lam)
    np.testing.assert_allclose(ul, fd(lambda z: p.optimal_control(x, z), lam), atol=1e-6)
    assert np.all(ux == 0.0)


def test_burgers_matches_spec_and_reference_norms():
    p = make_problem("burgers")
    A, B, Q, R = p.linearize()
    assert A.shape == (64, 64) and B.shape == (64, 2)
    assert np.max(np.linalg.eigvals(A).real) == pytest.approx(0.40, abs=0.005)
    assert np.isclose(p.weights.sum() + 2 / 65**2, 2.0)  # Clenshaw–Curtis weights integrate 1
    np.testing.assert_allclose(Q, np.diag(p.weights))
    np.testing.assert_allclose(R, 0.5 * np.eye(2))
    for case in reference_costs()["burgers"]:
        assert p.norm(np.array(case["x0"]))[0] == pytest.approx(case["norm"], rel=1e-12)


def test_burgers_second_derivative_operator_is_the_full_grid_square():
    p = make_problem("burgers", n_states=16)
    xi = p.xi
    # D2 of the full grid differentiates polynomials vanishing at ±1 exactly.
    v = (1 - xi**2) * xi**3
    d2 = -20 * xi**3 + 6 * xi
    np.testing.assert_allclose(p.D2 @ v, d2, atol=1e-9)
    np.testing.assert_allclose(p.D @ v, 3 * xi**2 - 5 * xi**4, atol=1e-10)


def test_initial_conditions_follow_the_distributions(rng):
    burgers = make_problem("burgers")
    x0 = burgers.sample_initial_conditions(rng, 50)
    assert x0.shape == (50, 64)
    np.testing.assert_allclose(x0, -x0[:, ::-1], atol=1e-12)  # odd sine series on a symmetric grid
    vdp = make_problem("van_der_pol")
    z = vdp.sample_initial_conditions(rng, 500)
    assert np.all(np.abs(z) <= [3, 4]) and np.abs(z).max(axis=0)[1] > 3.5


def test_unknown_problem_and_bad_parameters_are_clear_errors():
    with pytest.raises(ValueError, match=r"unknown problem 'pendulum'.*burgers"):
        make_problem("pendulum")
    with pytest.raises(ValueError, match=r"unknown problem settings: viscosity \(known: beta"):
        make_problem("burgers", viscosity=1.0)
    with pytest.raises(ValueError, match=r"problem\.n_states: Burgers needs at least 2 nodes"):
        make_problem("burgers", n_states=1)
    with pytest.raises(ValueError, match=r"problem\.mu: must be a number, got 'abc'"):
        make_problem("van_der_pol", mu="abc")
    with pytest.raises(ValueError, match=r"problem\.u_max: must be positive"):
        make_problem("van_der_pol", u_max=0)
    assert set(PROBLEMS) >= {"burgers", "van_der_pol"}


#: The derivatives a problem may leave to the base class's central differences.
DEFAULTED = ("jac_x", "jac_u", "state_cost_grad", "state_cost_hess", "costate_curvature")


@pytest.mark.parametrize(("name", "params"), CASES)
def test_the_default_derivatives_agree_with_each_problems_closed_forms(name, params, rng):
    from src.problems.base import OptimalControlProblem as Base

    p = make_problem(name, **params)
    x, u, lam = _points(p, rng)
    first = {"jac_x": (x, u), "jac_u": (x, u), "state_cost_grad": (x,)}
    for method, args in first.items():
        closed, default = getattr(p, method)(*args), getattr(Base, method)(p, *args)
        scale = np.abs(closed).max()
        np.testing.assert_allclose(default, closed, rtol=0, atol=1e-8 * max(scale, 1.0))
    second = {"state_cost_hess": (x,), "costate_curvature": (x, u, lam)}
    for method, args in second.items():
        closed, default = getattr(p, method)(*args), getattr(Base, method)(p, *args)
        scale = np.abs(closed).max()
        np.testing.assert_allclose(default, closed, rtol=0, atol=1e-6 * max(scale, 1.0))


def test_a_problem_of_dynamics_and_cost_alone_solves_the_same_bvps(rng):
    """Van der Pol given only ``f`` and ``q`` (every derivative from the defaults): the same
    optimal costs from the same initial conditions as with its closed forms."""
    from src.control import solve_lqr
    from src.data.indirect import IndirectSettings
    from src.data.solver import make_solver
    from src.problems.base import OptimalControlProblem
    from src.problems.van_der_pol import VanDerPol

    closed = VanDerPol()

    class DynamicsAndCost(OptimalControlProblem):
        name, n_states, n_controls = "van_der_pol", closed.n_states, closed.n_controls
        x_f, u_f, R, u_min, u_max = closed.x_f, closed.u_f, closed.R, closed.u_min, closed.u_max

        def dynamics(self, x, u):
            return closed.dynamics(x, u)

        def state_cost(self, x):
            return closed.state_cost(x)

        def sample_initial_conditions(self, rng, count):
            return closed.sample_initial_conditions(rng, count)

        def config(self):
            return closed.config()

    plain = DynamicsAndCost()
    assert all(getattr(DynamicsAndCost, m) is getattr(OptimalControlProblem, m) for m in DEFAULTED)
    x0 = closed.sample_initial_conditions(rng, 3)
    costs = {}
    for problem in (closed, plain):
        solver = make_solver(problem, solve_lqr(problem), IndirectSettings())
        costs[problem is plain] = [solver.solve(x).V[0] for x in x0]
    np.testing.assert_allclose(costs[True], costs[False], rtol=1e-6)
