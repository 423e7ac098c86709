"""Robustness margins of a controller: delay, sampling, noise, model error, settling.

The paper's section 4 calls its three tests "just a starting point" and names these. Each
nonlinear margin is the largest value of one imperfection at which the controller still
stabilises every initial condition of a (seeded subset of the) Monte Carlo set, found by
bisection on :func:`~src.evaluation.sampled_data.simulate_sampled` (delay, sampling period,
noise) or on the continuous simulator with a perturbed plant (parameters, actuator gain):

- **delay** ``τ = d h`` at the nominal period ``h``, ``d`` bisected over the integers;
- **sampling period** ``h`` with no delay;
- **noise** scale ``σ`` at the nominal period; stable means ultimately bounded, every
  trajectory's largest norm over the last tenth of the horizon below ``noise_ball``
  (integrated with the absolute tolerance scaled from ``threshold`` to ``noise_ball``, the
  same fraction of what the verdict judges);
- **parameters**: the relative deviation ``δ`` of each named plant parameter, each direction
  (``p(1 ± δ)``, the problem rebuilt with it, :func:`perturbed_plant`), and of the actuator
  gain ``g = 1 ± δ``.

Otherwise stable means every final norm below ``threshold`` (protocol §4.3). Either way no
trajectory may leave the simulators' divergence ball, which ``escape`` (where set) narrows to
``escape`` times the set's initial distance ``max ‖x0 - x_f‖``: on Burgers a loop past a
margin does not blow up but oscillates far from ``x_f`` to the horizon, at the small steps
a large state needs, while every loop that converges stays within its initial distance (the
docs/robustness.md); an oscillator such as Van der Pol swings out and back, and
keeps the simulators' ball. A verdict is the whole set's: a sampled run ends at the first
trajectory that leaves, and the initial condition that failed the latest failing verdict is
simulated first, alone: where it fails again (the usual case past a margin) the other rows
are not run.
A margin equal to its search's upper end means "at least that"; 0 means the nominal case
already fails (the sampling period's search starts at the nominal period, which it reports
then). The **stabilisation time** (until ``‖x - x_f‖`` stays below 1 % of ``‖x0 - x_f‖``,
median and worst) comes from the ideal loop, and the **linear delay margin** at the
closed-loop equilibrium from the linearisation's frequency response
(:func:`linear_delay_margin`, in the problem's chart where it has one:
:func:`closed_loop_linearisation`), to compare with the nonlinear one.
"""

from __future__ import annotations

import functools
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import ClassVar

import numpy as np
import scipy.optimize

from src.evaluation.closed_loop import ClosedLoop, FeedbackController
from src.evaluation.monte_carlo import STABILITY_THRESHOLD
from src.evaluation.sampled_data import SampledLoop, simulate_sampled
from src.evaluation.simulate import SimulationSettings, simulate
from src.evaluation.stability import LinearStability, linear_stability
from src.problems import make_problem
from src.problems.base import OptimalControlProblem
from src.settings import check_fields, require

#: The name of the actuator gain among the parameters a margin is searched for.
ACTUATOR_GAIN = "input_gain"


