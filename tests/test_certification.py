"""The certified region of attraction (src/certification): enclosures that contain every value
they bound, a closed-form loop whose exact region the certificate must reach and never pass,
and the cross-checks of a certified set by simulation."""

import numpy as np
import pytest
import torch

from src.certification import ClosedLoopEnclosure, Interval, certifiable, certify_region
from src.certification.affine import Affine
from src.certification.lyapunov import Quadratic, Shaped
from src.certification.region import (
    ellipsoid_forms,
    form_negative_definite,
    lyapunov_derivative_bound,
)
from src.control import solve_lqr
from src.evaluation.certificate import CertificateTest, ball_radius, inside_ellipsoid
from src.models import make_controller
from src.models.mlp import MLP
from src.problems import make_problem
from src.problems.base import OptimalControlProblem
from src.settings import SettingsError
from src.simulation import ClosedLoop, simulate
from src.simulation.simulate import SimulationSettings

CERTIFIABLE = ["lambda_qrnet", "u_qrnet", "lambda_jac_qrnet", "u_jac_qrnet"]


class SaturatedScalar(OptimalControlProblem):
    """``ẋ = a x + b u``, ``|u| ≤ u_max``, ``L = x² + u²``: under ``u = clip(-Kx)`` with
    ``bK > a > 0`` the region of attraction is exactly ``|x| < b u_max / a``."""

    name = "saturated_scalar"
    n_states, n_controls = 1, 1

    def __init__(self, a: float = 1.0, b: float = 1.0, u_max: float = 1.0) -> None:
        self.a, self.b = a, b
        self.x_f, self.u_f = np.zeros(1), np.zeros(1)
        self.u_min, self.u_max = np.array([-u_max]), np.array([u_max])
        self.R = np.eye(1)

    def config(self):
        return {"name": self.name}

    def dynamics(self, x, u):
        return self.a * np.atleast_2d(x) + self.b * np.atleast_2d(u)

    def jac_x(self, x, u):
        return np.full((np.atleast_2d(x).shape[0], 1, 1), self.a)

    def jac_u(self, x, u):
        return np.full((np.atleast_2d(x).shape[0], 1, 1), self.b)

    def state_cost(self, x):
        return np.sum(np.atleast_2d(x) ** 2, axis=1)

    def sample_initial_conditions(self, rng, count):
        return rng.uniform(-2, 2, size=(count, 1))

    def dynamics_enclosure(self, x, u):
        return x * self.a + u * self.b

    def jac_x_enclosure(self, x):
        return x[:, :, None] * 0.0 + self.a

    @property
    def region_radius(self) -> float:
        return self.b * float(self.u_max[0]) / self.a


def _lqr_only(problem, arch="lambda_qrnet"):
    """A QRnet-type model whose network is zero: exactly LQR's control, clipped or saturated."""
    model = make_controller(arch, problem, solve_lqr(problem), hidden_layers=2, neurons=4)
    with torch.no_grad():
        for p in model.net.parameters():
            p.zero_()
    return model


def _random_model(arch, problem, scale=0.3, seed=0, hidden_layers=2, neurons=8):
    model = make_controller(
        arch, problem, solve_lqr(problem), seed=seed, hidden_layers=hidden_layers, neurons=neurons
    )
    generator = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for p in model.net.parameters():
            p.copy_(scale * torch.randn(p.shape, generator=generator, dtype=p.dtype))
    return model


# ------------------------------------------------------------------ the arithmetic
@pytest.mark.parametrize("kind", ["interval", "affine"])
def test_enclosures_contain_every_value_of_the_operations(rng, kind):
    lo = rng.uniform(-3, 3, (200, 3))
    hi = lo + rng.uniform(0, 1, (200, 3))
    box = Interval(lo, hi)
    x = box if kind == "interval" else Affine.from_box(box)
    W = rng.normal(size=(3, 4))
    exprs = {
        "tanh": (lambda v: v.tanh(), np.tanh),
        "exp": (lambda v: v.exp(), np.exp),
        "square": (lambda v: v.square(), np.square),
        "product": (lambda v: v * (v - 1.0) * 2.5 + 0.3, lambda v: v * (v - 1.0) * 2.5 + 0.3),
        "clip": (lambda v: v.clip(-1.0, 0.5), lambda v: np.clip(v, -1.0, 0.5)),
    }
    points = lo + rng.uniform(0, 1, (50, 200, 3)) * (hi - lo)
    for name, (enclosed, exact) in exprs.items():
        bounds = enclosed(x).to_interval()
        assert np.all(bounds.contains(exact(points))), name
    product = x.matmul(W).tanh().to_interval()
    assert np.all(product.contains(np.tanh(points @ W)))


def test_affine_forms_are_much_tighter_than_intervals_through_a_network(rng):
    problem = make_problem("van_der_pol")
    model = _random_model("u_qrnet", problem, scale=0.3, hidden_layers=5, neurons=32)
    enclosure = ClosedLoopEnclosure(problem, model)
    box = Interval.around(np.array([[0.5, -0.3]]), np.array([[0.01, 0.01]]))
    interval = enclosure.control(box).width()
    affine = enclosure.control(Affine.from_box(box)).to_interval().width()
    assert affine < interval / 3


