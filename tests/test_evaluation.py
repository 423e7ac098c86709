"""The closed-loop tests (protocol §4): integrator, simulator vs reference, stability,
Monte Carlo."""

import dataclasses
from dataclasses import dataclass

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.interpolate import CubicSpline
from scipy.linalg import expm

from src.config import compose_config, solver_settings
from src.control import solve_lqr
from src.data.cache import fetch, monte_carlo_set
from src.data.dataset import DatasetSpec
from src.evaluation import (
    TESTS,
    ClosedLoopTest,
    EvaluationSets,
    EvaluationSpec,
    Outcome,
    accuracy,
    evaluate,
    linear_stability,
    monte_carlo_optimality,
    monte_carlo_stability,
)
from src.models import Scaling, make_controller
from src.problems import make_problem
from src.settings import SettingsError
from src.simulation import ClosedLoop, SimulationSettings, simulate, simulate_reference
from src.simulation.radau import BatchedRadau
from src.simulation.radau_tableau import TABLEAU
from src.training import TrainSettings, train

BURGERS, VDP = solver_settings("burgers"), solver_settings("van_der_pol")


def _trained(arch, problem, data, max_iter):
    scaling = Scaling.from_data(data.x, data.lam, data.u, data.V)
    model = make_controller(arch, problem, solve_lqr(problem), scaling, seed=0)
    train(model, data, TrainSettings(max_iter=max_iter))
    return model


@pytest.fixture(scope="module")
def burgers16(tmp_path_factory):
    """Burgers with 16 states: problem, Monte Carlo set (4 ICs), training set, a trained
    u-QRnet, the cache root."""
    root = tmp_path_factory.mktemp("burgers16")
    problem = make_problem("burgers", n_states=16)
    mc = monte_carlo_set(root, _mc_spec(problem), 4, progress=False)
    data, _ = fetch(root, DatasetSpec(problem, "train", 0, BURGERS), 4, progress=False)
    return problem, mc, data, _trained("u_qrnet", problem, data, 200), root


def _mc_spec(problem, seed=0, solver=BURGERS, radius=1.2):
    return DatasetSpec.monte_carlo(problem, seed, solver, radius)


@pytest.fixture(scope="module")
def van_der_pol(van_der_pol_data, tmp_path_factory):
    """Van der Pol: problem, Monte Carlo set (4 ICs), test set, a trained λ-QRnet."""
    problem, train_set, test_set = van_der_pol_data
    mc = monte_carlo_set(
        tmp_path_factory.mktemp("vdp-mc"), _mc_spec(problem, solver=VDP), 4, progress=False
    )
    return problem, mc, test_set, _trained("lambda_qrnet", problem, train_set, 200)


def _lqr(problem):
    return make_controller("lqr", problem, solve_lqr(problem))


def _relative(a, b):
    return np.linalg.norm(a - b, axis=-1) / np.linalg.norm(b, axis=-1)


# ------------------------------------------------------------------------- the integrator
def test_radau_tableau_is_the_collocation_method():
    c, A = TABLEAU.c, TABLEAU.A
    for k in range(1, 4):  # the collocation conditions C(3): Σ_j a_ij c_j^(k-1) = c_i^k / k
        np.testing.assert_allclose(A @ c ** (k - 1), c**k / k, rtol=1e-14)
    # Hairer & Wanner's closed form of the error weights
    s6 = np.sqrt(6.0)
    np.testing.assert_allclose(TABLEAU.E, np.array([-13 - 7 * s6, -13 + 7 * s6, -1]) / 3, 1e-13)
    alpha, beta = TABLEAU.mu_complex.real, -TABLEAU.mu_complex.imag
    block = np.array([[TABLEAU.mu_real, 0, 0], [0, alpha, beta], [0, -beta, alpha]])
    np.testing.assert_allclose(TABLEAU.T @ block @ TABLEAU.TI, np.linalg.inv(A), atol=1e-12)


