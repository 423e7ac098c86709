"""What a sampler is: a schedule of rounds, and how one round picks its new trajectories.

Adaptive sampling grows a training set in rounds of train → probe → solve → retrain: the set
starts from the first ``initial`` trajectories of the fixed protocol's training set (the
trial's seed), and each round adds ``per_round`` open-loop optimal trajectories whose initial
conditions the sampler chooses, consulting the model trained on the set so far. A sampler
is one file (a :class:`Sampler` subclass: its settings as fields, its
:meth:`Sampler.new_trajectories`), one ``conf/sampling/<name>.yaml`` and one line of
:data:`src.sampling.registry.SAMPLERS`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from src.control.lqr import LQR
from src.data.generate import SolvedTrajectory, solve_from
from src.data.solver import SolverSettings
from src.models import Controller
from src.problems.base import OptimalControlProblem
from src.settings import SettingsError, check_fields, require


@dataclass(frozen=True)
class RoundState:
    """What a round's sampler may read: the round (``1`` is the first that adds data), the
    model trained on the ``size`` trajectories so far and their initial conditions, the
    trial's seed, how BVPs are solved, the dataset cache and the BVP workers."""

    round: int
    size: int
    problem: OptimalControlProblem
    lqr: LQR
    controller: Controller
    x0: np.ndarray
    seed: int
    solver: SolverSettings
    cache_dir: Path
    n_jobs: int


@dataclass
class NewTrajectories:
    """A round's new trajectories (indices ``size …``, in the sampler's order of preference)
    and what the sampler saw while choosing them (plain numbers, for the round's log)."""

    solved: list[SolvedTrajectory]
    probe: dict[str, Any]


@dataclass(frozen=True)
class Sampler:
    """The rounds' schedule: ``initial`` trajectories of the fixed training set, then
    ``per_round`` more per round until the trial's ``ntraj``."""

    name: ClassVar[str]
    config_path: ClassVar[str] = "sampling"

    initial: int = 8
    per_round: int = 4

    def __post_init__(self) -> None:
        check_fields(self)
        require(self.initial >= 1, self, "initial", "must be at least 1")
        require(self.per_round >= 1, self, "per_round", "must be at least 1")

    def sizes(self, ntraj: int) -> list[int]:
        """The set's size after each round, round 0 (the fixed set's first ``initial``)
        first, ``ntraj`` last; a budget off the schedule is refused, naming ``ntraj``."""
        if ntraj < self.initial or (ntraj - self.initial) % self.per_round:
            raise SettingsError(
                f"ntraj: an adaptive set grows from sampling.initial={self.initial} by "
                f"sampling.per_round={self.per_round} trajectories a round, so ntraj must be "
                f"{self.initial} + k·{self.per_round}, got {ntraj}"
            )
        return list(range(self.initial, ntraj + 1, self.per_round))

    def identity(self) -> dict[str, Any]:
        """The settings and the sampler's name: what a key holds of it."""
        return {"name": self.name, **dataclasses.asdict(self)}

    def new_trajectories(self, state: RoundState) -> NewTrajectories:
        """The ``per_round`` trajectories round ``state.round`` adds."""
        raise NotImplementedError


class TooFewSolved(RuntimeError):
    """Fewer of a sampler's candidates solved than the round needs."""


def solve_candidates(
    state: RoundState,
    candidates: np.ndarray,
    count: int,
    first: int | None = None,
    strict: bool = True,
) -> NewTrajectories:
    """The first ``count`` of ``candidates`` (initial conditions, best first) whose BVP
    solves, as trajectories ``first …`` (default ``state.size``) in the candidates' order:
    they are solved ``count`` at a time, a failed one giving its place to the next
    candidate, so the result does not depend on the number of workers. ``rejected`` counts
    the failures before each; ``bvp_seconds`` is the solves' time, the failed ones'
    included. Too few solved raises :class:`TooFewSolved`, or with ``strict=False`` gives
    fewer."""
    first = state.size if first is None else first
    solved: list[SolvedTrajectory] = []
    failures: list[str] = []
    start, seconds = 0, 0.0
    while len(solved) < count and start < len(candidates):
        batch = candidates[start : start + count - len(solved)]
        results = solve_from(state.problem, state.lqr, state.solver, batch, state.n_jobs)
        for x0, (trajectory, took, failure) in zip(batch, results, strict=True):
            seconds += took
            if trajectory is None:
                failures.append(failure)
                continue
            index = first + len(solved)
            solved.append(SolvedTrajectory(index, x0, trajectory, len(failures), took, []))
        start += len(batch)
    if strict and len(solved) < count:
        raise TooFewSolved(
            f"round {state.round}: {len(solved)} of {len(candidates)} candidates solved, "
            f"{count} needed; last failure: {failures[-1] if failures else '-'}"
        )
    return NewTrajectories(solved, {"bvp_failures": len(failures), "bvp_seconds": seconds})
