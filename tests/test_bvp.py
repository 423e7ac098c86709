import numpy as np
import pytest
from conftest import reference_costs
from linear_quadratic import LinearQuadratic

from src.config import solver_settings
from src.control import solve_lqr
from src.data.checks import trajectory_failures
from src.data.collocation import initial_layer, solve_collocation
from src.data.indirect import IndirectSettings
from src.data.solver import make_solver, solver_settings_from_dict
from src.data.trajectory import BVPFailure, lqr_warm_start
from src.problems import make_problem

REFERENCE = reference_costs()


@pytest.mark.parametrize("backend", ["riccati", "scipy"])
def test_linear_quadratic_bvp_is_lqr(backend, rng):
    p = LinearQuadratic()
    lqr = solve_lqr(p)
    solver = make_solver(
        p,
        lqr,
        IndirectSettings(backend=backend, tol=1e-6, horizon_initial=20.0, horizon_max=80.0),
    )
    for x0 in p.sample_initial_conditions(rng, 3):
        traj = solver.solve(x0)
        scale = np.abs(traj.lam).max()
        np.testing.assert_allclose(traj.lam, lqr.costate(traj.x), atol=1e-5 * scale)
        np.testing.assert_allclose(traj.V, lqr.value(traj.x), rtol=1e-5, atol=1e-7 * traj.V[0])
        np.testing.assert_allclose(traj.u, lqr.control(traj.x), atol=1e-5 * np.abs(traj.u).max())


def _assert_accepted(problem, traj, x0):
    L = problem.running_cost(traj.x, traj.u)
    H = problem.hamiltonian(traj.x, traj.lam, traj.u)
    assert np.abs(H).max() <= 1e-4 * L[0]
    np.testing.assert_allclose(traj.x[0], x0, atol=1e-10)
    assert abs(traj.V[0] - np.trapezoid(L, traj.t)) <= 1e-3 * traj.V[0]
    assert np.all(np.diff(traj.t) > 0) and np.all(np.diff(traj.V) <= 1e-12)


@pytest.mark.parametrize(("name", "params"), [("van_der_pol", {}), ("burgers", {"n_states": 16})])
def test_accepted_trajectories_pass_the_checks(name, params, rng):
    p = make_problem(name, **params)
    lqr = solve_lqr(p)
    solver = make_solver(p, lqr, solver_settings(name))
    for x0 in p.sample_initial_conditions(rng, 4):
        traj = solver.solve(x0)
        _assert_accepted(p, traj, x0)
        # the cut: only the last sample is at steady state
        L = p.running_cost(traj.x, traj.u)
        assert np.all(L[:-1] >= 1e-5)


def test_van_der_pol_reproduces_reference_costs():
    p = make_problem("van_der_pol")
    solver = make_solver(p, solve_lqr(p), solver_settings("van_der_pol"))
    for case in REFERENCE["van_der_pol"]:
        traj = solver.solve(np.array(case["x0"]))
        assert traj.V[0] == pytest.approx(case["V0"], rel=1e-5)
        np.testing.assert_allclose(traj.lam[0], case["lambda0"], rtol=1e-4, atol=1e-4)


@pytest.mark.slow
def test_burgers_reproduces_reference_costs_and_beats_lqr():
    p = make_problem("burgers")
    lqr = solve_lqr(p)
    solver = make_solver(p, lqr, solver_settings("burgers"))
    for case in REFERENCE["burgers"]:
        x0 = np.array(case["x0"])
        traj = solver.solve(x0)
        _assert_accepted(p, traj, x0)
        assert traj.V[0] == pytest.approx(case["V0"], rel=1e-6)
        lam0 = np.array(case["lambda0"])
        assert np.abs(traj.lam[0] - lam0).max() <= 1e-4 * np.abs(lam0).max()
        assert traj.info["J_lqr"] == pytest.approx(case["J_lqr"], rel=1e-5)
        assert traj.V[0] < case["J_lqr"]


@pytest.mark.slow
def test_direct_and_indirect_solvers_agree_on_burgers():
    p = make_problem("burgers")
    lqr = solve_lqr(p)
    indirect = make_solver(p, lqr, solver_settings("burgers"))
    direct = make_solver(p, lqr, solver_settings("burgers", "direct"))
    x0 = np.array(REFERENCE["burgers"][1]["x0"])
    a, b = indirect.solve(x0), direct.solve(x0)
    _assert_accepted(p, b, x0)
    assert a.V[0] == pytest.approx(b.V[0], rel=1e-6)
    scale = np.abs(a.lam[0]).max()
    np.testing.assert_allclose(a.lam[0], b.lam[0], atol=1e-4 * scale)
    np.testing.assert_allclose(a.u[0], b.u[0], atol=1e-4 * np.abs(a.u[0]).max())
    # along the trajectories: the direct samples against the indirect solution interpolated
    for i in range(p.n_states):
        lam_a = np.interp(b.t, a.t, a.lam[:, i])
        keep = b.t <= a.t[-1]
        np.testing.assert_allclose(b.lam[keep, i], lam_a[keep], atol=2e-3 * scale)


