"""The sampled-data loop and the robustness margins against closed forms on a scalar plant."""

import numpy as np
import pytest
import scipy.optimize
from linear_quadratic import LinearFeedback, LinearPlant, LinearQuadratic, ScalarPlant

from src.control import solve_lqr
from src.evaluation.delay_margin import linear_delay_margin
from src.evaluation.margin_search import largest_stable, perturbable_parameters, perturbed_plant
from src.evaluation.robustness import RobustnessTest, robustness_margins
from src.problems.burgers import Burgers
from src.problems.van_der_pol import VanDerPol
from src.runtime import limited_threads
from src.simulation.closed_loop import ClosedLoop
from src.simulation.events import Status
from src.simulation.sampled_data import SampledLoop, _noise_scale, simulate_sampled
from src.simulation.simulate import SimulationSettings, simulate_reference

A, B, GAIN = 1.0, 1.0, 3.0  # ẋ = x + u, u = -3x: the closed loop decays as e^{-2t}


@pytest.fixture(autouse=True)
def one_thread():
    with limited_threads(1):
        yield


def _scalar():
    return ScalarPlant(A, B), LinearFeedback([[-GAIN]])


def _lifted_radius(h: float, d: int) -> float:
    """Spectral radius of ``x_{k+1} = Φ x_k - Γ k x_{k-d}`` on ``(x_k, …, x_{k-d})``."""
    phi, gamma = np.exp(A * h), (np.exp(A * h) - 1) / A * B
    M = np.zeros((d + 1, d + 1))
    M[0, 0] += phi
    M[0, d] -= gamma * GAIN
    M[1:, :-1] += np.eye(d)
    return float(np.max(np.abs(np.linalg.eigvals(M))))


def test_linear_delay_margin_is_the_characteristic_equations_root():
    # s - a + kb e^{-sτ} = 0 on s = jω: ω = √((kb)² - a²), τ = arccos(a / kb) / ω
    omega = np.sqrt((GAIN * B) ** 2 - A**2)
    assert linear_delay_margin([[A]], [[B]], [[-GAIN]]) == pytest.approx(
        np.arccos(A / (GAIN * B)) / omega, rel=1e-10
    )
    assert linear_delay_margin([[-2.0]], [[1.0]], [[-1.0]]) == np.inf  # |G(jω)| < 1 always
    assert linear_delay_margin([[1.0]], [[1.0]], [[-0.5]]) == 0.0  # unstable without delay
    # three states: at the margin the delayed loop's characteristic function has a root on
    # the imaginary axis
    lq = LinearQuadratic()
    K = -np.array([[2.0, 3.0, 4.0]])
    assert np.linalg.eigvals(lq.A + lq.B @ K).real.max() < 0
    tau = linear_delay_margin(lq.A, lq.B, K)

    def characteristic(w):
        return abs(np.linalg.det(1j * w * np.eye(3) - lq.A - lq.B @ K * np.exp(-1j * w * tau)))

    grid = np.geomspace(1e-3, 1e3, 20_001)
    w0 = grid[np.argmin([characteristic(w) for w in grid])]
    root = scipy.optimize.minimize_scalar(
        characteristic, bounds=(0.99 * w0, 1.01 * w0), method="bounded", options={"xatol": 1e-12}
    )
    assert root.fun < 1e-5 < 1e-2 < characteristic(0.9 * root.x)


def test_sampled_loop_is_the_lifted_discrete_system():
    """Zero-order hold, a delay of 2 samples, an actuator disturbance and gain: the states and
    costs at the sampling instants are the exact recursion's."""
    plant, controller = _scalar()
    h, d, w, g, steps = 0.05, 2, 0.1, 0.8, 60
    x0 = np.array([[1.2], [-0.7], [0.3]])
    loop = SampledLoop(period=h, delay=d, disturbance=(w,), input_gain=g)
    run = simulate_sampled(
        plant,
        controller,
        x0,
        loop,
        SimulationSettings(t_final=steps * h, rtol=1e-11, atol=1e-13, f_tol=1e-300),
        record=True,
    )
    a, b = A, B
    x, history, cost = x0[:, 0].copy(), [x0[:, 0]] * (d + 1), np.zeros(3)
    for k in range(steps):
        v = g * (-GAIN * history[0] + w)
        c, e = x + b * v / a, -b * v / a
        cost += (
            c * c * np.expm1(2 * a * h) / (2 * a)
            + 2 * c * e * np.expm1(a * h) / a
            + e * e * h
            + v * v * h
        )
        x = np.exp(a * h) * x + np.expm1(a * h) / a * b * v
        history = [*history[1:], x]
        np.testing.assert_allclose(run.samples[k + 1][1][:, 0], x, rtol=1e-8, atol=1e-12)
    np.testing.assert_allclose(run.x_final[:, 0], x, rtol=1e-8)
    np.testing.assert_allclose(run.cost, cost, rtol=1e-8)
    assert (run.stats.n_samples == steps).all() and (run.status == "time_limit").all()


