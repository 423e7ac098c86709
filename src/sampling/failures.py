"""``failures``: new data where the current closed loop fails (the adaptive arm's own strategy).

Each round simulates the current model's closed loop from ``probes`` fresh initial conditions
at ``‖x0 - x_f‖ = radius`` (the Monte Carlo test's radius, protocol §4.3, but another random
stream: ``(seed, "probe", round)``; the Monte Carlo set itself is never consulted, it stays the
verdict's) and ranks them by how far from ``x_f`` they end, a trajectory that left the ball or
failed to integrate counting as the farthest. ``escapes`` of the round's BVPs start on the
escape paths of the worst of those that stalled inside the ball of ``radius`` (ended there
without converging to ``x_f``): at the state where the trajectory, after its closest approach
to ``x_f``, has climbed back to the geometric mean of its closest and its final distance. A
plain network's loop typically passes near ``x_f`` and drifts off to a spurious equilibrium
or limit cycle: the escape is where its control is wrong, and a BVP from the spurious
equilibrium itself tends not to converge. The rest start from the worst initial conditions.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from src.data.generate import split_id
from src.sampling.base import NewTrajectories, RoundState, Sampler, solve_candidates
from src.settings import require
from src.simulation.closed_loop import ClosedLoop
from src.simulation.simulate import SimulationSettings, simulate
from src.simulation.solution import Simulation

#: How the probes are simulated: the protocol's stopping rules and tolerances (§4.3).
PROBE_SIMULATION = SimulationSettings()
#: The final norm below which a probe counts as stabilised (the Monte Carlo test's, §4.3).
CONVERGED = 1e-3


@dataclass(frozen=True)
class Failures(Sampler):
    """BVPs from the worst of ``probes`` closed-loop simulations: ``escapes`` from their
    escape paths, the rest of ``per_round`` from where they began."""

    name: ClassVar[str] = "failures"

    probes: int = 64
    radius: float = 1.2
    escapes: int = 2

    def __post_init__(self) -> None:
        super().__post_init__()
        require(self.probes >= self.per_round, self, "probes", "must be at least per_round")
        require(self.radius > 0, self, "radius", "must be positive")
        require(0 <= self.escapes <= self.per_round, self, "escapes", "must lie in [0, per_round]")

    def new_trajectories(self, state: RoundState) -> NewTrajectories:
        rng = np.random.default_rng([state.seed, split_id("probe"), state.round])
        x0 = state.problem.sample_at_norm(rng, self.probes, self.radius)
        start, cpu = time.perf_counter(), time.process_time()
        loop = ClosedLoop.feedback(state.problem, state.controller)
        simulation = simulate(loop, x0, PROBE_SIMULATION, record=self.escapes > 0)
        seconds, cpu = time.perf_counter() - start, time.process_time() - cpu
        final = np.where(np.isfinite(simulation.final_norm), simulation.final_norm, np.inf)
        order = np.argsort(-final, kind="stable")
        stalled = order[(final[order] >= CONVERGED) & (final[order] <= self.radius)]
        if self.escapes and len(stalled):
            points = np.stack([escape_point(state, simulation, i) for i in stalled])
        else:
            points = np.zeros((0, state.problem.n_states))
        ends = solve_candidates(state, points, min(self.escapes, len(stalled)), strict=False)
        starts = solve_candidates(
            state, x0[order], self.per_round - len(ends.solved), state.size + len(ends.solved)
        )
        tried = len(starts.solved) + starts.probe["bvp_failures"]
        return NewTrajectories(
            ends.solved + starts.solved,
            {
                "bvp_failures": ends.probe["bvp_failures"] + starts.probe["bvp_failures"],
                "bvp_seconds": ends.probe["bvp_seconds"] + starts.probe["bvp_seconds"],
                "probes": self.probes,
                "probes_failed": int(np.sum(~(final < CONVERGED))),
                "worst_final_norm": float(final.max()),
                "escape_norms": [float(state.problem.norm(e.x0[None])[0]) for e in ends.solved],
                "chosen_final_norms": [float(final[i]) for i in order[:tried]],
                "probe_seconds": seconds,
                "probe_cpu_seconds": cpu,
            },
        )


def escape_point(state: RoundState, simulation: Simulation, index: int) -> np.ndarray:
    """The state of probe ``index``'s recorded trajectory where, after its closest approach
    to ``x_f``, its distance has climbed back to the geometric mean of the closest and the
    final distance."""
    x = simulation.trajectories[index].x
    norms = state.problem.norm(x)
    closest = int(np.argmin(norms))
    target = np.sqrt(norms[closest] * norms[-1])
    after = np.nonzero(norms[closest:] >= target)[0]
    return x[closest + int(after[0])] if len(after) else x[-1]