def test_batched_radau_solves_a_stiff_linear_system_to_its_tolerance():
    # Eigenvalues -1e4 .. -0.1 (and a rotation): each initial value takes its own steps and
    # ends at exp(M t) y0; the dense output inside the last step is as accurate.
    rng = np.random.default_rng(0)
    d = 6
    Q, _ = np.linalg.qr(rng.standard_normal((d, d)))
    y0 = rng.standard_normal((5, d)) * np.logspace(0, 2, 5)[:, None]
    D = np.diag(-np.logspace(-1, 4, d))
    D[0, 1], D[1, 0] = 1.0, -1.0
    M = Q @ D @ Q.T
    lam, V = np.linalg.eig(M)
    coef = np.linalg.solve(V, y0.T).T  # y(t) = V diag(exp(λt)) V⁻¹ y0

    def exact(t, which):
        return (np.exp(np.outer(t, lam)) * coef[which]) @ V.T

    integ = BatchedRadau(
        lambda t, y: y @ M.T,
        lambda t, y: np.broadcast_to(M, (len(y), d, d)).copy(),
        0.0,
        y0,
        3.0,
        rtol=1e-9,
        atol=1e-12,
    )
    ends, steps = {}, {}
    while integ.n_active:
        accepted, failed = integ.step()
        assert not failed.any()
        mid = 0.5 * (integ.state.t_old + integ.state.t)
        acc = np.flatnonzero(accepted)
        np.testing.assert_allclose(
            integ.dense(acc, mid[acc]),
            exact(mid[acc], integ.state.index[acc]).real,
            rtol=1e-6,
            atol=1e-8,
        )
        done = integ.state.t >= 3.0
        for k in np.flatnonzero(done):
            ends[integ.state.index[k]], steps[integ.state.index[k]] = (
                integ.state.y[k].copy(),
                integ.state.n_steps[k],
            )
        integ.remove(done)
    got = np.array([ends[i] for i in range(5)])
    assert np.max(_relative(got, exact(np.full(5, 3.0), np.arange(5)).real)) < 1e-7
    np.testing.assert_allclose(expm(3.0 * M) @ y0[0], exact(np.array([3.0]), [0])[0].real)
    assert len(set(steps.values())) > 1  # the step sizes really are per trajectory


def test_batched_radau_restarted_at_samples_with_equal_steps_is_the_same_solution():
    """A sampled-data run's use of the integrator: restarted every 0.05 (once with the state
    kept, so the exact solution is known), trajectories parked as they arrive, equal steps
    per interval. It ends at exp(3M) y0 to tolerance, lands on every sample time, and reuses
    its factorisations on most steps."""
    rng = np.random.default_rng(1)
    d = 4
    Q, _ = np.linalg.qr(rng.standard_normal((d, d)))
    M = Q @ np.diag(-np.logspace(-1, 1, d)) @ Q.T  # steps longer than a sample once settled
    y0 = rng.standard_normal((3, d))
    integ = BatchedRadau(
        lambda t, y: y @ M.T,
        lambda t, y: np.broadcast_to(M, (len(y), d, d)).copy(),
        0.0, y0, 0.05, rtol=1e-7, atol=1e-10, even_steps=True,
    )  # fmt: skip
    factorised = 0
    original = integ._factorize

    def counting(which, h):
        nonlocal factorised
        factorised += int(np.sum(which))
        original(which, h)

    integ._factorize = counting
    for k in range(60):
        t1 = 0.05 * (k + 1)
        if k:
            integ.restart(t1, integ.state.y.copy())
        parked = []
        while integ.n_active:
            accepted, failed = integ.step()
            assert not failed.any()
            arrived = accepted & (integ.state.t >= t1 - 1e-9 * 0.05)
            parked.append(integ.take_out(arrived))
        integ.put_back(parked)
        np.testing.assert_allclose(integ.state.t, t1, rtol=1e-9)
    order = np.argsort(integ.state.index)
    exact = y0 @ expm(3.0 * M).T
    assert np.max(_relative(integ.state.y[order], exact)) < 1e-6
    assert factorised < 0.2 * integ.state.n_steps.sum()
    with pytest.raises(ValueError, match="not after"):
        integ.restart(2.9)
    # parked all at once and put back: the same trajectories, in the same order
    before = integ.state
    parked = integ.take_out(np.ones(3, dtype=bool))
    assert integ.n_active == 0 and parked is before
    integ.put_back([parked])
    assert integ.state is before
    first = integ.take_out(np.array([False, True, False]))
    second = integ.take_out(np.ones(2, dtype=bool))
    integ.put_back([first, second])
    np.testing.assert_array_equal(integ.state.index, before.index[[1, 0, 2]])
    np.testing.assert_array_equal(integ.state.y, before.y[[1, 0, 2]])


