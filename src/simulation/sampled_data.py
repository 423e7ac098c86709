"""The sampled-data closed loop: a feedback controller as it runs on a computer.

The paper's tests close the loop in continuous time, ``ẋ = f(x, û(x))``. A digital controller
measures the state every ``h`` (``t_k = k h``), with noise, ``y_k = x(t_k) + n_k``; computes the
control from the measurement taken ``d`` samples earlier (a delay ``τ = d h``); adds an actuator
disturbance ``w`` and holds the result over the interval (zero-order hold),

    u_k = û(y_{k-d}) + w,   ẋ = f(x, g u_k) on [t_k, t_{k+1}),

``g`` the actuator gain. Between samples the plant is integrated exactly, to the integrator's
tolerance, by the simulation driver (:func:`~src.simulation.driver.integrate`) over the
batched Radau IIA, restarted at each sample, every initial condition at once; the held input
is part of the integrated state (``z = [x, c, g u_k]``, ``ż = [f(x, v), L(x, v), 0]``), so
the batch bookkeeping is the driver's own. Before ``t = 0`` the plant rests at ``x0``: the
first ``d`` controls come from measurements of ``x0``.

The stopping rules are the continuous simulator's (:class:`~src.simulation.simulate.
SimulationSettings`), checked at the sampling instants: leaving the ball ``divergence_norm``,
a steady state ``‖f(x_k, v_k)‖₂ < f_tol`` (for the input about to be applied; never with
noise, which keeps the loop moving), ``t_final``. The plant may differ from the problem the
controller was designed for (model error): it is any problem, typically the nominal one built
with other parameters.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from src.problems.base import OptimalControlProblem
from src.settings import check_fields, require
from src.simulation.closed_loop import FeedbackController
from src.simulation.driver import LoopState, SaveAt, integrate
from src.simulation.events import Status
from src.simulation.radau import BatchedRadau
from src.simulation.simulate import SimulationSettings
from src.simulation.solution import Simulation, SimulationStats, final_norms, initial_states


@dataclass(frozen=True)
class SampledLoop:
    """How the controller is run: period ``h``, delay ``d`` samples, noise, disturbance, gain.

    ``noise`` is the scale ``σ`` of Gaussian measurement noise, ``E‖n_k‖² = σ²`` in the
    problem's norm, drawn from ``noise_seed`` and the sample's number, row by row (a run is
    reproducible, and the first initial conditions of a set keep their noise in a smaller
    batch); ``disturbance`` the additive actuator disturbance ``w`` (empty: none);
    ``input_gain`` the actuator gain ``g``.
    """

    config_path: ClassVar[str] = "SampledLoop"

    period: float = 0.01
    delay: int = 0
    noise: float = 0.0
    noise_seed: int = 0
    disturbance: tuple[float, ...] = ()
    input_gain: float = 1.0

    def __post_init__(self) -> None:
        check_fields(self)
        require(self.period > 0, self, "period", "must be positive")
        require(self.delay >= 0, self, "delay", "must be a non-negative number of samples")
        require(self.noise >= 0, self, "noise", "must be non-negative")
        require(self.noise_seed >= 0, self, "noise_seed", "must be non-negative")
        require(np.isfinite(self.input_gain), self, "input_gain", "must be finite")
        require(all(np.isfinite(self.disturbance)), self, "disturbance", "must be finite")

    @property
    def time_delay(self) -> float:
        """``τ = d h``."""
        return self.delay * self.period


class _HeldInputPlant:
    """``ż = [f(x, v), L(x, v), 0]`` for ``z = [x, c, v]`` and its Jacobian."""

    def __init__(self, plant: OptimalControlProblem) -> None:
        self.plant = plant
        self.n, self.m = plant.n_states, plant.n_controls

    def split(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return z[:, : self.n], z[:, self.n + 1 :]

    def rhs(self, _t: np.ndarray, z: np.ndarray) -> np.ndarray:
        x, v = self.split(z)
        out = np.zeros_like(z)
        out[:, : self.n] = self.plant.dynamics(x, v)
        out[:, self.n] = self.plant.running_cost(x, v)
        return out

    def jacobian(self, _t: np.ndarray, z: np.ndarray) -> np.ndarray:
        n = self.n
        x, v = self.split(z)
        lx, lv = self.plant.running_cost_grad(x, v)
        out = np.zeros((z.shape[0], z.shape[1], z.shape[1]))
        out[:, :n, :n] = self.plant.jac_x(x, v)
        out[:, :n, n + 1 :] = self.plant.jac_u(x, v)
        out[:, n, :n] = lx
        out[:, n, n + 1 :] = lv
        return out


def _noise_scale(problem: OptimalControlProblem) -> float:
    """``1/√(Σ_i ‖e_i‖²)``: standard normal components scaled by it have ``E‖n‖² = 1`` in
    the problem's norm (``E nᵀWn = tr W`` for any quadratic norm)."""
    basis = problem.x_f + np.eye(problem.n_states)
    return float(1.0 / np.sqrt(np.sum(problem.norm(basis) ** 2)))