@dataclass(frozen=True)
class RobustnessSettings:
    """What the robustness margins search, and how finely.

    ``count``: the first ``count`` initial conditions of the Monte Carlo set; ``period``: the
    nominal sampling period ``h``; ``max_*``: the upper end of each search; ``parameters``:
    the plant parameters perturbed (``None``: :func:`perturbable_parameters`);
    ``tolerance``: a bisection stops when its bracket is narrower than this fraction of its
    lower end (one sample for the delay); ``t_final``: the horizon of every simulation;
    ``escape``: a trajectory farther than this multiple of the set's initial distance from
    ``x_f`` has failed (``None``: farther than the simulation's ``divergence_norm``);
    ``rtol``, ``atol``: the integrator's tolerances (a verdict at ``threshold`` does not need
    the Monte Carlo test's; with noise ``atol`` is scaled by ``noise_ball / threshold``).
    """

    config_path: ClassVar[str] = "eval.robustness"

    count: int = 20
    period: float = 0.05
    max_delay: float = 2.0
    max_period: float = 2.0
    max_noise: float = 0.5
    noise_ball: float = 0.1
    noise_seed: int = 0
    max_deviation: float = 1.0
    parameters: tuple[str, ...] | None = None
    tolerance: float = 0.05
    t_final: float = 40.0
    escape: float | None = None
    threshold: float = STABILITY_THRESHOLD
    rtol: float = 1e-4
    atol: float = 1e-6

    def __post_init__(self) -> None:
        check_fields(self)
        require(self.count >= 1, self, "count", "must be at least 1")
        for name in (
            "period",
            "max_delay",
            "max_noise",
            "noise_ball",
            "max_deviation",
            "t_final",
            "threshold",
        ):
            require(getattr(self, name) > 0, self, name, "must be positive")
        require(self.max_period > self.period, self, "max_period", "must exceed period")
        require(self.max_delay >= self.period, self, "max_delay", "must be at least one period")
        require(0 < self.tolerance < 1, self, "tolerance", "must be in (0, 1)")
        require(self.noise_seed >= 0, self, "noise_seed", "must be non-negative")
        require(self.rtol < 1, self, "rtol", "must be below 1")
        require(
            self.escape is None or self.escape > 1,
            self,
            "escape",
            "must exceed 1 (the initial distance)",
        )

    def simulation(
        self, base: SimulationSettings, radius: float, noise: bool = False
    ) -> SimulationSettings:
        """``base`` with this search's horizon, tolerances (no loose stretch) and its ball
        narrowed to ``escape·radius`` (``radius``: the set's largest initial distance from
        ``x_f``); ``noise``: for a noisy loop's verdict, at ``noise_ball``, not ``threshold``."""
        ball = base.divergence_norm if self.escape is None else self.escape * radius
        return replace(
            base,
            t_final=self.t_final,
            divergence_norm=min(base.divergence_norm, ball),
            rtol=self.rtol,
            atol=self.atol * (self.noise_ball / self.threshold if noise else 1.0),
            loose_after=max(base.loose_after, self.t_final),
        )


@dataclass
class Margins:
    """The margins of one controller (see the module docstring); ``parameters`` maps a
    parameter's name to its ``(downward, upward)`` relative margins, ``phases`` each
    search's seconds."""

    delay: float
    period: float
    noise: float
    parameters: dict[str, tuple[float, float]]
    stabilisation_median: float
    stabilisation_worst: float
    linear_delay: float
    n_simulations: int
    seconds: float
    phases: dict[str, float] = field(default_factory=dict)

    def metrics(self) -> dict[str, float]:
        """Flat metrics: ``margin_*``, ``stabilisation_time_*``, ``linear_delay_margin`` and the
        number of verdicts the searches took (``robustness_simulations``; the seconds are the
        report's)."""
        out = {
            "margin_delay": self.delay,
            "margin_period": self.period,
            "margin_noise": self.noise,
        }
        for name, (down, up) in self.parameters.items():
            out[f"margin_{name}_down"], out[f"margin_{name}_up"] = down, up
        out.update(
            stabilisation_time_median=self.stabilisation_median,
            stabilisation_time_worst=self.stabilisation_worst,
            linear_delay_margin=self.linear_delay,
            robustness_simulations=float(self.n_simulations),
        )
        return out


def largest_stable(
    stable: Callable[[float], bool],
    lower: float,
    upper: float,
    tolerance: float,
    integer: bool = False,
) -> float:
    """The largest value in ``[lower, upper]`` at which ``stable`` holds, by bisection,
    assuming it holds below some threshold and fails above it; ``upper`` if it holds there,
    ``lower`` if it fails at ``lower``."""
    if not stable(lower):
        return lower
    if stable(upper):
        return upper
    lo, hi = lower, upper
    while hi - lo > (1 if integer else tolerance * max(lo, tolerance * upper)):
        mid = (lo + hi) // 2 if integer else 0.5 * (lo + hi)
        if stable(mid):
            lo = mid
        else:
            hi = mid
    return lo


