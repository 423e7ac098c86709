"""How a robustness margin is searched (:mod:`src.evaluation.robustness`): bisection for the
largest stable value of an imperfection (:func:`largest_stable`), the verdict at one value on
the whole set of initial conditions (:class:`Verdicts`), and the plants of the model-error
margins (:func:`perturbed_plant`)."""

from __future__ import annotations

import functools
from collections.abc import Callable

import numpy as np

from src.problems import make_problem
from src.problems.base import OptimalControlProblem
from src.simulation.closed_loop import ClosedLoop, FeedbackController
from src.simulation.sampled_data import SampledLoop, simulate_sampled
from src.simulation.simulate import SimulationSettings, simulate

#: The name of the actuator gain among the parameters a margin is searched for.
ACTUATOR_GAIN = "input_gain"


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


class Verdicts:
    """Whether the controller stabilises every initial condition of ``x0`` under one
    imperfection (final norms below ``threshold``; with noise, ultimately within
    ``noise_ball``), each verdict simulated once (the nominal loop starts every search).

    The row that failed the latest failing verdict is simulated first, alone: a failing case
    usually fails there too, and one trajectory costs a fraction of the set (the verdict is
    the whole set's)."""

    def __init__(
        self,
        problem: OptimalControlProblem,
        controller: FeedbackController,
        x0: np.ndarray,
        settings: SimulationSettings,
        noisy_settings: SimulationSettings,
        threshold: float,
        noise_ball: float,
    ) -> None:
        self.problem, self.controller, self.x0 = problem, controller, x0
        self.settings, self.noisy_settings = settings, noisy_settings
        self.threshold, self.noise_ball = threshold, noise_ball
        self.witnesses: list[int] = []  # rows that failed a verdict, the latest first
        self.count = 0
        self.sampled = functools.cache(self._sampled)
        self.continuous = functools.cache(self._continuous)

    def every_row(self, scores: Callable[[np.ndarray], np.ndarray]) -> bool:
        """Whether every row passes, ``scores(rows)`` being the rows' final norms over what
        passing allows (``< 1`` passes)."""
        self.count += 1
        rows, witnesses = np.arange(len(self.x0)), self.witnesses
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

    def _sampled(self, loop: SampledLoop) -> bool:
        """The verdict on the sampled-data ``loop`` (a noisy one: ultimately bounded)."""
        noisy = loop.noise > 0

        def scores(rows: np.ndarray) -> np.ndarray:
            run = simulate_sampled(
                self.problem,
                self.controller,
                self.x0[rows],
                loop,
                self.noisy_settings if noisy else self.settings,
                rows=rows,
                stop_on_divergence=True,
            )
            return run.tail_norm / self.noise_ball if noisy else run.final_norm / self.threshold

        return self.every_row(scores)

    def _continuous(self, parameter: str | None, deviation: float) -> bool:
        """The verdict on the continuous loop with ``parameter`` (or the actuator gain)
        deviating by ``deviation`` (relative)."""
        problem, controller = self.problem, self.controller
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
        return self.every_row(
            lambda rows: simulate(loop, self.x0[rows], self.settings).final_norm / self.threshold
        )

    def parameter(self, name: str, sign: int, delta: float) -> bool:
        """The verdict at ``p(1 + sign·delta)``, the nominal loop's at ``delta = 0``."""
        return self.continuous(None, 0.0) if delta == 0 else self.continuous(name, sign * delta)