def test_direct_and_indirect_agree_on_van_der_pol_unsaturated():
    p = make_problem("van_der_pol")
    lqr = solve_lqr(p)
    x0 = np.array([0.3, 0.2])
    a = make_solver(p, lqr, solver_settings("van_der_pol")).solve(x0)
    assert np.abs(a.u).max() < 0.9  # the control stays inside its bounds
    b = make_solver(p, lqr, solver_settings("van_der_pol", "direct")).solve(x0)
    assert a.V[0] == pytest.approx(b.V[0], rel=1e-6)
    np.testing.assert_allclose(a.lam[0], b.lam[0], rtol=1e-4, atol=1e-6)
    np.testing.assert_allclose(a.u[0], b.u[0], rtol=1e-4, atol=1e-6)


def test_the_direct_defaults_pass_their_checks_on_van_der_pol_test_conditions():
    """conf/solver_defaults/direct/van_der_pol.yaml: the direct solver accepts the test set's
    first initial conditions (its Hamiltonian and quadrature checks) and agrees with the
    indirect solver on V(x0); 60 intervals, the default, rejects most of them."""
    from src.data.dataset import DatasetSpec
    from src.data.generate import trajectory_rng

    p = make_problem("van_der_pol")
    lqr = solve_lqr(p)
    spec = DatasetSpec(p, "test", 0, solver_settings("van_der_pol"))
    x0s = [spec.initial_condition(trajectory_rng(0, "test", i)) for i in range(5)]
    indirect = make_solver(p, lqr, solver_settings("van_der_pol"))
    direct = make_solver(p, lqr, solver_settings("van_der_pol", "direct"))
    assert direct.settings.intervals == 360
    for x0 in x0s:
        a, b = indirect.solve(x0), direct.solve(x0)  # b: accepted, or BVPFailure
        assert b.V[0] == pytest.approx(a.V[0], rel=1e-6)
    coarse = make_solver(p, lqr, solver_settings("van_der_pol", "direct", intervals=60))
    rejected = 0
    for x0 in x0s:
        try:
            coarse.solve(x0)
        except BVPFailure:
            rejected += 1
    assert rejected >= 3


def test_riccati_and_scipy_backends_agree():
    p = make_problem("van_der_pol")
    lqr = solve_lqr(p)
    x0 = np.array([1.0, 2.0])
    a = make_solver(p, lqr, solver_settings("van_der_pol", backend="riccati", tol=1e-6)).solve(x0)
    b = make_solver(p, lqr, solver_settings("van_der_pol", backend="scipy", tol=1e-6)).solve(x0)
    assert a.V[0] == pytest.approx(b.V[0], rel=1e-6)
    np.testing.assert_allclose(a.lam[0], b.lam[0], rtol=1e-5)


def test_warm_start_is_the_lqr_closed_loop():
    p = make_problem("burgers", n_states=16)
    lqr = solve_lqr(p)
    x0 = p.sample_initial_conditions(np.random.default_rng(0), 1)[0]
    warm, J = lqr_warm_start(p, lqr, x0, 30.0, rtol=1e-8, atol=1e-12)
    np.testing.assert_allclose(warm.lam, lqr.costate(warm.x))
    assert J == warm.V[0] + lqr.value(warm.x[-1])[0] and warm.V[-1] == 0.0
    # A failing solution is reported, not accepted: corrupt V(0).
    solver = make_solver(p, lqr, solver_settings("burgers"))
    traj = solver.solve(x0)
    traj.V = traj.V * 1.1
    failures = trajectory_failures(p, traj, x0, J)
    assert any("trapezoidal" in f for f in failures)


def test_initial_layer_is_geometric_and_joins_the_mesh():
    t = np.concatenate([[0.0], np.linspace(0.01, 10.0, 40)])
    y = np.stack([np.cos(t), np.sin(t)], axis=1)
    new_t, new_y = initial_layer(t, y, 1e-6, 1.5)
    steps = np.diff(new_t)
    layer = np.flatnonzero(new_t < 0.01)[-1]
    assert steps[0] == pytest.approx(1e-6)
    np.testing.assert_allclose(steps[1:layer] / steps[: layer - 1], 1.5)
    assert steps.min() > 0 and steps.max() <= np.diff(t).max()
    kept = np.isin(new_t, t)
    np.testing.assert_array_equal(new_y[kept], y[np.isin(t, new_t)])
    assert new_t[-1] == t[-1] and np.all(new_y[0] == y[0])


