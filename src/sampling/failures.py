"""``failures``: new data where the current closed loop fails (the adaptive arm's own strategy).

Each round simulates the current model's closed loop from ``probes`` fresh initial conditions
at ``‖x0 - x_f‖ = radius`` (the Monte Carlo test's radius, protocol §4.3, but another random
stream: ``(seed, "probe", round)``; the Monte Carlo set itself is never consulted, it stays the
verdict's) and ranks them by how far from ``x_f`` they end, a trajectory that left the ball or
failed to integrate counting as the farthest. ``endpoints`` of the round's BVPs start where
the worst of them ended (their final states, where the loop stalls or circles: a spurious
equilibrium or limit cycle of a plain network lies near ``x_f``, not near its initial
conditions), among those that ended inside the ball of ``radius`` without converging; the
rest start from the worst initial conditions. The probes are simulated as the protocol's tests
simulate (:data:`PROBE_SIMULATION`, the defaults of ``conf/eval/paper.yaml``) whatever a trial's
``eval.simulation``: the set's key does not name the evaluation.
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

#: How the probes are simulated: the protocol's stopping rules and tolerances (§4.3).
PROBE_SIMULATION = SimulationSettings()
#: The final norm below which a probe counts as stabilised (the Monte Carlo test's, §4.3).
CONVERGED = 1e-3


@dataclass(frozen=True)
class Failures(Sampler):
    """BVPs from the worst of ``probes`` closed-loop simulations: ``endpoints`` from where
    they ended, the rest of ``per_round`` from where they began."""

    name: ClassVar[str] = "failures"

    probes: int = 64
    radius: float = 1.2
    endpoints: int = 2

    def __post_init__(self) -> None:
        super().__post_init__()
        require(self.probes >= self.per_round, self, "probes", "must be at least per_round")
        require(self.radius > 0, self, "radius", "must be positive")
        require(
            0 <= self.endpoints <= self.per_round, self, "endpoints", "must lie in [0, per_round]"
        )

    def new_trajectories(self, state: RoundState) -> NewTrajectories:
        rng = np.random.default_rng([state.seed, split_id("probe"), state.round])
        x0 = state.problem.sample_at_norm(rng, self.probes, self.radius)
        start, cpu = time.perf_counter(), time.process_time()
        loop = ClosedLoop.feedback(state.problem, state.controller)
        simulation = simulate(loop, x0, PROBE_SIMULATION)
        seconds, cpu = time.perf_counter() - start, time.process_time() - cpu
        final = np.where(np.isfinite(simulation.final_norm), simulation.final_norm, np.inf)
        order = np.argsort(-final, kind="stable")
        stalled = order[(final[order] >= CONVERGED) & (final[order] <= self.radius)]
        ends = solve_candidates(
            state, simulation.x_final[stalled], min(self.endpoints, len(stalled)), strict=False
        )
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
                "endpoint_final_norms": [float(final[i]) for i in stalled[: len(ends.solved)]],
                "chosen_final_norms": [float(final[i]) for i in order[:tried]],
                "probe_seconds": seconds,
                "probe_cpu_seconds": cpu,
            },
        )
