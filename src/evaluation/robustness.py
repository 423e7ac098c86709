"""Robustness margins of a controller: delay, sampling, noise, model error, settling.

The paper's section 4 calls its three tests "just a starting point" and names these. Each
nonlinear margin is the largest value of one imperfection at which the controller still
stabilises every initial condition of a (seeded subset of the) Monte Carlo set, found by
bisection on :func:`~src.simulation.sampled_data.simulate_sampled` (delay, sampling period,
noise) or on the continuous simulator with a perturbed plant (parameters, actuator gain):

- **delay** ``τ = d h`` at the nominal period ``h``, ``d`` bisected over the integers;
- **sampling period** ``h`` with no delay;
- **noise** scale ``σ`` at the nominal period; stable means ultimately bounded, every
  trajectory's largest norm over the last tenth of the horizon below ``noise_ball``
  (integrated with the absolute tolerance scaled from ``threshold`` to ``noise_ball``, the
  same fraction of what the verdict judges);
- **parameters**: the relative deviation ``δ`` of each named plant parameter, each direction
  (``p(1 ± δ)``, the problem rebuilt with it,
  :func:`~src.evaluation.margin_search.perturbed_plant`), and of the actuator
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
(:mod:`src.evaluation.delay_margin`, in the problem's chart where it has one), to compare
with the nonlinear one. The searches are :mod:`src.evaluation.margin_search`'s.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace

import numpy as np

from src.evaluation.base import Bench, ClosedLoopTest, Outcome
from src.evaluation.delay_margin import closed_loop_linearisation, linear_delay_margin
from src.evaluation.margin_search import (
    Verdicts,
    largest_stable,
    perturbable_parameters,
)
from src.evaluation.monte_carlo import STABILITY_THRESHOLD
from src.evaluation.stability import LinearStability, linear_stability
from src.problems.base import OptimalControlProblem
from src.settings import check_fields, require
from src.simulation.closed_loop import ClosedLoop, FeedbackController
from src.simulation.sampled_data import SampledLoop
from src.simulation.simulate import SimulationSettings, simulate


@dataclass(frozen=True)
class RobustnessTest(ClosedLoopTest):
    """The robustness margins (:func:`robustness_margins`): what they search, and how finely.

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

    name = "robustness"
    after = ("linear_stability",)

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

    def run(self, bench: Bench, earlier: Mapping[str, Outcome]) -> Margins:
        """The margins from the Monte Carlo set's first ``count`` initial conditions."""
        linear = earlier["linear_stability"]
        assert isinstance(linear, LinearStability)
        x0 = bench.sets.monte_carlo.x0
        return robustness_margins(
            bench.problem, bench.controller, x0, self, bench.simulation, linear=linear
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
class Margins(Outcome):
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


class _Phases:
    """The seconds of each phase of the search, told to ``progress`` as it starts."""

    def __init__(self, progress: Callable[[str], None] | None) -> None:
        self.progress, self.seconds = progress, {}
        self.current: str | None = None
        self.start = time.perf_counter()

    def begin(self, phase: str | None) -> None:
        now = time.perf_counter()
        if self.current is not None:
            self.seconds[self.current] = now - self.start
        self.current, self.start = phase, now
        if phase is not None and self.progress is not None:
            self.progress(phase)


def robustness_margins(
    problem: OptimalControlProblem,
    controller: FeedbackController,
    x0: np.ndarray,
    settings: RobustnessTest | None = None,
    simulation: SimulationSettings | None = None,
    progress: Callable[[str], None] | None = None,
    linear: LinearStability | None = None,
) -> Margins:
    """Every margin of ``controller`` from the initial conditions ``x0`` (the first
    ``settings.count`` rows are used); ``linear``: the closed-loop equilibrium, where the
    caller has already found it (:func:`~src.evaluation.stability.linear_stability`)."""
    s = settings or RobustnessTest()
    start = time.perf_counter()
    x0 = np.asarray(x0, dtype=float)[: s.count]
    radius = float(np.max(problem.norm(x0)))
    base = simulation or SimulationSettings()
    verdicts = Verdicts(
        problem,
        controller,
        x0,
        s.simulation(base, radius),
        s.simulation(base, radius, noise=True),
        s.threshold,
        s.noise_ball,
    )
    phases = _Phases(progress)
    h = s.period
    nominal = SampledLoop(period=h, noise_seed=s.noise_seed)
    phases.begin("delay")
    d = largest_stable(
        lambda d: verdicts.sampled(replace(nominal, delay=int(d))),
        0,
        math.floor(s.max_delay / h * (1 + 1e-12)),  # 2.0 // 0.05 is 39.0
        s.tolerance,
        integer=True,
    )
    phases.begin("sampling period")
    period = largest_stable(
        lambda p: verdicts.sampled(replace(nominal, period=p)), h, s.max_period, s.tolerance
    )
    phases.begin("noise")
    noise = largest_stable(
        lambda sigma: verdicts.sampled(replace(nominal, noise=sigma)), 0.0, s.max_noise, s.tolerance
    )
    parameters = {}
    upper = {-1: min(s.max_deviation, 0.99), 1: s.max_deviation}
    for name in s.parameters if s.parameters is not None else perturbable_parameters(problem):
        phases.begin(f"parameter {name}")
        parameters[name] = tuple(
            largest_stable(
                lambda v, sign=sign, name=name: verdicts.parameter(name, sign, v),
                0.0,
                upper[sign],
                s.tolerance,
            )
            for sign in (-1, 1)
        )
    phases.begin("stabilisation time and linear delay margin")
    times = stabilisation_times(ClosedLoop.feedback(problem, controller), x0, verdicts.settings)
    lin = linear if linear is not None else linear_stability(problem, controller)
    linear_delay = (
        linear_delay_margin(*closed_loop_linearisation(problem, controller, lin.equilibrium))
        if lin.converged
        else 0.0
    )
    phases.begin(None)
    return Margins(
        delay=d * h,
        period=period,
        noise=noise,
        parameters=parameters,
        stabilisation_median=float(np.median(times)),
        stabilisation_worst=float(np.max(times)),
        linear_delay=float(linear_delay),
        n_simulations=verdicts.count + 1,
        phases=phases.seconds,
        seconds=time.perf_counter() - start,
    )