class _DigitalController:
    """The controller's side of the loop: it measures (with noise), keeps the last ``d + 1``
    measurements, and computes the input held over the next interval from the oldest."""

    def __init__(
        self,
        plant: OptimalControlProblem,
        controller: FeedbackController,
        loop: SampledLoop,
        x0: np.ndarray,
        rows: np.ndarray | None,
    ) -> None:
        n, m, B = plant.n_states, plant.n_controls, x0.shape[0]
        w = np.zeros(m) if not loop.disturbance else np.asarray(loop.disturbance, dtype=float)
        if w.shape != (m,):
            raise ValueError(f"disturbance: must have {m} components, got {len(loop.disturbance)}")
        numbers = np.arange(B) if rows is None else np.asarray(rows, dtype=np.int64)
        if numbers.shape != (B,) or (B and numbers.min() < 0):
            raise ValueError(f"rows: must be {B} non-negative row numbers, got {rows}")
        self.controller, self.loop, self.w, self.numbers = controller, loop, w, numbers
        self.n, self.noise_scale = n, loop.noise * _noise_scale(plant)
        # the plant rests at x0 before t = 0: the first d + 1 measurements are of x0
        self.buffer = [self.measure(0, x0)] * (loop.delay + 1)

    def measure(self, k: int, x: np.ndarray) -> np.ndarray:
        """``y_k = x(t_k) + n_k``, every row."""
        if self.loop.noise == 0:
            return x
        shape = (self.numbers.max() + 1, self.n)
        draw = np.random.default_rng([self.loop.noise_seed, k]).standard_normal(shape)
        return x + self.noise_scale * draw[self.numbers]

    def hold(self, z: np.ndarray, running: np.ndarray) -> None:
        """Set the held input of the rows ``running`` of ``z``: ``g (û(y_{k-d}) + w)``."""
        with np.errstate(all="ignore"):
            u = self.loop.input_gain * (self.controller.control(self.buffer[0][running]) + self.w)
        z[running, self.n + 1 :] = u

    def sample(self, k: int, z: np.ndarray, running: np.ndarray) -> None:
        """Measure the rows ``running`` at ``t_k`` and hold the input for the next interval
        (rows stopped keep a stale measurement)."""
        y = self.buffer[0].copy()
        y[running] = self.measure(k, z[:, : self.n])[running]
        self.buffer = [*self.buffer[1:], y] if self.loop.delay else [y]
        self.hold(z, running)


@dataclass
class _Settling:
    """How each trajectory settles: its largest norm in the tail of the run, and the last
    sampling instant at which it was still far from ``x_f``."""

    norm0: np.ndarray
    t_tail: float
    settle_fraction: float
    tail_norm: np.ndarray
    settling_time: np.ndarray

    @classmethod
    def start(cls, plant, x0, t_final: float, tail: float, settle_fraction: float) -> _Settling:
        if not 0 < tail <= 1:
            raise ValueError(f"tail: must be in (0, 1], got {tail}")
        if not 0 < settle_fraction < 1:
            raise ValueError(f"settle_fraction: must be in (0, 1), got {settle_fraction}")
        norm0, t_tail = plant.norm(x0), t_final * (1.0 - tail)
        tail_norm = np.where(t_tail <= 0, norm0, 0.0)
        return cls(norm0, t_tail, settle_fraction, tail_norm, np.zeros(len(x0)))

    def observe(self, t: float, running, norm, alive) -> None:
        """The norms ``norm`` of the rows ``running`` at the sampling instant ``t``."""
        far = alive & (norm > self.settle_fraction * self.norm0[running])
        self.settling_time[running[far]] = t
        if t >= self.t_tail:
            worst = np.where(alive, norm, np.inf)
            self.tail_norm[running] = np.maximum(self.tail_norm[running], worst)

    def stop(self, rows, norm, alive) -> None:
        """The rows ``rows`` stop here: their last norm counts in the tail."""
        self.tail_norm[rows] = np.maximum(self.tail_norm[rows], np.where(alive, norm, np.inf))


