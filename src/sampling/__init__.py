"""Adaptive sampling: training data chosen where the closed loop needs them (issue 35).

A sampler (:mod:`src.sampling.registry`) decides, round after round, where the next BVPs
are solved; :func:`~src.sampling.rounds.adaptive_training` runs the rounds, cached and
resumable.
"""

from src.sampling.base import NewTrajectories, RoundState, Sampler, TooFewSolved
from src.sampling.registry import SAMPLERS, sampler_from_config
from src.sampling.rounds import AdaptiveResult, AdaptiveStore, adaptive_training

__all__ = [
    "SAMPLERS",
    "AdaptiveResult",
    "AdaptiveStore",
    "NewTrajectories",
    "RoundState",
    "Sampler",
    "TooFewSolved",
    "adaptive_training",
    "sampler_from_config",
]