@pytest.mark.slow
def test_vanishing_period_reproduces_the_continuous_loop():
    """The zero-order hold's cost error is first order in h; extrapolated to h → 0 from three
    periods (Richardson) it is the continuous simulation's cost to 1e-6."""
    plant, controller = _scalar()
    x0 = np.array([[1.2], [-0.5]])
    settings = SimulationSettings(rtol=1e-10, atol=1e-12, f_tol=1e-6)
    exact = simulate_reference(ClosedLoop.feedback(plant, controller), x0, settings).cost
    np.testing.assert_allclose(exact, 2.5 * x0[:, 0] ** 2, rtol=1e-8)  # 10 x² / (2·2)
    J = [
        simulate_sampled(plant, controller, x0, SampledLoop(period=h), settings).cost
        for h in (0.01, 0.005, 0.0025)
    ]
    errors = [abs(j - exact) / exact for j in J]
    assert (errors[0] > 1e-3).all()  # the hold is visible…
    np.testing.assert_allclose(errors[0] / errors[1], 2.0, rtol=0.05)  # …first order
    first = [2 * J[1] - J[0], 2 * J[2] - J[1]]
    np.testing.assert_allclose((4 * first[1] - first[0]) / 3, exact, rtol=1e-6)


def test_sampling_limit_is_the_lifted_systems():
    """No delay: ``|Φ(h) - Γ(h) k| < 1`` iff ``h < ln((kb + a)/(kb - a))/a``."""
    plant, controller = _scalar()
    h_star = np.log((GAIN * B + A) / (GAIN * B - A)) / A
    assert _lifted_radius(0.999 * h_star, 0) < 1 < _lifted_radius(1.001 * h_star, 0)
    x0 = np.array([[1.2], [-0.7]])
    settings = SimulationSettings(t_final=100.0)

    def stable(h):
        run = simulate_sampled(plant, controller, x0, SampledLoop(period=h), settings)
        return bool(np.all(run.final_norm < 1e-3))

    found = largest_stable(stable, 0.05, 2.0, 0.01)
    # the verdict needs |x| < 1e-3 by t = 100: it holds up to about 2 % below the limit
    assert 0.96 * h_star <= found <= h_star


def test_delay_margin_is_the_lifted_systems():
    """At a period ``h`` the largest stable delay is the largest ``d`` with a stable lifted
    system (its spectral radius on the delay states); the continuous margin bounds it."""
    plant, controller = _scalar()
    h = 0.1
    radii = [_lifted_radius(h, d) for d in range(8)]
    d_star = max(d for d, r in enumerate(radii) if r < 1)
    # over the 600 samples to t = 60 the verdict sees both: 0.951^600 ≈ 1e-13, 1.0064^600 ≈ 46
    assert radii[d_star] < 0.96 < 1.005 < radii[d_star + 1]
    assert d_star * h < linear_delay_margin([[A]], [[B]], [[-GAIN]])
    x0 = np.array([[1.2], [-0.7]])
    settings = SimulationSettings(t_final=60.0)

    def stable(d):
        run = simulate_sampled(plant, controller, x0, SampledLoop(period=h, delay=int(d)), settings)
        return bool(np.all(run.final_norm < 1e-3))

    assert largest_stable(stable, 0, 7, 0.05, integer=True) == d_star