# ---------------------------------------------------------- simulator against the reference
@pytest.mark.slow
@pytest.mark.parametrize("case", ["burgers16", "van_der_pol"])
@pytest.mark.parametrize("which", ["lqr", "trained"])
def test_batched_simulator_matches_the_reference_integrator(case, which, request):
    problem, mc, _, model = request.getfixturevalue(case)[:4]
    controller = _lqr(problem) if which == "lqr" else model
    loop = ClosedLoop.feedback(problem, controller)
    x0 = mc.x0[:2]
    fast = simulate(loop, x0, SimulationSettings(rtol=1e-8, atol=1e-10))  # the method's accuracy
    ref = simulate_reference(loop, x0)
    assert list(fast.status) == list(ref.status) == ["converged"] * 2
    # the steady state is located inside the step, so the final states are comparable; at
    # ‖x‖ ~ 1e-5 the integrators' atol sets their difference, so it is measured on the
    # trajectory's scale, ‖x0‖
    gap = np.linalg.norm(fast.x_final - ref.x_final, axis=1) / np.linalg.norm(x0, axis=1)
    assert np.max(gap) < 1e-9
    np.testing.assert_allclose(fast.cost, ref.cost, rtol=1e-8)
    np.testing.assert_allclose(fast.t_final, ref.t_final, rtol=1e-5)
    f_end = np.linalg.norm(loop.dynamics(fast.t_final, fast.x_final), axis=1)
    np.testing.assert_allclose(f_end, 1e-5, rtol=1e-6)


# ------------------------------------------------------------------------ linear stability
@pytest.mark.parametrize("name,params", [("burgers", {"n_states": 16}), ("van_der_pol", {})])
def test_lqr_equilibrium_is_the_goal_with_the_lqr_spectrum(name, params):
    problem = make_problem(name, **params)
    lqr = solve_lqr(problem)
    result = linear_stability(problem, _lqr(problem))
    assert result.converged and result.stable
    assert result.distance < 1e-12
    np.testing.assert_allclose(result.equilibrium, problem.x_f, atol=1e-12)
    expected = np.linalg.eigvals(lqr.closed_loop_matrix)
    expected = expected[np.argsort(-expected.real, kind="stable")]
    np.testing.assert_allclose(
        np.sort_complex(result.eigenvalues), np.sort_complex(expected), rtol=1e-10, atol=1e-10
    )
    assert result.max_real == pytest.approx(expected[0].real, rel=1e-10)
    assert result.max_real < 0


def test_an_offset_moves_the_equilibrium_by_the_right_amount():
    # Van der Pol under u = d - K x: at rest x2 = 0 and -x1 + b(d - K1 x1) = 0, so
    # x̄ = (b d / (1 + b K1), 0) exactly.
    problem = make_problem("van_der_pol")
    controller = _lqr(problem)
    d = 0.3
    controller.u_f.fill_(d)
    b, K1 = problem.b, solve_lqr(problem).K[0, 0]
    x_bar = np.array([b * d / (1 + b * K1), 0.0])
    result = linear_stability(problem, controller)
    assert result.converged
    np.testing.assert_allclose(result.equilibrium, x_bar, rtol=1e-12, atol=1e-14)
    assert result.distance == pytest.approx(np.linalg.norm(x_bar), rel=1e-12)
    assert result.distance > 0.05


