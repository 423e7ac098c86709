"""What a trial is (:class:`TrialSpec`) and its keys.

The trial key hashes everything the trial's metrics depend on; the model key leaves the
evaluation out, so a trial whose evaluation failed (or was changed) retrains nothing. Keys hold
settings, not code: a code change that changes results bumps :data:`TRIAL_VERSION`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from src.data.indirect import IndirectSettings
from src.data.solver import SolverSettings, solver_settings_from_dict
from src.evaluation.suite import EvaluationSpec
from src.keys import digest
from src.problems import problem_identity
from src.sampling import Sampler, sampler_from_config
from src.settings import SettingsError, settings_from_dict
from src.training import TrainSettings

#: Bump when what a trial computes changes (a code change that changes its metrics included):
#: old runs and models then miss. ``tests/test_golden.py`` fails when a small fixed trial's
#: metrics change while this does not.
TRIAL_VERSION = 2


@dataclass(frozen=True)
class TrialSpec:
    """What one trial trains and tests. ``problem`` and ``arch`` are ``{"name": …, **params}``
    (the Hydra ``problem`` and ``arch`` groups); ``sampling``: how the training set's
    ``ntraj`` trajectories are chosen, ``None`` for the protocol's fixed draw (§2), else a
    sampler's rounds (:mod:`src.sampling`)."""

    problem: dict[str, Any]
    arch: dict[str, Any]
    ntraj: int
    seed: int
    train: TrainSettings = field(default_factory=TrainSettings)
    solver: SolverSettings = field(default_factory=IndirectSettings)
    evaluation: EvaluationSpec = field(default_factory=EvaluationSpec)
    sampling: Sampler | None = None

    def __post_init__(self) -> None:
        for group in ("problem", "arch"):
            if not isinstance(getattr(self, group), dict) or "name" not in getattr(self, group):
                raise SettingsError(f"{group}: the settings need a name")
        for name in ("ntraj", "seed"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | np.integer):
                raise SettingsError(f"{name}: must be an integer, got {value!r}")
            object.__setattr__(self, name, int(value))
        if self.ntraj < 1:
            raise SettingsError(f"ntraj: must be a positive integer, got {self.ntraj}")
        if not 0 <= self.seed < 2**64:  # what torch's generator takes
            raise SettingsError(f"seed: must lie in [0, 2**64), got {self.seed}")
        if self.sampling is not None:
            if not isinstance(self.sampling, Sampler):
                raise SettingsError(f"sampling: must be a sampler, got {self.sampling!r}")
            self.sampling.sizes(self.ntraj)  # a budget off the sampler's schedule is refused

    @property
    def name(self) -> str:
        """``<arch>-<problem>-n<ntraj>-s<seed>``, with ``-<sampler>`` for adaptive data:
        the run name."""
        name = f"{self.arch['name']}-{self.problem['name']}-n{self.ntraj}-s{self.seed}"
        return name if self.sampling is None else f"{name}-{self.sampling.name}"

    def model_identity(self) -> dict[str, Any]:
        """Everything the trained model depends on. The training device is part of it (a
        CUDA model is not the same bits as a CPU one) except where it is the CPU, and the
        sampler where there is one, so that the keys made before these settings existed
        hold."""
        train = dataclasses.asdict(self.train)
        if train["device"] == "cpu":
            del train["device"]
        identity = {
            "version": TRIAL_VERSION,
            "problem": problem_identity(self.problem),
            "arch": self.arch,
            "ntraj": int(self.ntraj),
            "seed": int(self.seed),
            "train": train,
            "solver": self.solver.to_dict(),
        }
        if self.sampling is not None:
            identity["sampling"] = self.sampling.identity()
        return identity

    def evaluation_identity(self) -> dict[str, Any]:
        """The evaluation's settings (:meth:`~src.evaluation.suite.EvaluationSpec.identity`:
        a closed-loop test the trial does not run is not named)."""
        return self.evaluation.identity()

    def identity(self) -> dict[str, Any]:
        """Everything the trial's metrics depend on."""
        return {**self.model_identity(), "evaluation": self.evaluation_identity()}

    def model_key(self) -> str:
        return digest(self.model_identity())

    def key(self) -> str:
        return digest(self.identity())

    def params(self) -> dict[str, Any]:
        """The run's params (nested; the tracker flattens them), named as the config's groups
        and their command-line overrides are (``eval.simulation.f_tol``). The identity, and
        so the key, names the evaluation ``evaluation``: renaming it would change every key."""
        return {**self.model_identity(), "eval": self.evaluation_identity()}

    def consulted_models(self) -> dict[str, Any]:
        """What an adaptive set's rounds depend on of the models they train and consult:
        the model identity less the budget, the seed, the sampler and the solver (the set's
        key names those itself)."""
        identity = self.model_identity()
        return {k: identity[k] for k in ("version", "arch", "train")}


def spec_from_params(params: dict[str, Any]) -> TrialSpec:
    """The trial of plain settings named as the config's groups (``problem``, ``arch``,
    ``train``, ``solver``, ``eval``, ``ntraj``, ``seed`` and, for adaptive data,
    ``sampling``: a composed config, or a record's ``params``), every setting checked by type
    and value."""
    return TrialSpec(
        problem=params["problem"],
        arch=params["arch"],
        ntraj=params["ntraj"],
        seed=params["seed"],
        train=settings_from_dict(TrainSettings, params["train"]),
        solver=solver_settings_from_dict(params["solver"]),
        evaluation=EvaluationSpec.from_config(params["eval"]),
        sampling=sampler_from_config(params.get("sampling")),
    )