def test_a_run_stops_at_the_first_divergence_where_asked():
    """``stop_on_divergence`` ends the others at the sample where the first trajectory left,
    in the state they had there; without it each goes on to leave the ball itself."""
    plant, controller = _scalar()
    h, d = 0.1, 7  # past the delay margin: every trajectory but x = 0 grows
    assert _lifted_radius(h, d) > 1
    x0 = np.array([[1.0], [1e-3]])
    loop, settings = SampledLoop(period=h, delay=d), SimulationSettings(divergence_norm=10.0)
    full = simulate_sampled(plant, controller, x0, loop, settings, record=True)
    assert list(full.status) == [Status.DIVERGED, Status.DIVERGED]
    assert full.t_final[1] > full.t_final[0] + 1
    early = simulate_sampled(plant, controller, x0, loop, settings, stop_on_divergence=True)
    assert list(early.status) == [Status.DIVERGED, Status.STOPPED]
    assert early.t_final[0] == early.t_final[1] == full.t_final[0]
    k = round(full.t_final[0] / h)
    np.testing.assert_array_equal(early.x_final, full.samples[k][1])
    assert early.final_norm[1] < 10.0 < early.final_norm[0]


def test_escape_narrows_the_ball_and_noise_scales_the_absolute_tolerance():
    base = SimulationSettings()
    settings = RobustnessTest(escape=2.0, atol=1e-6, threshold=1e-3, noise_ball=0.1)
    plain, noisy = settings.simulation(base, 1.5), settings.simulation(base, 1.5, noise=True)
    assert plain.divergence_norm == noisy.divergence_norm == 3.0
    assert (plain.atol, noisy.atol) == (1e-6, 1e-6 * 0.1 / 1e-3)
    assert plain.t_final == settings.t_final and plain.rtol == noisy.rtol == settings.rtol
    wide = RobustnessTest(escape=None).simulation(base, 1.5)
    assert wide.divergence_norm == base.divergence_norm
    assert RobustnessTest(escape=1e6).simulation(base, 1.5).divergence_norm == 100.0
    with pytest.raises(ValueError, match=r"eval\.robustness\.escape"):
        RobustnessTest(escape=1.0)


def test_a_loop_that_swings_past_the_escape_ball_fails_every_margin():
    """``ẋ₁ = -x₁ + 10 x₂``, ``ẋ₂ = -x₂``, no control: from ``(0, 1)`` the state swings out to
    ``√101/e ≈ 3.70`` times its start and settles. Every verdict fails inside a ball of twice
    the start and holds inside one of five times (the control is zero: nothing else acts)."""
    plant = LinearPlant([[-1.0, 10.0], [0.0, -1.0]], [[0.0], [1.0]])
    controller = LinearFeedback([[0.0, 0.0]])
    x0 = np.array([[0.0, 1.0]])
    common = dict(count=1, period=0.1, max_delay=1.0, max_period=1.0, max_noise=0.1,
                  tolerance=0.1, t_final=20.0, parameters=("input_gain",))  # fmt: skip
    inside = robustness_margins(plant, controller, x0, RobustnessTest(escape=5.0, **common))
    assert (inside.delay, inside.period, inside.noise) == (1.0, 1.0, 0.1)
    assert inside.parameters["input_gain"] == (0.99, 1.0)
    assert np.isfinite(inside.stabilisation_worst)
    out = robustness_margins(plant, controller, x0, RobustnessTest(escape=2.0, **common))
    assert (out.delay, out.period, out.noise) == (0.0, 0.1, 0.0)
    assert out.parameters["input_gain"] == (0.0, 0.0)
    assert out.stabilisation_worst == np.inf


def test_largest_stable_brackets_the_threshold():
    assert largest_stable(lambda v: v < 0.37, 0.0, 1.0, 0.01) == pytest.approx(0.37, rel=0.011)
    assert largest_stable(lambda v: v <= 5, 0, 40, 0.01, integer=True) == 5
    assert largest_stable(lambda v: True, 0.0, 1.0, 0.01) == 1.0
    assert largest_stable(lambda v: False, 0.2, 1.0, 0.01) == 0.2
    assert largest_stable(lambda v: v == 0, 0.0, 1.0, 0.01) < 1e-3  # ends at the floor