def test_a_destabilising_controller_is_unstable_and_diverges_without_crashing():
    problem = make_problem("burgers", n_states=16)
    controller = _lqr(problem)
    controller.K.mul_(-1.0)  # positive feedback
    linear = linear_stability(problem, controller)
    assert linear.converged and not linear.stable and linear.max_real > 0
    x0 = problem.sample_at_norm(np.random.default_rng(0), 3, 1.2)
    sim = simulate(ClosedLoop.feedback(problem, controller), x0, SimulationSettings(t_final=50))
    assert sim.diverged.all() and not sim.converged.any()
    assert np.all(sim.final_norm > 100) and np.all(sim.t_final < 50)
    stability = monte_carlo_stability(sim)
    assert not stability.stable and stability.n_failed == 3 and stability.n_diverged == 3
    optimality = monte_carlo_optimality(sim, np.ones(3), stability.stable)
    assert np.isnan(optimality.mean) and np.isnan(optimality.median)


def test_a_controller_that_returns_nan_fails_cleanly():
    problem = make_problem("van_der_pol")

    class Broken:  # NaN once x1 > 0.5; -x1 feedback does not stabilise, so both get there
        def control(self, x):
            return np.where(x[:, :1] > 0.5, np.nan, -x[:, :1])

        def control_jacobian(self, x):
            return np.zeros((len(x), 1, 2))

    sim = simulate(ClosedLoop.feedback(problem, Broken()), np.array([[1.0, 0.0], [0.2, 0.0]]))
    assert set(sim.status) <= {"failed", "diverged"}
    assert not monte_carlo_stability(sim).stable


def test_a_failed_root_search_is_reported_not_stable():
    # u = 1 + x1/b cancels the spring: ẋ2 = μ(1 - x1²)x2 + b has no zero, so no equilibrium.
    problem = make_problem("van_der_pol")

    class NoEquilibrium:
        def control(self, x):
            return 1.0 + x[:, :1] / problem.b

        def control_jacobian(self, x):
            jac = np.zeros((len(x), 1, 2))
            jac[:, 0, 0] = 1.0 / problem.b
            return jac

    result = linear_stability(problem, NoEquilibrium())
    assert not result.converged and not result.stable
    assert result.residual > 1e-3 and "no equilibrium" in result.message


# ------------------------------------------------------------------------------ Monte Carlo
def test_monte_carlo_set_is_fixed_by_its_seed(burgers16, tmp_path):
    problem, mc, root = burgers16[0], burgers16[1], burgers16[4]
    again = monte_carlo_set(root, _mc_spec(problem), 4, progress=False)
    np.testing.assert_array_equal(again.x0, mc.x0)
    np.testing.assert_array_equal(again.V0, mc.V0)
    # the same draw solved from scratch in another cache is bit-identical too
    fresh = monte_carlo_set(tmp_path, _mc_spec(problem), 2, progress=False)
    np.testing.assert_array_equal(fresh.x0, mc.x0[:2])
    np.testing.assert_array_equal(fresh.V0, mc.V0[:2])
    other = monte_carlo_set(tmp_path, _mc_spec(problem, seed=1), 2, progress=False)
    assert not np.allclose(other.x0, mc.x0[:2])
    np.testing.assert_allclose(problem.norm(mc.x0), 1.2, rtol=1e-12)
    assert np.all(mc.V0 > 0)
    # V(x0) is the optimal cost: below what LQR pays from the same states
    lqr_cost = simulate(ClosedLoop.feedback(problem, _lqr(problem)), mc.x0).cost
    assert np.all(mc.V0 < lqr_cost)


