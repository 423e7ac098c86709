"""The satellite (a unit quaternion and body rates, three saturated torques): what it has that
the other problems have not — a conserved quaternion norm, a sampler of rotations, and an LQR
solved on the coordinates that are controllable and weighted. Its derivatives are checked
against finite differences with the other problems' (tests/test_problems.py)."""

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from src.control import solve_lqr
from src.problems import make_problem
from src.problems.satellite import Satellite


@pytest.fixture
def satellite():
    return make_problem("satellite")


def test_the_dynamics_keep_the_quaternion_norm(satellite, rng):
    x = satellite.sample_initial_conditions(rng, 50)
    x[:, :4] *= rng.uniform(0.5, 2.0, (50, 1))  # off the unit sphere too: ‖q‖ is a first integral
    u = rng.uniform(-0.3, 0.3, (50, 3))
    f = satellite.dynamics(x, u)
    rate_of_norm = np.sum(x[:, :4] * f[:, :4], axis=1)  # ½ d‖(q0, q)‖²/dt
    np.testing.assert_allclose(rate_of_norm, 0.0, atol=1e-16)


def test_initial_conditions_are_the_rotations_of_their_euler_angles(satellite, rng):
    coefficients = rng.uniform(
        satellite.sampler_bounds()[:, 0], satellite.sampler_bounds()[:, 1], (20, 6)
    )
    x = satellite.from_coefficients(coefficients)
    roll, pitch, yaw = coefficients[:, 0], coefficients[:, 1], coefficients[:, 2]
    expected = Rotation.from_euler("ZYX", np.stack([yaw, pitch, roll], axis=1)).as_quat()
    expected = np.hstack([expected[:, 3:], expected[:, :3]])  # scalar first
    expected *= np.sign(expected[:, :1])
    np.testing.assert_allclose(x[:, :4], expected, atol=1e-14)
    np.testing.assert_array_equal(x[:, 4:], coefficients[:, 3:])
    drawn = satellite.sample_initial_conditions(rng, 500)
    np.testing.assert_allclose(np.linalg.norm(drawn[:, :4], axis=1), 1.0, atol=1e-15)
    assert (drawn[:, 0] >= 0).all()
    assert np.abs(drawn[:, 4:]).max() <= np.deg2rad(5.0)


@pytest.mark.parametrize("radius", [0.6, 1.0, 1.5])
def test_monte_carlo_states_follow_the_authors_distance_rule(satellite, rng, radius):
    x = satellite.sample_at_norm(rng, 30, radius)
    np.testing.assert_allclose(satellite.norm(x), radius, rtol=1e-14)
    np.testing.assert_allclose(np.linalg.norm(x[:, :4], axis=1), 1.0, atol=1e-15)
    rates = np.linalg.norm(x[:, 4:], axis=1)
    np.testing.assert_allclose(rates, np.sqrt(max(radius**2 - 1, 0.0)), atol=1e-15)


def test_lqr_is_solved_on_the_controllable_coordinates(satellite):
    lqr = solve_lqr(satellite)
    A, B, _, _ = satellite.linearize()
    assert np.all(A[0] == 0) and np.all(A[:, 0] == 0) and np.all(B[0] == 0)  # q0 at x_f
    np.testing.assert_allclose(lqr.riccati_residual(), 0.0, atol=1e-11)  # the full equation
    assert np.all(lqr.P[0] == 0) and np.all(lqr.K[:, 0] == 0)
    T = satellite.lqr_coordinates()
    reduced = np.linalg.eigvals(T.T @ lqr.closed_loop_matrix @ T)
    assert reduced.real.max() < 0  # the reduced closed loop is Hurwitz
    full = np.sort_complex(np.linalg.eigvals(lqr.closed_loop_matrix))
    np.testing.assert_allclose(  # and the full one keeps q0's mode at 0
        full, np.sort_complex(np.append(reduced, 0.0)), atol=1e-12
    )


def test_coordinates_left_out_of_the_lqr_must_be_neither_driving_nor_weighted():
    class DroppingARate(Satellite):
        def lqr_coordinates(self):
            return np.eye(7)[:, :6]  # leaves ω3 out: weighted by the cost

    with pytest.raises(ValueError, match="leaves out"):
        solve_lqr(DroppingARate())


def test_the_states_are_named_in_figures(satellite):
    assert satellite.state_names == ("q0", "q1", "q2", "q3", "ω1", "ω2", "ω3")
    assert len(satellite.state_names) == satellite.n_states


def test_bad_parameters_are_named():
    with pytest.raises(ValueError, match="inertia"):
        Satellite(inertia=((1.0, 2.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)))
    with pytest.raises(ValueError, match="u_max"):
        Satellite(u_max=0.0)


@pytest.mark.parametrize("arch", ["u_qrnet", "lambda_qrnet", "u_nn", "qrnet"])
def test_network_controls_stay_within_the_torque_bounds(satellite, rng, arch):
    from src.models import Scaling, make_controller

    x = satellite.sample_initial_conditions(rng, 200)
    scaling = Scaling(
        x_center=np.zeros(7),
        x_half_range=np.ones(7),
        lam_center=np.zeros(7),
        lam_half_range=np.full(7, 50.0),  # large costates: u* saturates
        u_center=np.zeros(3),
        u_half_range=np.full(3, 0.3),
        V_max=10.0,
    )
    model = make_controller(arch, satellite, solve_lqr(satellite), scaling, seed=1)
    with torch.no_grad():  # large weights: outputs far past the bounds before σ or the clip
        for parameter in model.parameters():
            parameter.mul_(5.0)
    u = model.control(x)
    assert np.abs(u).max() <= 0.3 and np.abs(u).max() > 0.2  # bounded, and reaching them