def perturbed_plant(
    problem: OptimalControlProblem, parameter: str, deviation: float
) -> OptimalControlProblem:
    """The problem rebuilt with ``parameter`` multiplied by ``1 + deviation``."""
    config = problem.config()
    if parameter not in config or isinstance(config[parameter], bool | str | list):
        raise ValueError(f"{parameter!r} is not a numeric parameter of {problem.name}")
    params = {k: v for k, v in config.items() if k != "name"}
    params[parameter] = params[parameter] * (1.0 + deviation)
    return make_problem(problem.name, **params)


def perturbable_parameters(problem: OptimalControlProblem) -> tuple[str, ...]:
    """The float parameters of the problem's ``config()`` that ``f`` depends on (a bound such
    as ``u_max`` acts through the controller, not the plant), and the actuator gain.

    A parameter counts when a 10 % change of it changes ``f`` at five sampled states and
    random controls."""
    rng = np.random.default_rng(0)
    x = problem.sample_initial_conditions(rng, 5)
    u = rng.standard_normal((5, problem.n_controls))
    nominal = problem.dynamics(x, u)
    names = [
        name
        for name, value in problem.config().items()
        if isinstance(value, float)
        and not np.array_equal(perturbed_plant(problem, name, 0.1).dynamics(x, u), nominal)
    ]
    return (*names, ACTUATOR_GAIN)