def test_replayed_optimal_control_has_no_extra_cost(burgers16):
    # The BVP's optimal control u*(t), replayed open loop (interpolated in time) until the
    # data end, then LQR for the last ~1e-5 of the cost: ≈ 0 % extra over V(x0).
    problem, mc, root = burgers16[0], burgers16[1], burgers16[4]
    data, _ = fetch(root, _mc_spec(problem), 4, progress=False)
    K = solve_lqr(problem).K

    def replay(i):
        rows = data.traj == i
        spline, end = CubicSpline(data.t[rows], data.u[rows]), data.t[rows][-1]

        def control(t, x):
            return np.where((t <= end)[:, None], spline(np.minimum(t, end)), -x @ K.T)

        def control_jacobian(t, x):
            return np.where((t <= end)[:, None, None], 0.0, -K[None])

        return ClosedLoop(problem, control, control_jacobian)

    percent = []
    for i in range(len(mc.x0)):
        sim = simulate(replay(i), mc.x0[i : i + 1])
        assert sim.converged.all()
        percent.append(monte_carlo_optimality(sim, mc.V0[i : i + 1], True).mean)
    assert np.max(np.abs(percent)) < 1e-3, percent  # measured: ~2e-6 %
    # and a suboptimal controller pays more: LQR's extra cost is clearly positive
    lqr = simulate(ClosedLoop.feedback(problem, _lqr(problem)), mc.x0)
    assert monte_carlo_optimality(lqr, mc.V0, True).mean > 100 * np.max(np.abs(percent))


def test_monte_carlo_verdicts_follow_the_final_norms():
    sim = simulate(
        ClosedLoop.feedback(make_problem("van_der_pol"), _lqr(make_problem("van_der_pol"))),
        np.array([[1.0, 0.5], [-0.5, 1.0]]),
    )
    assert sim.converged.all() and np.all(sim.final_norm < 1e-4)
    assert monte_carlo_stability(sim).stable
    # one state that stops far from the goal makes the controller unstable
    sim.final_norm = np.array([1e-5, 2e-3])
    verdict = monte_carlo_stability(sim)
    assert not verdict.stable and verdict.n_failed == 1 and verdict.fraction_failed == 0.5
    assert verdict.worst_final_norm == 2e-3
    percent = monte_carlo_optimality(sim, sim.cost / 1.1, stable=True)
    np.testing.assert_allclose(percent.percent_extra_cost, 10.0)
    assert percent.mean == pytest.approx(10.0) and percent.median == pytest.approx(10.0)
    with pytest.raises(ValueError, match="optimal costs"):
        monte_carlo_optimality(sim, np.ones(3), True)


def test_initial_conditions_already_at_rest_mix_with_the_others():
    problem = make_problem("van_der_pol")
    loop = ClosedLoop.feedback(problem, _lqr(problem))
    x0 = np.array([[0.0, 0.0], [1.0, 0.5], [0.0, 0.0], [-0.5, 1.0]])
    sim = simulate(loop, x0)
    alone = simulate(loop, x0[[1, 3]])
    assert sim.converged.all()
    np.testing.assert_array_equal(sim.t_final[[0, 2]], 0.0)
    np.testing.assert_array_equal(sim.cost[[0, 2]], 0.0)
    np.testing.assert_allclose(sim.cost[[1, 3]], alone.cost, rtol=1e-12)
    np.testing.assert_allclose(sim.x_final[[1, 3]], alone.x_final, rtol=1e-12)


def test_time_limit_is_reported_as_such():
    problem = make_problem("van_der_pol")
    sim = simulate(
        ClosedLoop.feedback(problem, _lqr(problem)),
        np.array([[2.0, 0.0]]),
        SimulationSettings(t_final=1.0),
    )
    assert list(sim.status) == ["time_limit"] and sim.t_final[0] == 1.0
    assert not sim.converged[0] and not sim.diverged[0]