def test_the_chart_lifts_onto_the_sphere(satellite, rng):
    from conftest import finite_difference_jacobian as fd

    x = satellite.sample_at_norm(rng, 5, 0.7)
    C = satellite.chart_coordinates()
    for point in x:
        lifted, jac = satellite.lift(C.T @ point)
        np.testing.assert_allclose(lifted, point, atol=1e-15)  # q0 ≥ 0: the chart's hemisphere
        numeric = fd(lambda zz: np.stack([satellite.lift(r)[0] for r in zz]), (C.T @ point)[None])
        np.testing.assert_allclose(jac, numeric[0], rtol=1e-6, atol=1e-8)


def test_local_stability_is_judged_on_the_sphere(satellite):
    from src.evaluation.stability import linear_stability
    from src.models import make_controller

    lqr = solve_lqr(satellite)
    controller = make_controller("lqr", satellite, lqr)
    result = linear_stability(satellite, controller)
    assert result.converged and result.stable and result.distance == 0.0
    C = satellite.chart_coordinates()
    expected = np.linalg.eigvals(C.T @ lqr.closed_loop_matrix @ C)
    np.testing.assert_allclose(
        np.sort_complex(result.eigenvalues), np.sort_complex(expected), atol=1e-12
    )
    # in all seven coordinates the conserved norm is an eigenvalue 0 for every controller
    assert np.abs(np.linalg.eigvals(lqr.closed_loop_matrix)).min() < 1e-14


def test_the_linear_delay_margin_is_taken_on_the_sphere(satellite):
    """The delayed loop's linearisation in the chart is the reduced LQR loop's; in all seven
    coordinates q0's mode (eigenvalue 0) would make every delay margin 0."""
    from src.evaluation.delay_margin import closed_loop_linearisation, linear_delay_margin
    from src.models import make_controller

    lqr = solve_lqr(satellite)
    controller = make_controller("lqr", satellite, lqr)
    A, B, K = closed_loop_linearisation(satellite, controller, satellite.x_f)
    C = satellite.chart_coordinates()
    A_full, B_full, _, _ = satellite.linearize()
    np.testing.assert_allclose(A, C.T @ A_full @ C, atol=1e-14)
    np.testing.assert_allclose(B, C.T @ B_full, atol=1e-14)
    np.testing.assert_allclose(K, -lqr.K @ C, atol=1e-14)
    tau = linear_delay_margin(A, B, K)
    assert 0.0 < tau < np.inf
    assert linear_delay_margin(A_full, B_full, -lqr.K) == 0.0


def test_the_lyapunov_function_is_compared_with_the_norm_on_the_sphere(satellite, rng):
    """Section 5's ``k1``, ``k2`` for ``W = eᵀPe``: ``P`` and the norm both leave q0 out, so
    they are compared on the LQR's coordinates (in all seven, ``G`` is singular)."""
    from src.analysis.section5.bound import lyapunov_norm_bounds, norm_gram

    P, gram = solve_lqr(satellite).P, norm_gram(satellite)
    k1, k2 = lyapunov_norm_bounds(satellite, P, gram)
    T = satellite.lqr_coordinates()
    expected = np.linalg.eigvalsh(T.T @ P @ T)  # the norm is Euclidean on (q1..3, ω)
    assert (k1, k2) == pytest.approx((expected[0], expected[-1]), rel=1e-12)
    x = satellite.sample_initial_conditions(rng, 200)
    e = x - satellite.x_f
    w = np.einsum("ni,ij,nj->n", e, P, e)
    norms = satellite.norm(x) ** 2
    assert np.all(k1 * norms <= w * (1 + 1e-12)) and np.all(w <= k2 * norms * (1 + 1e-12))
    assert lyapunov_norm_bounds(satellite, P, np.eye(7))[0] == 0.0  # a norm weighting q0


def test_optimal_trajectories_stay_on_the_sphere(satellite, tmp_path):
    """Real BVP solves: every accepted trajectory passes the data checks with its states
    projected back onto the unit sphere, the drift the collocation left recorded."""
    from src.config import solver_settings
    from src.data.cache import fetch
    from src.data.checks import CONSTRAINT_TOL, trajectory_failures
    from src.data.dataset import DatasetSpec
    from src.data.trajectory_store import TrajectoryStore

    spec = DatasetSpec(satellite, "train", 0, solver_settings("satellite"))
    data, _ = fetch(tmp_path, spec, 2, progress=False)
    assert satellite.constraint_violation(data.x).max() <= 1e-8
    stored = TrajectoryStore(
        tmp_path / "satellite" / "train" / f"seed0-{spec.digest}" / "trajectories", satellite
    )
    for index in range(2):
        trajectory = stored.load(index).trajectory
        assert 0 < trajectory.info["constraint_drift"] <= CONSTRAINT_TOL
        assert trajectory_failures(satellite, trajectory, trajectory.x[0], np.inf) == []