# --------------------------------------------------------------- the closed loop
@pytest.mark.parametrize(
    "problem_name, params", [("van_der_pol", {}), ("burgers", {"n_states": 6})]
)
@pytest.mark.parametrize("arch", CERTIFIABLE)
def test_closed_loop_enclosures_contain_control_field_and_jacobian(problem_name, params, arch, rng):
    problem = make_problem(problem_name, **params)
    model = _random_model(arch, problem)
    enclosure = ClosedLoopEnclosure(problem, model)
    n = problem.n_states
    lo = rng.uniform(-1.5, 1.5, (40, n))
    hi = lo + rng.uniform(0, 0.3, (40, n))
    box = Affine.from_box(Interval(lo, hi))
    F, J = enclosure.field_and_jacobian(box)
    u = enclosure.control(box).to_interval()
    F, J = F.to_interval(), J.to_interval()
    for _ in range(20):
        x = lo + rng.uniform(0, 1, lo.shape) * (hi - lo)
        ux = model.control(x)
        jac = problem.jac_x(x, ux) + problem.jac_u(x, ux) @ model.control_jacobian(x)
        assert np.all(u.contains(ux))
        assert np.all(F.contains(problem.dynamics(x, ux)))
        assert np.all(J.contains(jac))


def test_only_the_models_with_x_f_an_equilibrium_are_certified():
    problem = make_problem("van_der_pol")
    lqr = solve_lqr(problem)
    for arch in ("u_nn", "lambda_nn", "v_nn", "qrnet", "sqrnet", "lqr"):
        model = make_controller(arch, problem, lqr)
        assert not certifiable(model)
        with pytest.raises(ValueError, match="equilibrium"):
            ClosedLoopEnclosure(problem, model)
    assert all(certifiable(make_controller(a, problem, lqr)) for a in CERTIFIABLE)


def test_the_decrease_bound_holds_on_every_sampled_point_of_each_box(rng):
    problem = make_problem("van_der_pol")
    model = _random_model("lambda_qrnet", problem)
    enclosure = ClosedLoopEnclosure(problem, model)
    P = solve_lqr(problem).P
    lo = rng.uniform(-2, 2, (100, 2))
    box = Interval(lo, lo + rng.uniform(0.001, 0.2, (100, 2)))
    bound, _ = lyapunov_derivative_bound(enclosure, P, box)
    x = box.lo[:, None, :] + rng.uniform(0, 1, (100, 200, 2)) * box.width()[:, None, :]
    flat = x.reshape(-1, 2)
    decrease = 2 * np.sum((flat @ P) * problem.dynamics(flat, model.control(flat)), 1)
    assert np.all(decrease.reshape(100, 200).max(1) <= bound)
    assert np.mean(decrease.reshape(100, 200).max(1) > bound - 1.0) > 0.5  # and not vacuous


def test_negative_definiteness_over_an_ellipsoid_is_exact_for_a_linear_loop():
    problem = SaturatedScalar(a=1.0, b=1.0, u_max=1e6)
    model = _lqr_only(problem)
    enclosure = ClosedLoopEnclosure(problem, model)
    P = solve_lqr(problem).P
    _, J = enclosure.field_and_jacobian(ellipsoid_forms(P, problem.x_f, np.array([1.0, 1e6])))
    assert np.all(form_negative_definite(P, J))  # A - BK < 0 on any ellipsoid: unsaturated
    P_bad = np.array([[1.0]])
    A_unstable = Affine(np.array([[[0.1]]]), np.zeros((1, 1, 1, 1)), np.zeros((1, 1, 1)))
    assert not form_negative_definite(P_bad, A_unstable)[0]


# ----------------------------------------------------------- the exact region
@pytest.mark.parametrize("arch", ["lambda_qrnet", "u_qrnet"])
def test_the_certificate_reaches_the_exact_region_of_a_saturated_loop_and_never_passes_it(arch):
    problem = SaturatedScalar(a=1.0, b=1.0, u_max=1.0)
    model = _lqr_only(problem, arch)
    P = solve_lqr(problem).P
    exact = float(P[0, 0]) * problem.region_radius**2
    enclosure = ClosedLoopEnclosure(problem, model)
    if arch == "u_qrnet":
        # σ saturates smoothly: the region is where a x + b σ(-Kx) keeps the sign of -x,
        # below |x| = b u_max / a; found on a fine grid
        x = np.linspace(1e-3, 1.0, 200001)[:, None]
        F = problem.dynamics(x, model.control(x))[:, 0]
        exact = float(P[0, 0]) * float(x[np.argmax(F >= 0), 0]) ** 2
    cert = certify_region(enclosure, P, 4 * exact, resolution=1e-4)
    assert cert.complete
    assert cert.level < exact  # sound: never past the truth
    assert cert.level > 0.99 * exact  # tight
    assert exact <= cert.counterexample_level < 1.02 * exact
    # the linearisation's argument alone stops where the clip begins, well inside
    assert cert.inner_level < 0.5 * exact