def test_simulations_record_trajectories_for_plots(burgers16):
    problem, mc = burgers16[:2]
    sim = simulate(ClosedLoop.feedback(problem, _lqr(problem)), mc.x0[:2], record=True)
    for k, traj in enumerate(sim.trajectories):
        assert traj.t[0] == 0 and traj.t[-1] == pytest.approx(sim.t_final[k])
        np.testing.assert_array_equal(traj.x[0], mc.x0[k])
        np.testing.assert_allclose(traj.x[-1], sim.x_final[k])
        assert np.all(np.diff(traj.t) > 0) and np.all(np.diff(traj.cost) >= 0)
        assert traj.u.shape == (len(traj.t), problem.n_controls)


def test_recorded_trajectories_are_resolved_inside_the_steps():
    problem = make_problem("van_der_pol")
    closed_loop = ClosedLoop.feedback(problem, _lqr(problem))
    settings = SimulationSettings(t_final=5.0, rtol=1e-8, atol=1e-10, loose_after=10.0)
    x0 = np.array([[2.0, 0.0]])
    steps = simulate(closed_loop, x0, settings, record=True).trajectories[0]
    dense = simulate(closed_loop, x0, settings, record=True, dense_points=6).trajectories[0]
    assert len(dense.t) == 1 + 6 * (len(steps.t) - 1)
    np.testing.assert_array_equal(dense.t[::6], steps.t)  # the same steps, points inside
    np.testing.assert_array_equal(dense.x[::6], steps.x)
    assert np.all(np.diff(dense.t) > 0)

    def field(t, x):
        return closed_loop.dynamics(np.array([t]), x[None, :])[0]

    reference = solve_ivp(
        field, (0.0, 5.0), x0[0], method="Radau", rtol=1e-12, atol=1e-12, dense_output=True
    )
    np.testing.assert_allclose(dense.x, reference.sol(dense.t).T, rtol=0, atol=1e-6)
    with pytest.raises(ValueError, match="dense_points"):
        simulate(closed_loop, x0, settings, record=True, dense_points=0)


def _free_oscillator(problem):
    """Van der Pol left alone (``u = u_f``): every state off the goal ends on the limit cycle."""
    m = problem.n_controls
    return ClosedLoop(
        problem,
        lambda _t, x: np.repeat(problem.u_f[None, :], len(x), axis=0),
        lambda _t, x: np.zeros((len(x), m, problem.n_states)),
    )


