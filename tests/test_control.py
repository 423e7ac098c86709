import numpy as np
import pytest
from conftest import finite_difference_jacobian as fd

from src.control import saturate, saturation_constants, solve_lqr
from src.problems import make_problem


@pytest.mark.parametrize(
    ("name", "params"), [("burgers", {}), ("burgers", {"n_states": 8}), ("van_der_pol", {})]
)
def test_lqr_solves_the_riccati_equation(name, params):
    lqr = solve_lqr(make_problem(name, **params))
    scale = np.abs(lqr.Q).max() + np.abs(lqr.P).max()
    assert np.abs(lqr.riccati_residual()).max() < 1e-10 * scale
    np.testing.assert_allclose(lqr.P, lqr.P.T)
    assert np.linalg.eigvalsh(lqr.P).min() > 0
    np.testing.assert_allclose(lqr.K, np.linalg.solve(lqr.R, lqr.B.T @ lqr.P))
    assert np.linalg.eigvals(lqr.closed_loop_matrix).real.max() < 0


def test_burgers_lqr_closed_loop_eigenvalue_is_spec_value():
    lqr = solve_lqr(make_problem("burgers"))
    assert np.linalg.eigvals(lqr.closed_loop_matrix).real.max() == pytest.approx(-0.40, abs=0.005)


def test_lqr_value_costate_and_control_are_consistent(rng):
    p = make_problem("burgers", n_states=8)
    lqr = solve_lqr(p)
    x = rng.normal(size=(4, 8))
    np.testing.assert_allclose(
        lqr.costate(x), fd(lambda z: lqr.value(z)[:, None], x)[:, 0], atol=1e-8
    )
    # u* of the problem at λ = 2Pe is the LQR control (`eq: LQR control`).
    np.testing.assert_allclose(p.optimal_control(x, lqr.costate(x)), lqr.control(x), atol=1e-12)


def test_saturation_fixes_u_f_with_unit_slope_and_stays_in_bounds():
    u_min, u_max = np.array([-1.0, -0.5]), np.array([2.0, 1.5])
    u_f = np.array([0.3, 0.0])
    np.testing.assert_allclose(saturate(u_f, u_min, u_max, u_f), u_f, atol=1e-15)
    eps = 1e-6
    slope = (saturate(u_f + eps, u_min, u_max, u_f) - saturate(u_f - eps, u_min, u_max, u_f)) / (
        2 * eps
    )
    np.testing.assert_allclose(slope, 1.0, atol=1e-8)
    u = np.linspace(-50, 50, 1001)[:, None] * np.ones(2)
    s = saturate(u, u_min, u_max, u_f)
    assert np.all(s >= u_min) and np.all(s <= u_max)
    assert np.all(np.diff(s, axis=0) >= 0)
    with pytest.raises(ValueError, match="strictly inside"):
        saturation_constants(u_min, u_max, u_max)