def test_an_unsaturated_linear_loop_is_certified_on_every_level_looked_at():
    problem = SaturatedScalar(a=1.0, b=1.0, u_max=1e9)
    P = solve_lqr(problem).P
    cert = certify_region(ClosedLoopEnclosure(problem, _lqr_only(problem)), P, 100.0)
    assert cert.level == pytest.approx(100.0, rel=1e-12) and cert.counterexample_level == np.inf


def test_a_shaped_function_with_a_zero_network_certifies_what_the_quadratic_does():
    problem = SaturatedScalar(a=1.0, b=1.0, u_max=1.0)
    P = solve_lqr(problem).P
    enclosure = ClosedLoopEnclosure(problem, _lqr_only(problem))
    net = MLP(1, 1, 1, 4)
    with torch.no_grad():
        for p in net.parameters():
            p.zero_()
    shaped = Shaped(P, problem.x_f, net, np.zeros(1), np.ones(1))
    quadratic = certify_region(enclosure, P, 4.0 * P[0, 0], resolution=1e-4)
    composite = certify_region(enclosure, P, 4.0 * P[0, 0], lyapunov=shaped, resolution=1e-4)
    assert composite.level == pytest.approx(quadratic.level, rel=1e-3)
    assert isinstance(quadratic.lyapunov, Quadratic) and composite.lyapunov is shaped
    x = np.array([[0.5], [1.5]])
    assert np.array_equal(composite.contains(x), [True, False])


# ------------------------------------------------------------ cross-checks
def test_every_state_of_a_certified_van_der_pol_set_decreases_and_converges(rng):
    problem = make_problem("van_der_pol")
    model = _random_model("lambda_qrnet", problem, scale=0.2)
    P = solve_lqr(problem).P
    cert = certify_region(ClosedLoopEnclosure(problem, model), P, 30.0, resolution=3e-3)
    assert cert.level > 0 and cert.level <= cert.counterexample_level
    assert cert.level > 0.95 * min(cert.counterexample_level, 30.0)  # as far as is true
    x = inside_ellipsoid(rng, P, problem.x_f, cert.level, 400)
    assert np.all(cert.contains(x))
    e = x - problem.x_f
    assert np.all(2 * np.sum((e @ P) * problem.dynamics(x, model.control(x)), 1) < 0)
    sim = simulate(ClosedLoop.feedback(problem, model), x, SimulationSettings(t_final=60.0))
    assert np.all(sim.final_norm < 1e-3)


def test_ball_radius_is_the_largest_ball_inside_the_ellipsoid(rng):
    P = np.array([[2.0, 0.5], [0.5, 1.0]])
    M = np.diag([1.0, 3.0])
    rho = ball_radius(P, 2.0, M)
    theta = np.linspace(0, 2 * np.pi, 4001)
    # points on the ball's boundary {eᵀMe = ρ²}: the largest eᵀPe among them is the level
    e = np.stack([np.cos(theta), np.sin(theta) / np.sqrt(3.0)], 1) * rho
    assert np.einsum("ni,ij,nj->n", e, P, e).max() == pytest.approx(2.0, rel=1e-6)


@pytest.mark.parametrize(
    "setting, value",
    [
        ("lyapunov", "cholesky"),
        ("resolution", 0.0),
        ("check_count", -1),
        ("roa_grid", 2.5),
        ("level_max", -1.0),
        ("max_boxes", 0),
    ],
)
def test_a_bad_certificate_setting_is_refused_by_name(setting, value):
    with pytest.raises(SettingsError, match=f"eval.certificate.{setting}"):
        CertificateTest(**{setting: value})


def test_a_locally_unstable_model_is_certified_nothing():
    from types import SimpleNamespace

    from src.data.dataset import MonteCarloSet
    from src.evaluation.base import Bench, EvaluationSets
    from src.evaluation.monte_carlo import MonteCarlo

    problem = SaturatedScalar(a=1.0, b=1.0, u_max=1.0)
    model = _lqr_only(problem)
    eps, slope = 1e-3, -4.0 * float(model.P[0, 0])
    with torch.no_grad():  # N(x) ≈ slope·x: λ̂ = (2P + slope)x and a - bK becomes 1 + P > 0
        model.net.layers[0].weight[0, 0] = eps
        model.net.layers[1].weight[0, 0] = 1.0
        model.net.layers[2].weight[0, 0] = slope / eps
    x0 = np.array([[0.5], [-0.5]])
    mc = MonteCarloSet(x0, np.ones(2), 0.5, 0)
    bench = Bench(problem, model, EvaluationSets(None, mc), SimulationSettings(t_final=5.0))
    earlier = {"monte_carlo": MonteCarlo(mc, SimpleNamespace(final_norm=np.ones(2)), None, None)}
    outcome = CertificateTest(check_count=5).run(bench, earlier)
    assert outcome.metrics()["certified_level"] == 0.0 and "unstable" in outcome.reason