def test_the_looser_stretch_changes_nothing_that_settles_before_it():
    """Trajectories that reach their steady state before ``loose_after`` are integrated
    exactly as without the looser stretch; one still running at ``loose_after`` goes on
    from where it was to ``t_final`` (steps counted over both stretches)."""
    problem = make_problem("van_der_pol")
    x0 = np.array([[1.0, 0.5], [-0.5, 1.0]])
    loop = ClosedLoop.feedback(problem, _lqr(problem))
    plain = simulate(loop, x0, SimulationSettings(loose_after=150.0))
    assert plain.converged.all() and plain.t_final.max() < 40.0
    split = simulate(loop, x0, SimulationSettings(loose_after=40.0, loose_rtol=1e-3))
    np.testing.assert_allclose(split.x_final, plain.x_final, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(split.cost, plain.cost, rtol=1e-12)
    np.testing.assert_array_equal(split.stats.n_steps, plain.stats.n_steps)

    free = _free_oscillator(problem)
    short = SimulationSettings(t_final=4.0)
    whole = simulate(free, x0, short)
    same = dataclasses.replace(short, loose_after=2.0, loose_rtol=short.rtol, loose_atol=short.atol)
    halves = simulate(free, x0, same)
    assert list(whole.status) == list(halves.status) == ["time_limit"] * 2
    np.testing.assert_array_equal(halves.t_final, 4.0)
    np.testing.assert_allclose(halves.x_final, whole.x_final, rtol=1e-6)
    np.testing.assert_allclose(halves.cost, whole.cost, rtol=1e-7)
    first_half = simulate(free, x0, dataclasses.replace(short, t_final=2.0))
    assert np.all(halves.stats.n_steps > first_half.stats.n_steps)


@pytest.mark.slow
def test_protocol_tolerances_keep_the_reference_verdicts():
    """At the protocol's tolerances (conf/eval/paper.yaml, both stretches) the verdicts of a
    stable controller (LQR) and of one that never settles (the free oscillator: a limit
    cycle) are the reference path's; costs agree to 1e-4 and the settled final norms to 1e-2."""
    protocol = SimulationSettings(**compose_config("config")["eval"]["simulation"])
    assert protocol.loose_after < protocol.t_final
    # past the looser stretch's start, not to t = 150: the reference's 1e-10 costs minutes
    settings = dataclasses.replace(protocol, t_final=protocol.loose_after + 20.0)
    problem = make_problem("van_der_pol")
    x0 = np.array([[1.0, 0.5], [-0.5, 1.0], [0.8, -0.9]])
    lqr = ClosedLoop.feedback(problem, _lqr(problem))
    fast, ref = simulate(lqr, x0, settings), simulate_reference(lqr, x0, settings)
    assert list(fast.status) == list(ref.status) == ["converged"] * 3
    assert monte_carlo_stability(fast).stable and monte_carlo_stability(ref).stable
    np.testing.assert_allclose(fast.cost, ref.cost, rtol=1e-4)
    np.testing.assert_allclose(fast.final_norm, ref.final_norm, rtol=1e-2)
    free = _free_oscillator(problem)
    fast, ref = simulate(free, x0[:1], settings), simulate_reference(free, x0[:1], settings)
    assert list(fast.status) == list(ref.status) == ["time_limit"]
    assert monte_carlo_stability(fast).n_failed == monte_carlo_stability(ref).n_failed == 1


def test_bad_simulation_inputs_are_clear_errors():
    problem = make_problem("van_der_pol")
    loop = ClosedLoop.feedback(problem, _lqr(problem))
    with pytest.raises(ValueError, match="shape"):
        simulate(loop, np.zeros((2, 3)))
    with pytest.raises(ValueError, match="finite"):
        simulate(loop, np.array([[np.nan, 0.0]]))
    with pytest.raises(ValueError, match=r"eval\.simulation\.t_final: must be positive"):
        SimulationSettings(t_final=0)
    with pytest.raises(ValueError, match=r"eval\.simulation\.max_steps: must be at least 1"):
        SimulationSettings(max_steps=0)
    with pytest.raises(ValueError, match=r"eval\.simulation\.rtol: must be positive"):
        SimulationSettings(rtol=-1.0)
    with pytest.raises(ValueError, match=r"eval\.simulation\.f_tol: must be a number"):
        SimulationSettings(f_tol="small")
    with pytest.raises(ValueError, match="radius"):
        _mc_spec(problem, solver=VDP, radius=-1.0)


# -------------------------------------------------------------------------------- accuracy
def test_accuracy_metrics_are_the_papers_definitions(van_der_pol):
    problem, _, test_set, model = van_der_pol
    acc = accuracy(model, test_set, chunk=7)  # chunks do not change the figures
    err = np.linalg.norm(model.control(test_set.x) - test_set.u, axis=1)
    assert acc.n_points == len(test_set.x)
    assert acc.u.mean == pytest.approx(err.mean()) and acc.u.max == pytest.approx(err.max())
    assert acc.u.relative == pytest.approx(err.mean() / np.linalg.norm(test_set.u, axis=1).max())
    lam_err = np.linalg.norm(model.costate(test_set.x) - test_set.lam, axis=1)
    assert acc.lam.mean == pytest.approx(lam_err.mean())
    assert acc.V is None  # λ-QRnet has no value function
    lqr = accuracy(_lqr(problem), test_set)
    assert lqr.V is not None and lqr.u.relative > acc.u.relative
    metrics = acc.metrics()
    assert {"u_mean_l2", "u_max_l2", "u_relative_mean_l2", "lam_mean_l2"} <= set(metrics)


# ------------------------------------------------------------------------ the whole suite
def test_evaluate_runs_all_four_tests(burgers16):
    problem, mc, data, model, _ = burgers16
    report = evaluate(problem, model, EvaluationSets(data, mc))
    metrics = report.metrics()
    assert report["linear_stability"].stable and report["monte_carlo"].stability.stable
    assert metrics["locally_stable"] == 1.0 and metrics["mc_stable"] == 1.0
    assert metrics["equilibrium_distance"] < 1e-10  # u-QRnet: x_f is the equilibrium
    assert metrics["worst_final_norm"] < 1e-3
    assert np.isfinite(metrics["mean_percent_extra_cost"])
    assert set(report.seconds) == {"accuracy", "linear_stability", "monte_carlo", "total"}


# ----------------------------------------------------------------------- the registry
def test_each_registered_test_is_named_as_registered_and_after_what_it_reads():
    names = list(TESTS)
    for position, (name, test) in enumerate(TESTS.items()):
        assert test.name == name and test.config_path == f"eval.{name}"
        assert all(names.index(read) < position for read in test.after)
    assert [t.name for t in EvaluationSpec().closed_loop_tests()] == [
        "accuracy", "linear_stability", "monte_carlo"
    ]  # fmt: skip


@dataclass(frozen=True)
class _SettleTest(ClosedLoopTest):
    """A test added by one registry line: the Monte Carlo ICs whose final norm is within
    ``fraction`` of the worst one."""

    name = "settle"
    after = ("monte_carlo",)
    fraction: float = 0.5

    def run(self, bench, earlier):
        norms = earlier["monte_carlo"].simulation.final_norm
        return _Settled(float(np.mean(norms >= self.fraction * norms.max())))


@dataclass
class _Settled(Outcome):
    share: float

    def metrics(self):
        return {"settle_share": self.share}


def test_a_new_test_is_one_registry_line_and_only_its_trials_keys_change(van_der_pol, monkeypatch):
    problem, mc, test_set, model = van_der_pol
    paper = {"test_ntraj": 4, "mc_count": 4, "robustness": None}
    before = EvaluationSpec.from_config(paper).identity()
    monkeypatch.setitem(TESTS, "settle", _SettleTest)
    assert EvaluationSpec.from_config(paper).identity() == before  # no special case
    spec = EvaluationSpec.from_config({**paper, "settle": {"fraction": 0.25}})
    assert spec.tests == {"settle": _SettleTest(0.25)}
    assert spec.identity() == {**before, "settle": {"fraction": 0.25}}
    report = evaluate(problem, model, EvaluationSets(test_set, mc), None, spec.closed_loop_tests())
    norms = report["monte_carlo"].simulation.final_norm
    assert report.metrics()["settle_share"] == np.mean(norms >= 0.25 * norms.max())
    assert list(report.seconds) == [
        "accuracy", "linear_stability", "monte_carlo", "settle", "total"
    ]  # fmt: skip
    with pytest.raises(SettingsError, match=r"eval\.settle\.fraction: must be a number"):
        EvaluationSpec.from_config({"settle": {"fraction": "most"}})
    with pytest.raises(SettingsError, match=r"unknown eval\.settle settings: colour"):
        EvaluationSpec.from_config({"settle": {"colour": 1}})
    with pytest.raises(SettingsError, match=r"eval\.accuracy: a protocol test runs on every"):
        EvaluationSpec.from_config({"accuracy": {}})
    with pytest.raises(SettingsError, match=r"eval\.sette: unknown closed-loop test"):
        EvaluationSpec(tests={"sette": _SettleTest()})
    with pytest.raises(ValueError, match="settle reads monte_carlo, which has not run"):
        evaluate(problem, model, EvaluationSets(test_set, mc), None, [_SettleTest()])