def closed_loop_linearisation(
    problem: OptimalControlProblem, controller: FeedbackController, x_bar: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(A, B, K)`` of the loop ``ẋ = f(x, û(x))`` linearised at ``x_bar``: ``f_x``, ``f_u``
    and ``û_x``; on a problem's chart (:meth:`~src.problems.base.OptimalControlProblem.
    chart_coordinates` ``C``, :meth:`~src.problems.base.OptimalControlProblem.lift`), those of
    ``ż = Cᵀf(x(z), û(x(z)))``, ``CᵀA ∂x/∂z``, ``CᵀB`` and ``K ∂x/∂z``, as local stability
    judges it (a conserved quantity's zero eigenvalue left out)."""
    x = np.asarray(x_bar, dtype=np.float64)[None]
    u = controller.control(x)
    A, B, K = problem.jac_x(x, u)[0], problem.jac_u(x, u)[0], controller.control_jacobian(x)[0]
    chart = problem.chart_coordinates()
    if chart is None:
        return A, B, K
    dx_dz = problem.lift(chart.T @ x[0])[1]
    return chart.T @ A @ dx_dz, chart.T @ B, K @ dx_dz


def linear_delay_margin(A: np.ndarray, B: np.ndarray, K: np.ndarray, points: int = 4000) -> float:
    """The smallest delay ``τ`` at which ``ẋ = A x + B K x(t - τ)`` loses stability.

    The characteristic equation ``det(sI - A - BK e^{-sτ}) = 0`` has a root ``s = jω`` iff an
    eigenvalue ``g`` of ``G(jω) = K (jωI - A)⁻¹ B`` equals ``e^{jωτ}``: at each frequency
    where ``|g| = 1`` (located by Brent's method between grid points), ``τ = arg g / ω`` with
    the argument in ``[0, 2π)``. ``0`` if ``A + BK`` is not Hurwitz, ``∞`` if no eigenvalue
    reaches the unit circle.
    """
    A, B, K = (np.atleast_2d(np.asarray(a, dtype=float)) for a in (A, B, K))
    if np.max(np.linalg.eigvals(A + B @ K).real) >= 0:
        return 0.0
    n = A.shape[0]
    scale = max(1.0, float(np.max(np.abs(np.linalg.eigvals(A)))), float(np.linalg.norm(B @ K)))
    omega = np.geomspace(1e-4, 1e2 * scale, points)

    def eigenvalues(w: np.ndarray) -> np.ndarray:
        out = []
        for chunk in np.array_split(np.atleast_1d(w), max(1, w.size // 256)):
            M = 1j * chunk[:, None, None] * np.eye(n) - A
            G = K @ np.linalg.solve(M, np.broadcast_to(B, (chunk.size, *B.shape)))
            g = np.linalg.eigvals(G)
            out.append(np.take_along_axis(g, np.argsort(-np.abs(g), axis=1), axis=1))
        return np.concatenate(out)

    g = eigenvalues(omega)
    margin = math.inf
    for k in range(g.shape[1]):
        excess = np.abs(g[:, k]) - 1.0
        for i in np.flatnonzero(np.sign(excess[:-1]) != np.sign(excess[1:])):
            w = scipy.optimize.brentq(
                lambda v, k=k: abs(eigenvalues(np.array([v]))[0, k]) - 1.0,
                omega[i],
                omega[i + 1],
                xtol=1e-14,
                rtol=1e-12,
            )
            phase = float(np.angle(eigenvalues(np.array([w]))[0, k])) % (2 * np.pi)
            margin = min(margin, phase / w)
    return margin


def stabilisation_times(
    closed_loop: ClosedLoop, x0: np.ndarray, settings: SimulationSettings, fraction: float = 0.01
) -> np.ndarray:
    """Per initial condition, the time after which ``‖x - x_f‖ ≤ fraction·‖x0 - x_f‖`` for
    good (the ideal loop, dense output); ``∞`` where the trajectory does not converge."""
    sim = simulate(closed_loop, x0, settings, record=True, dense_points=4)
    norm0 = closed_loop.problem.norm(x0)
    times = np.full(len(x0), np.inf)
    for i, tr in enumerate(sim.trajectories):
        if not sim.final_norm[i] < fraction * norm0[i]:
            continue
        above = np.flatnonzero(closed_loop.problem.norm(tr.x) > fraction * norm0[i])
        times[i] = tr.t[above[-1] + 1] if above.size else 0.0
    return times


def robustness_margins(
    problem: OptimalControlProblem,
    controller: FeedbackController,
    x0: np.ndarray,
    settings: RobustnessSettings | None = None,
    simulation: SimulationSettings | None = None,
    progress: Callable[[str], None] | None = None,
    linear: LinearStability | None = None,
) -> Margins:
    """Every margin of ``controller`` from the initial conditions ``x0`` (the first
    ``settings.count`` rows are used); ``linear``: the closed-loop equilibrium, where the
    caller has already found it (:func:`~src.evaluation.stability.linear_stability`)."""
    s = settings or RobustnessSettings()
    x0 = np.asarray(x0, dtype=float)[: s.count]
    radius = float(np.max(problem.norm(x0)))
    sim_settings = s.simulation(simulation or SimulationSettings(), radius)
    noisy_settings = s.simulation(simulation or SimulationSettings(), radius, noise=True)
    start, n_sim = time.perf_counter(), 0
    phases: dict[str, float] = {}
    phase_start = [time.perf_counter(), None]

    def say(phase: str) -> None:
        """Start timing ``phase`` (closing the one before) and tell ``progress``."""
        now = time.perf_counter()
        if phase_start[1] is not None:
            phases[phase_start[1]] = now - phase_start[0]
        phase_start[:] = [now, phase]
        if progress is not None:
            progress(phase)

    witnesses: list[int] = []  # rows that failed a verdict, the latest first

    def every_row_stable(scores: Callable[[np.ndarray], np.ndarray]) -> bool:
        """Whether every initial condition passes, ``scores(rows)`` being the rows' final
        norms over what passing allows (``< 1`` passes). The row that failed the latest
        failing verdict is simulated first, alone: a failing case usually fails there too,
        and one trajectory costs a fraction of the set (the verdict is the whole set's)."""
        nonlocal n_sim
        n_sim += 1
        rows = np.arange(len(x0))
        if witnesses:
            if not scores(np.array(witnesses[:1]))[0] < 1:
                return False
            rows = np.delete(rows, witnesses[0])
        score = scores(rows)
        if not np.all(score < 1):
            worst = int(rows[np.argmax(np.where(score < 1, -np.inf, score))])
            witnesses[:] = [worst, *(w for w in witnesses if w != worst)]
            return False
        return True

    # the nominal loop starts every search: each verdict is simulated once
    @functools.cache
    def sampled_stable(loop: SampledLoop) -> bool:
        def scores(rows: np.ndarray) -> np.ndarray:
            settings = noisy_settings if loop.noise > 0 else sim_settings
            run = simulate_sampled(
                problem, controller, x0[rows], loop, settings, rows=rows, stop_on_divergence=True
            )
            if loop.noise > 0:
                return run.tail_norm / s.noise_ball
            return run.final_norm / s.threshold

        return every_row_stable(scores)

    @functools.cache
    def continuous_stable(parameter: str | None, deviation: float) -> bool:
        gain = 1.0 + deviation if parameter == ACTUATOR_GAIN else 1.0
        if parameter in (None, ACTUATOR_GAIN):
            plant = problem
        else:
            plant = perturbed_plant(problem, parameter, deviation)
        loop = ClosedLoop(
            plant,
            lambda _t, x: gain * controller.control(x),
            lambda _t, x: gain * controller.control_jacobian(x),
        )
        return every_row_stable(
            lambda rows: simulate(loop, x0[rows], sim_settings).final_norm / s.threshold
        )

    h = s.period
    nominal = SampledLoop(period=h, noise_seed=s.noise_seed)
    say("delay")
    d = largest_stable(
        lambda d: sampled_stable(replace(nominal, delay=int(d))),
        0,
        math.floor(s.max_delay / h * (1 + 1e-12)),  # 2.0 // 0.05 is 39.0
        s.tolerance,
        integer=True,
    )
    say("sampling period")
    period = largest_stable(
        lambda p: sampled_stable(replace(nominal, period=p)), h, s.max_period, s.tolerance
    )
    say("noise")
    noise = largest_stable(
        lambda sigma: sampled_stable(replace(nominal, noise=sigma)),
        0.0,
        s.max_noise,
        s.tolerance,
    )
    parameters = {}
    upper = {-1: min(s.max_deviation, 0.99), 1: s.max_deviation}
    for name in s.parameters if s.parameters is not None else perturbable_parameters(problem):
        say(f"parameter {name}")

        def check(delta: float, sign: int, name: str = name) -> bool:
            return (
                continuous_stable(None, 0.0)
                if delta == 0
                else continuous_stable(name, sign * delta)
            )

        parameters[name] = tuple(
            largest_stable(lambda v, sign=sign: check(v, sign), 0.0, upper[sign], s.tolerance)
            for sign in (-1, 1)
        )
    say("stabilisation time and linear delay margin")
    ideal = ClosedLoop.feedback(problem, controller)
    times = stabilisation_times(ideal, x0, sim_settings)
    n_sim += 1
    lin = linear if linear is not None else linear_stability(problem, controller)
    linear = (
        linear_delay_margin(*closed_loop_linearisation(problem, controller, lin.equilibrium))
        if lin.converged
        else 0.0
    )
    phases[phase_start[1]] = time.perf_counter() - phase_start[0]
    return Margins(
        delay=d * h,
        period=period,
        noise=noise,
        parameters=parameters,
        stabilisation_median=float(np.median(times)),
        stabilisation_worst=float(np.max(times)),
        linear_delay=float(linear),
        n_simulations=n_sim,
        phases=phases,
        seconds=time.perf_counter() - start,
    )