@pytest.mark.slow
def test_initial_layer_damps_stiff_modes_on_burgers():
    """Without the layer the undamped stiff modes of x0 force a fine mesh all along."""
    p = make_problem("burgers")
    lqr = solve_lqr(p)
    n = p.n_states
    x0 = np.array(REFERENCE["burgers"][0]["x0"])

    def field(y):
        dx, dl, dv, _ = p.hamiltonian_system(y[:, :n], y[:, n:])
        return np.hstack([dx, dl]), -dv

    def jac(y):
        return p.hamiltonian_jac(y[:, :n], y[:, n:])

    warm, _ = lqr_warm_start(p, lqr, x0, 30.0, rtol=1e-4, atol=1e-12)
    t, y = warm.t, np.hstack([warm.x, warm.lam])
    plain = solve_collocation(field, jac, t, y, x0, tol=1e-4)
    layered = solve_collocation(field, jac, *initial_layer(t, y, 1e-6), x0, tol=1e-4)
    assert plain.converged and layered.converged
    assert layered.V[0] == pytest.approx(plain.V[0], rel=1e-6)
    tail = plain.t > 15.0
    assert np.count_nonzero(layered.t > 15.0) < 0.5 * np.count_nonzero(tail)
    assert layered.t.size < 0.7 * plain.t.size


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"initial_layer_step": -1.0}, r"solver\.initial_layer_step: must be >= 0"),
        ({"initial_layer_growth": 1.0}, r"solver\.initial_layer_growth: must exceed 1"),
        ({"tol": 1e-14}, r"solver\.tol: must lie in \[1e-10, 1\)"),
        ({"tol": 2.0}, r"solver\.tol: must lie in"),
        ({"tol": "abc"}, r"solver\.tol: must be a number, got 'abc'"),
        ({"max_nodes": 99.5}, r"solver\.max_nodes: must be an integer"),
        ({"method": "shooting"}, r"solver\.method: must be one of indirect, direct"),
        ({"backend": "magic"}, r"solver\.backend: must be one of riccati, scipy"),
        ({"horizon_factor": 1.0}, r"solver\.horizon_factor: must exceed 1"),
        ({"steady_tol": -1e-5}, r"solver\.steady_tol: must be positive"),
        ({"cut_tol": 0.0}, r"solver\.cut_tol: must be positive"),
        ({"warm_start_rtol": -1.0}, r"solver\.warm_start_rtol: must lie in \(0, 1\)"),
        ({"horizon_max": 10.0}, r"solver\.horizon_max: must be at least horizon_initial"),
        ({"intervals": 80}, r"unknown indirect solver settings: intervals"),
        ({"method": "direct", "tol": 1e-4}, r"unknown direct solver settings: tol"),
        ({"method": "direct", "intervals": 0}, r"solver\.intervals: must be at least 1"),
    ],
)
def test_bad_solver_settings_are_clear_errors(kwargs, match):
    with pytest.raises(ValueError, match=match):
        solver_settings_from_dict(kwargs)


@pytest.mark.parametrize("n", [8, 64])
def test_hamiltonian_blocks_are_the_dense_jacobian(n, rng):
    from src.data.collocation import HamiltonianBlocks

    p = make_problem("burgers", n_states=n)
    x = p.sample_initial_conditions(rng, 4)
    blocks = [
        HamiltonianBlocks(*p.hamiltonian_jac_blocks(x, rng.standard_normal((4, n))))
        for _ in range(2)
    ]
    dense = [b.dense() for b in blocks]
    lam = rng.standard_normal((4, n))
    np.testing.assert_allclose(
        HamiltonianBlocks(*p.hamiltonian_jac_blocks(x, lam)).dense(),
        p.hamiltonian_jac(x, lam),
        rtol=0,
        atol=1e-13,
    )
    a, b, c = (rng.random((4, 1, 1)) for _ in range(3))
    expected = np.eye(2 * n) + a * dense[0] + b * dense[1] + c * dense[0] @ dense[1]
    got = blocks[0].affine_product(blocks[1], a, b, c)
    assert np.abs(got - expected).max() <= 1e-14 * np.abs(expected).max()
    assert make_problem("van_der_pol").hamiltonian_jac_blocks(x[:, :2], lam[:, :2]) is None


def test_structured_and_dense_jacobians_give_the_same_trajectory():
    class DenseBurgers(type(make_problem("burgers"))):
        def hamiltonian_jac_blocks(self, x, lam):
            return None

    x0 = make_problem("burgers", n_states=16).sample_initial_conditions(
        np.random.default_rng(5), 1
    )[0]
    trajs = []
    for p in (make_problem("burgers", n_states=16), DenseBurgers(n_states=16)):
        trajs.append(make_solver(p, solve_lqr(p), solver_settings("burgers")).solve(x0))
    assert trajs[0].t.shape == trajs[1].t.shape
    np.testing.assert_allclose(trajs[0].V, trajs[1].V, rtol=1e-10, atol=1e-14)
    np.testing.assert_allclose(trajs[0].lam, trajs[1].lam, rtol=1e-8, atol=1e-12)
