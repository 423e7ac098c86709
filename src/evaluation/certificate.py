"""The certified region of attraction as a closed-loop test (:mod:`src.certification`).

For a controller whose construction makes ``x_f`` an equilibrium (λ-/u-QRnet and their jac
variants, :func:`~src.certification.certifiable`), the largest sublevel set
``Ω_c = {eᵀPe ≤ c}`` proven to be a region of attraction (:func:`~src.certification.
certify_region`): by the inner ellipsoid alone in high dimension, by branch and bound beyond it on
problems of at most ``branch_max_states`` states. Then three cross-checks that can fail:

- ``check_count`` initial conditions drawn uniformly inside ``Ω_c`` are simulated: all must
  converge (``certificate_check_failures``);
- no Monte Carlo initial condition inside ``Ω_c`` may have failed that test
  (``certificate_mc_failures``);
- on a two-state problem with ``roa_grid > 0``, the empirical region of attraction from a
  ``roa_grid × roa_grid`` grid of simulations over the sampler's box, and the certified share
  of it (``certified_roa_fraction``); grid points inside ``Ω_c`` that fail are counted too.

Other controllers get NaN metrics and the reason in the record; a certifiable one whose
linearisation at ``x_f`` is not Hurwitz is certified nothing (level and radius 0).
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.linalg
from matplotlib.figure import Figure

from src.certification import ClosedLoopEnclosure, Interval, certifiable, certify_region
from src.certification.region import Certificate, lyapunov_matrix
from src.control import solve_lqr
from src.evaluation.base import Bench, ClosedLoopTest, Outcome
from src.evaluation.delay_margin import closed_loop_linearisation
from src.evaluation.monte_carlo import STABILITY_THRESHOLD, MonteCarlo
from src.problems.base import OptimalControlProblem
from src.settings import check_fields, require
from src.simulation.closed_loop import ClosedLoop
from src.simulation.simulate import SimulationSettings, simulate

#: The test's metrics (NaN where it does not apply).
METRICS = (
    "certified_level",
    "certified_radius",
    "certified_fraction",
    "certified_roa_fraction",
    "certificate_gap",
    "certificate_seconds",
    "certificate_check_failures",
    "certificate_mc_failures",
)

#: Draws of the problem's initial-condition distribution that ``certified_fraction`` counts,
#: and that set ``level_max`` when it is not given.
FRACTION_DRAWS = 20_000


@dataclass(frozen=True)
class CertificateTest(ClosedLoopTest):
    """The certificate's settings.

    ``lyapunov``: ``P`` of ``W`` (``auto``, ``lqr``, ``closed_loop``:
    :func:`~src.certification.region.lyapunov_matrix`); ``level_max``: the largest level
    looked at (``None``: the largest ``W`` over the problem's initial-condition distribution,
    :data:`FRACTION_DRAWS` draws, and the Monte Carlo set); ``branch_max_states``: the branch
    and bound runs on problems of at most this many states; ``resolution``, ``max_boxes``: its
    finest box and its budget; ``check_count``, ``check_seed``: the initial conditions simulated
    inside ``Ω_c``; ``roa_grid``: the side of the grid of the empirical region of attraction
    (0: none; two-state problems only).
    """

    name = "certificate"
    after = ("monte_carlo",)

    lyapunov: str = "auto"
    level_max: float | None = None
    branch_max_states: int = 3
    resolution: float = 1e-3
    max_boxes: int = 2_000_000
    check_count: int = 2000
    check_seed: int = 0
    roa_grid: int = 0

    def __post_init__(self) -> None:
        check_fields(self)
        require(
            self.lyapunov in ("auto", "lqr", "closed_loop"),
            self,
            "lyapunov",
            "must be auto, lqr or closed_loop",
        )
        require(self.level_max is None or self.level_max > 0, self, "level_max", "must be positive")
        require(self.branch_max_states >= 0, self, "branch_max_states", "must be non-negative")
        require(0 < self.resolution < 1, self, "resolution", "must be in (0, 1)")
        require(self.max_boxes >= 1, self, "max_boxes", "must be at least 1")
        require(self.check_count >= 0, self, "check_count", "must be non-negative")
        require(self.check_seed >= 0, self, "check_seed", "must be non-negative")
        require(self.roa_grid >= 0, self, "roa_grid", "must be non-negative")

    def run(self, bench: Bench, earlier: Mapping[str, Outcome]) -> Certification:
        problem, controller = bench.problem, bench.controller
        reason = _not_certifiable(problem, controller)
        if reason:
            return Certification(applicable=False, reason=reason)
        start = time.process_time()
        A, B, K = closed_loop_linearisation(problem, controller, problem.x_f)
        growth = float(np.linalg.eigvals(A + B @ K).real.max())
        if not growth < 0:  # x_f is not asymptotically stable: no set around it is certified
            reason = f"x_f is locally unstable (closed-loop eigenvalue of real part {growth:.3g})"
            return Certification(applicable=True, reason=reason)
        try:
            # Q = I: of the weights tried on Burgers (I, the norm's, Sobolev-type, LQR's
            # Q + KᵀRK) the identity certified the largest ball but for a Sobolev weight's ×10
            P, which = lyapunov_matrix(
                A + B @ K, solve_lqr(problem).P, np.eye(len(A)), self.lyapunov
            )
        except ValueError as err:  # a non-Hurwitz linearisation has no Lyapunov matrix
            return Certification(applicable=False, reason=str(err))
        rng = np.random.default_rng(self.check_seed)
        draws = problem.sample_initial_conditions(rng, FRACTION_DRAWS)
        level_max = self.level_max
        if level_max is None:
            level_max = float(
                _quadratic(P, problem.x_f, np.vstack([draws, bench.sets.monte_carlo.x0])).max()
            )
        try:
            cert = certify_region(
                ClosedLoopEnclosure(problem, controller),
                P,
                level_max,
                branch=problem.n_states <= self.branch_max_states,
                resolution=self.resolution,
                max_boxes=self.max_boxes,
            )
        except ValueError as err:  # P not positive definite: A_cl is not Hurwitz
            return Certification(applicable=False, reason=str(err))
        loop = ClosedLoop.feedback(problem, controller)
        x_check = inside_ellipsoid(rng, P, problem.x_f, cert.level, self.check_count)
        check = _failures(loop, x_check, bench.simulation)
        mc = earlier["monte_carlo"]
        assert isinstance(mc, MonteCarlo)
        mc_failed = ~(np.nan_to_num(mc.simulation.final_norm, nan=np.inf) < STABILITY_THRESHOLD)
        inside_mc = cert.contains(mc.monte_carlo.x0)
        roa = None
        if self.roa_grid and problem.n_states == 2:
            roa = _empirical_region(problem, loop, self.roa_grid, bench.simulation)
        return Certification(
            applicable=True,
            certificate=cert,
            x_f=problem.x_f,
            lyapunov=which,
            level_max=level_max,
            radius=ball_radius(P, cert.level, problem.norm_matrix()),
            fraction=float(cert.contains(draws).mean()),
            check_x0=x_check,
            check_failures=int(check.sum()),
            mc_failures=int((mc_failed & inside_mc).sum()),
            mc_inside=int(inside_mc.sum()),
            roa=roa,
            seconds=time.process_time() - start,
        )


def _not_certifiable(problem: OptimalControlProblem, controller) -> str:
    """Why the certificate does not apply ('' where it does)."""
    if not certifiable(controller):
        return (
            f"{controller.name}: x_f is an equilibrium by construction only for λ-QRnet, "
            "u-QRnet and their jac variants"
        )
    if problem.chart_coordinates() is not None:
        return f"{problem.name}: its states live on a manifold (certified in a chart: not yet)"
    try:
        x = Interval.point(problem.x_f[None])
        problem.jac_x_enclosure(x)
        problem.dynamics_enclosure(x, Interval.point(problem.u_f[None]))
    except NotImplementedError as err:
        return str(err)
    return ""


def _quadratic(P: np.ndarray, x_f: np.ndarray, x: np.ndarray) -> np.ndarray:
    e = np.atleast_2d(x) - x_f
    return np.einsum("ni,ij,nj->n", e, P, e)


def inside_ellipsoid(
    rng: np.random.Generator, P: np.ndarray, x_f: np.ndarray, level: float, count: int
) -> np.ndarray:
    """``count`` states uniform in ``{eᵀPe ≤ level}``: ``e = √level · L⁻ᵀ z`` with ``P = LLᵀ``
    and ``z`` uniform in the unit ball."""
    n = x_f.size
    z = rng.standard_normal((count, n))
    z *= (rng.uniform(size=count) ** (1.0 / n) / np.linalg.norm(z, axis=1))[:, None]
    L = np.linalg.cholesky(P)
    e = np.linalg.solve(L.T, z.T).T * np.sqrt(level)
    return x_f + e


def ball_radius(P: np.ndarray, level: float, M: np.ndarray) -> float:
    """The largest ``ρ`` with ``{eᵀMe ≤ ρ²} ⊂ {eᵀPe ≤ level}``: ``√(level / λ_max(P, M))``, the
    largest generalised eigenvalue (``M``: the problem's norm, positive definite on the
    states it measures)."""
    if level <= 0:
        return 0.0
    return float(np.sqrt(level / scipy.linalg.eigh(P, M, eigvals_only=True)[-1]))


def _failures(loop: ClosedLoop, x0: np.ndarray, settings: SimulationSettings) -> np.ndarray:
    """Which initial conditions do not reach ``x_f`` (protocol §4.3's threshold)."""
    if len(x0) == 0:
        return np.zeros(0, dtype=bool)
    final = simulate(loop, x0, settings).final_norm
    return ~(np.nan_to_num(final, nan=np.inf) < STABILITY_THRESHOLD)


@dataclass(frozen=True)
class RegionGrid:
    """The empirical region of attraction on a grid over the sampler's box."""

    axes: tuple[np.ndarray, np.ndarray]
    converged: np.ndarray  # (len(axes[1]), len(axes[0]))


def _empirical_region(
    problem: OptimalControlProblem, loop: ClosedLoop, side: int, settings: SimulationSettings
) -> RegionGrid:
    bounds = problem.sampler_bounds()
    axes = (np.linspace(*bounds[0], side), np.linspace(*bounds[1], side))
    X1, X2 = np.meshgrid(*axes)
    x0 = problem.from_coefficients(np.stack([X1.ravel(), X2.ravel()], axis=1))
    return RegionGrid(axes, ~_failures(loop, x0, settings).reshape(X1.shape))


@dataclass
class Certification(Outcome):
    """The certificate of one controller and its cross-checks (see the module docstring)."""

    applicable: bool
    reason: str = ""
    certificate: Certificate | None = None
    x_f: np.ndarray = field(default_factory=lambda: np.zeros(0))
    lyapunov: str = ""
    level_max: float = float("nan")
    radius: float = float("nan")
    fraction: float = float("nan")
    check_x0: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    check_failures: int = 0
    mc_failures: int = 0
    mc_inside: int = 0
    roa: RegionGrid | None = None
    seconds: float = float("nan")

    def roa_fraction(self) -> tuple[float, int]:
        """The certified share of the empirical region's grid points, and the grid points
        inside ``Ω_c`` that failed."""
        if self.roa is None or self.certificate is None:
            return float("nan"), 0
        X1, X2 = np.meshgrid(*self.roa.axes)
        inside = self.certificate.contains(np.stack([X1.ravel(), X2.ravel()], 1))
        inside = inside.reshape(X1.shape)
        ok = self.roa.converged
        return float((inside & ok).sum() / max(ok.sum(), 1)), int((inside & ~ok).sum())

    def metrics(self) -> dict[str, float]:
        nan = float("nan")
        if self.certificate is None:
            out = dict.fromkeys(METRICS, nan)
            if self.applicable:  # locally unstable: nothing is certified
                out.update(certified_level=0.0, certified_radius=0.0, certified_fraction=0.0)
            return out
        cert = self.certificate
        gap = cert.counterexample_level / cert.level if cert.level > 0 else nan
        roa_fraction, roa_failures = self.roa_fraction()
        return {
            "certified_level": cert.level,
            "certified_radius": self.radius,
            "certified_fraction": self.fraction,
            "certified_roa_fraction": roa_fraction,
            "certificate_gap": gap if np.isfinite(gap) else nan,
            "certificate_seconds": self.seconds,
            "certificate_check_failures": float(self.check_failures + roa_failures),
            "certificate_mc_failures": float(self.mc_failures),
        }

    def record(self) -> dict[str, Any]:
        if self.certificate is None:
            return {"certificate": {"applicable": self.applicable, "reason": self.reason}}
        cert = self.certificate
        out: dict[str, Any] = {
            "applicable": True,
            "lyapunov": self.lyapunov,
            "P": cert.P,
            "level": cert.level,
            "level_max": self.level_max,
            "inner_level": cert.inner_level,
            "counterexample_level": cert.counterexample_level,
            "boxes": cert.boxes,
            "complete": cert.complete,
            "verifier_seconds": cert.seconds,
            "check_count": len(self.check_x0),
            "mc_inside": self.mc_inside,
        }
        if self.roa is not None:
            out["roa_grid"] = {
                "axes": [a.tolist() for a in self.roa.axes],
                "converged": self.roa.converged.astype(int).tolist(),
            }
        return {"certificate": out}

    def pictures(self, bench: Bench, title: str) -> dict[str, Figure]:
        """``certificate.png`` for two-state problems: ``Ω_c`` over the empirical region of
        attraction (where computed), with the checked initial conditions."""
        if not self.applicable or self.certificate is None or bench.problem.n_states != 2:
            return {}
        from src.evaluation.pictures import certificate_figure

        return {
            "certificate.png": certificate_figure(
                self.certificate,
                self.x_f,
                self.check_x0,
                self.roa,
                bench.problem.state_names,
                title,
            )
        }
