"""A trial's evaluation: its sets, its simulation and the closed-loop tests it runs
(:class:`EvaluationSpec`), run on one controller as one timed report (:func:`evaluate`)."""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from src.evaluation.base import Bench, ClosedLoopTest, EvaluationSets, Outcome
from src.evaluation.registry import TESTS, closed_loop_test, in_order, protocol_tests
from src.models.base import Controller
from src.problems.base import OptimalControlProblem
from src.progress import bar as progress_bar
from src.settings import check_fields, require, setting_error, settings_from_dict
from src.simulation.simulate import SimulationSettings

if TYPE_CHECKING:
    from matplotlib.figure import Figure


@dataclass(frozen=True)
class EvaluationSpec:
    """The evaluation sets (protocol §2, §4): a test set of ``test_ntraj`` trajectories and
    the Monte Carlo set of ``mc_count`` initial conditions at ``‖x0 - x_f‖ = mc_radius``;
    the closed-loop ``simulation``; ``tests``: the tests run beyond the protocol's, by name
    (none in the paper's protocol)."""

    config_path: ClassVar[str] = "eval"

    test_ntraj: int = 400
    test_seed: int = 0
    mc_count: int = 100
    mc_radius: float = 1.2
    mc_seed: int = 0
    simulation: SimulationSettings = field(default_factory=SimulationSettings)
    tests: Mapping[str, ClosedLoopTest] = field(default_factory=dict)

    def __post_init__(self) -> None:
        check_fields(self)
        require(self.test_ntraj >= 1, self, "test_ntraj", "must be at least 1")
        require(self.mc_count >= 1, self, "mc_count", "must be at least 1")
        require(self.mc_radius > 0, self, "mc_radius", "must be positive")
        require(self.test_seed >= 0, self, "test_seed", "must be non-negative")
        require(self.mc_seed >= 0, self, "mc_seed", "must be non-negative")
        if not isinstance(self.simulation, SimulationSettings):
            raise TypeError("EvaluationSpec.simulation must be SimulationSettings")
        if not isinstance(self.tests, Mapping):
            raise setting_error("eval.tests", "must map test names to their settings")
        for name, test in self.tests.items():
            kind = closed_loop_test(name)
            if kind.protocol:
                raise setting_error(f"eval.{name}", "a protocol test runs on every trial")
            if type(test) is not kind:
                raise setting_error(f"eval.{name}", f"must be {kind.__name__}, got {test!r}")
        ordered = {test.name: test for test in in_order(list(self.tests.values()))}
        object.__setattr__(self, "tests", ordered)

    @classmethod
    def from_config(cls, params: Mapping[str, Any]) -> EvaluationSpec:
        """The evaluation of the ``eval`` group's plain settings: each test by its name
        (``eval.robustness: {…}``; ``null``: not run), every setting checked."""
        if not isinstance(params, Mapping):
            raise setting_error("eval", f"must be a group of settings, got {params!r}")
        params = dict(params)
        simulation = settings_from_dict(SimulationSettings, params.pop("simulation", {}))
        tests = {}
        for name in [name for name in params if name in TESTS]:
            test = params.pop(name)
            if test is not None:
                tests[name] = settings_from_dict(TESTS[name], test)
        return settings_from_dict(cls, {**params, "simulation": simulation, "tests": tests})

    def closed_loop_tests(self) -> list[ClosedLoopTest]:
        """The protocol's tests, then :attr:`tests`, in the registry's order."""
        return in_order([*protocol_tests(), *self.tests.values()])

    def identity(self) -> dict[str, Any]:
        """The settings, as :meth:`from_config` reads them: a test absent from
        :attr:`tests` is absent here too (the protocol's tests are the key's version)."""
        settings = {
            f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.name != "tests"
        }
        return {
            **{k: dataclasses.asdict(v) if k == "simulation" else v for k, v in settings.items()},
            **{name: dataclasses.asdict(test) for name, test in self.tests.items()},
        }


@dataclass
class EvaluationReport:
    """What the tests measured on one controller (the ``bench``), by test name, with each
    test's seconds."""

    bench: Bench
    outcomes: dict[str, Outcome]
    seconds: dict[str, float] = field(default_factory=dict)

    def __getitem__(self, name: str) -> Any:
        return self.outcomes[name]

    def metrics(self) -> dict[str, float]:
        """Every test's metrics, then ``seconds_<test>`` and ``seconds_total``."""
        out: dict[str, float] = {}
        for outcome in self.outcomes.values():
            out.update(outcome.metrics())
        return {**out, **{f"seconds_{name}": value for name, value in self.seconds.items()}}

    def record(self) -> dict[str, Any]:
        """Every test's sections of the trial's record."""
        out: dict[str, Any] = {}
        for outcome in self.outcomes.values():
            out.update(outcome.record())
        return out

    def pictures(self, title: str = "") -> dict[str, Figure]:
        """Every test's pictures, by file name."""
        out: dict[str, Figure] = {}
        for outcome in self.outcomes.values():
            out.update(outcome.pictures(self.bench, title))
        return out


def evaluate(
    problem: OptimalControlProblem,
    controller: Controller,
    sets: EvaluationSets,
    simulation: SimulationSettings | None = None,
    tests: Iterable[ClosedLoopTest] | None = None,
    record: bool = False,
    progress: bool = False,
) -> EvaluationReport:
    """Run ``tests`` (default: the protocol's) on ``controller``, each after those it reads;
    ``record`` keeps the simulated trajectories (for plots); ``progress``: a bar over the
    tests."""
    bench = Bench(problem, controller, sets, simulation or SimulationSettings(), record)
    outcomes: dict[str, Outcome] = {}
    seconds: dict[str, float] = {}
    tests = list(protocol_tests() if tests is None else tests)
    steps = progress_bar(total=len(tests), desc="closed-loop tests", disable=not progress)
    for test in tests:
        missing = [name for name in test.after if name not in outcomes]
        if missing:
            raise ValueError(f"{test.name} reads {', '.join(missing)}, which has not run")
        steps.set_postfix_str(test.name, refresh=False)
        start = time.perf_counter()
        outcomes[test.name] = test.run(bench, outcomes)
        seconds[test.name] = time.perf_counter() - start
        steps.update(1)
    steps.close()
    seconds["total"] = float(np.sum(list(seconds.values())))
    return EvaluationReport(bench, outcomes, seconds)