def test_noise_is_scaled_in_the_problems_norm_and_reproducible():
    lq = LinearQuadratic(weights=[4.0, 1.0, 0.25])
    draws = np.random.default_rng(1).standard_normal((40_000, 3)) * _noise_scale(lq)
    assert np.mean(lq.norm(draws) ** 2) == pytest.approx(1.0, rel=0.03)
    plant, controller = _scalar()
    x0 = np.array([[1.2], [-0.7], [0.4], [0.9]])
    settings = SimulationSettings(t_final=5.0)

    def run(seed, rows=slice(None)):
        loop = SampledLoop(period=0.05, noise=0.05, noise_seed=seed)
        return simulate_sampled(plant, controller, x0[rows], loop, settings).x_final

    np.testing.assert_array_equal(run(3), run(3))
    np.testing.assert_array_equal(run(3, slice(0, 2)), run(3)[:2])  # a prefix keeps its noise
    rows = np.array([3, 1])  # any subset keeps its noise when it names its rows
    loop = SampledLoop(period=0.05, noise=0.05, noise_seed=3)
    subset = simulate_sampled(plant, controller, x0[rows], loop, settings, rows=rows).x_final
    np.testing.assert_array_equal(subset, run(3)[rows])
    assert not np.allclose(
        simulate_sampled(plant, controller, x0[rows], loop, settings).x_final, subset
    )
    assert not np.allclose(run(3), run(4))


def test_perturbed_plant_is_the_problem_built_with_the_parameter():
    nominal = VanDerPol()
    plant = perturbed_plant(nominal, "mu", 0.1)
    x = np.random.default_rng(0).normal(size=(5, 2))
    u = np.random.default_rng(1).normal(size=(5, 1))
    np.testing.assert_array_equal(plant.dynamics(x, u), VanDerPol(mu=2.2).dynamics(x, u))
    assert plant.config() == {**nominal.config(), "mu": 2.2}
    with pytest.raises(ValueError, match="x_bounds"):
        perturbed_plant(nominal, "x_bounds", 0.1)


def test_burgers_source_amplitude_is_a_parameter_of_the_plant():
    """The source ``α`` scales with ``source_amplitude`` (25 in the paper), and the margins
    search it as they search ``ν`` and ``β``."""
    nominal = Burgers(n_states=16)
    plant = perturbed_plant(nominal, "source_amplitude", -0.2)
    np.testing.assert_allclose(plant.alpha, 0.8 * nominal.alpha, rtol=1e-15, atol=0)
    assert plant.alpha.max() > 0 and plant.config()["source_amplitude"] == 20.0
    x = nominal.sample_initial_conditions(np.random.default_rng(0), 3)
    u = np.zeros((3, 2))
    np.testing.assert_allclose(  # f is affine in α: the source term is all that changes
        nominal.dynamics(x, u) - plant.dynamics(x, u),
        0.2 * nominal.alpha * x * np.exp(-nominal.beta * x),
        atol=1e-12,
    )
    assert perturbable_parameters(nominal) == ("nu", "beta", "source_amplitude", "input_gain")
    with pytest.raises(ValueError, match="source_amplitude"):
        Burgers(source_amplitude=-1.0)


@pytest.mark.slow
def test_margins_of_lqr_on_van_der_pol():
    """LQR's margins on Van der Pol: the linear delay margin is that of ``(A, B, -K)``; the
    sampled loop's delay margin stays below it (the hold adds about half a period)."""
    problem = VanDerPol()
    lqr = solve_lqr(problem)
    controller = LinearFeedback(-lqr.K)  # u = -K x, unsaturated
    x0 = problem.sample_at_norm(np.random.default_rng(0), 4, 1.2)
    settings = RobustnessTest(count=4, t_final=20.0, tolerance=0.1, max_deviation=0.5)
    margins = robustness_margins(problem, controller, x0, settings)
    A = problem.jac_x(problem.x_f[None], problem.u_f[None])[0]
    Bm = problem.jac_u(problem.x_f[None], problem.u_f[None])[0]
    assert margins.linear_delay == pytest.approx(linear_delay_margin(A, Bm, -lqr.K), rel=1e-9)
    assert 0 < margins.delay <= margins.linear_delay + settings.period
    assert set(margins.parameters) == {"mu", "b", "input_gain"}  # u_max bounds the controller
    assert margins.parameters["b"] == margins.parameters["input_gain"]  # both scale u alike
    assert all(0 <= v <= 0.5 for pair in margins.parameters.values() for v in pair)
    assert margins.stabilisation_median <= margins.stabilisation_worst < settings.t_final
    assert margins.metrics()["margin_mu_up"] == margins.parameters["mu"][1]
