"""``uniform``: each round's trajectories drawn as the fixed protocol draws them, the control.

Round ``r`` adds trajectories ``size … size + per_round - 1`` of the trial's fixed training
set (the dataset cache's), so the final set is the fixed protocol's set of the same size, bit
for bit; what differs from a fixed-protocol trial is only the training, warm started round
after round.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from src.data.cache import DatasetCache
from src.data.dataset import DatasetSpec
from src.sampling.base import NewTrajectories, RoundState, Sampler


@dataclass(frozen=True)
class Uniform(Sampler):
    """The fixed training set's next ``per_round`` trajectories."""

    name: ClassVar[str] = "uniform"

    def new_trajectories(self, state: RoundState) -> NewTrajectories:
        spec = DatasetSpec(state.problem, "train", state.seed, state.solver)
        cache = DatasetCache(state.cache_dir, spec)
        end = state.size + self.per_round
        cache.get(end, n_jobs=state.n_jobs, progress=False)  # solves what is missing
        solved = [cache.trajectories.load(i) for i in range(state.size, end)]
        if any(s is None for s in solved):  # a read-only cache assembled it in memory
            raise RuntimeError(f"{cache.directory}: trajectories {state.size}…{end - 1} missing")
        seconds = float(sum(s.seconds for s in solved))
        return NewTrajectories(solved, {"bvp_failures": 0, "bvp_seconds": seconds})