def simulate_sampled(
    plant: OptimalControlProblem,
    controller: FeedbackController,
    x0: np.ndarray,
    loop: SampledLoop | None = None,
    settings: SimulationSettings | None = None,
    tail: float = 0.1,
    settle_fraction: float = 0.01,
    record: bool = False,
    rows: np.ndarray | None = None,
    stop_on_divergence: bool = False,
) -> Simulation:
    """Run ``controller`` on ``plant`` as a sampled-data loop from every row of ``x0``.

    The integrator works at ``settings.rtol``/``atol`` throughout (the continuous simulator's
    looser tolerances after ``loose_after`` are not used) and ``settings.max_steps`` counts
    a trajectory's steps over the whole run.
    ``record`` keeps the sampled states ``(t_k, x_k)`` (all initial conditions, NaN once
    stopped). ``rows``: the numbers of ``x0``'s rows in a larger set, whose noise they get
    (a subset run is then that set's run restricted to them); by default ``0 … len(x0) - 1``.
    ``stop_on_divergence``: once a trajectory has diverged or failed, end the others at that
    sample as :attr:`~src.simulation.events.Status.STOPPED` (a verdict that every trajectory
    converges is decided then).
    """
    loop = loop or SampledLoop()
    s = settings or SimulationSettings()
    start = time.perf_counter()
    n, m = plant.n_states, plant.n_controls
    x0 = initial_states(x0, n)
    B = x0.shape[0]
    settling = _Settling.start(plant, x0, s.t_final, tail, settle_fraction)
    digital = _DigitalController(plant, controller, loop, x0, rows)
    state = LoopState.start(np.hstack([x0, np.zeros((B, 1 + m))]), Status.TIME_LIMIT, SaveAt())
    n_samples = np.zeros(B, dtype=np.int64)
    running = np.arange(B)
    digital.hold(state.z, running)
    held, integrator = _HeldInputPlant(plant), None
    samples = [(0.0, x0.copy())] if record else None
    for k in range(int(np.ceil(s.t_final / loop.period - 1e-9))):
        t0, t1 = k * loop.period, min((k + 1) * loop.period, s.t_final)
        with np.errstate(all="ignore"):
            integrator = _hold(integrator, held, s, t0, t1, state.z, running)
            integrate(integrator, state, np.arange(B))
        n_samples[running] += 1
        x = state.z[running, :n]
        alive, norm = _alive(plant, s, state, running, x)
        settling.observe(t1, running, norm, alive)
        digital.sample(k + 1, state.z, running)  # the input of the next interval
        steady = np.zeros(running.size, dtype=bool)
        if loop.noise == 0:  # noise keeps the loop moving: never a steady state
            with np.errstate(all="ignore"):
                f = plant.dynamics(x, state.z[running, n + 1 :])
            steady = alive & (np.linalg.norm(f, axis=1) < s.f_tol)
            state.status[running[steady]] = Status.CONVERGED
        stopped = ~alive | steady
        if stop_on_divergence and not alive.all():
            state.status[running[~stopped]] = Status.STOPPED
            stopped[:] = True
        state.t[running[stopped]] = t1
        settling.stop(running[stopped], norm[stopped], alive[stopped])
        if samples is not None:
            snapshot = np.full((B, n), np.nan)
            snapshot[running] = state.z[running, :n]
            samples.append((t1, snapshot))
        running = running[~stopped]
        if running.size == 0:
            break
    state.t[running] = s.t_final
    return Simulation(
        x0=x0,
        x_final=state.z[:, :n],
        t_final=state.t,
        cost=state.z[:, n],
        final_norm=final_norms(plant, state.z[:, :n]),
        status=state.status.astype(str),
        stats=SimulationStats(state.n_steps, time.perf_counter() - start, n_samples),
        tail_norm=settling.tail_norm,
        settling_time=settling.settling_time,
        samples=samples,
    )


def _alive(plant, s: SimulationSettings, state: LoopState, running, x):
    """``(alive, norm)`` of the rows ``running`` at a sampling instant, their states ``x``:
    a row the integrator failed on or that is no longer finite is ``failed``, one outside the
    ball ``divergence_norm`` ``diverged``."""
    with np.errstate(all="ignore"):
        norm = plant.norm(x)
    failed = state.status[running] == Status.FAILED
    broken = failed | ~np.isfinite(state.z[running]).all(axis=1)
    diverged = ~broken & ~(norm <= s.divergence_norm)
    state.status[running[broken]] = Status.FAILED
    state.status[running[diverged]] = Status.DIVERGED
    return ~(broken | diverged), norm


def _hold(integrator, held: _HeldInputPlant, s: SimulationSettings, t0, t1, z, running):
    """The integrator over the next sampling interval ``[t0, t1]`` for the rows ``running``
    of ``z`` with their new held inputs: the same :class:`BatchedRadau` restarted at each
    sample, so that step sizes and factorisations carry over (an interval that takes the last
    interval's step costs no new factorisation)."""
    if integrator is None:
        return BatchedRadau(
            held.rhs, held.jacobian, t0, z[running], t1,
            rtol=s.rtol, atol=s.atol, max_steps=s.max_steps, even_steps=True,
        )  # fmt: skip
    integrator.remove(~np.isin(integrator.state.index, running))
    integrator.restart(t1, z[integrator.state.index])
    return integrator
