"""What a closed-loop test is: its settings, how it runs, and what it returns.

A test is a frozen settings dataclass, subclass of :class:`ClosedLoopTest`, with a ``name``
and a :meth:`~ClosedLoopTest.run` that measures one controller on the evaluation's sets (a
:class:`Bench`) and returns an :class:`Outcome`: its scalar metrics (named for the results
table and MLflow), what the trial's record keeps of it, and its pictures. The protocol's
tests (§4: accuracy, linear stability, Monte Carlo) run on every trial; every other test runs
where the evaluation names it (``eval.<name>``), and only then enters the trial's key, under
its name.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar

from src.data.dataset import Dataset, MonteCarloSet
from src.models.base import Controller
from src.problems.base import OptimalControlProblem
from src.settings import check_fields
from src.simulation.simulate import SimulationSettings

if TYPE_CHECKING:
    from matplotlib.figure import Figure


@dataclass(frozen=True)
class EvaluationSets:
    """The sets a controller is tested on: the test trajectories (protocol §4.1) and the Monte
    Carlo initial conditions with their optimal costs (§4.3–4.4)."""

    test: Dataset
    monte_carlo: MonteCarloSet


@dataclass(frozen=True)
class Bench:
    """What a test runs on: the ``problem``, the ``controller`` under test, the evaluation's
    ``sets`` and closed-loop ``simulation`` settings; ``record``: keep what a plot of the
    simulations needs."""

    problem: OptimalControlProblem
    controller: Controller
    sets: EvaluationSets
    simulation: SimulationSettings
    record: bool = False


class Outcome(ABC):
    """What a test measured on one controller."""

    @abstractmethod
    def metrics(self) -> dict[str, float]:
        """Scalar metrics by name (NaN where a quantity does not apply)."""

    def record(self) -> dict[str, Any]:
        """Sections of the trial's record (``result.json``) beyond the metrics."""
        return {}

    def pictures(self, bench: Bench, title: str) -> dict[str, Figure]:
        """The trial's pictures of this outcome, by file name."""
        return {}


@dataclass(frozen=True)
class ClosedLoopTest(ABC):
    """A closed-loop test's settings, and the test itself (:meth:`run`).

    ``name`` is the test's name in the registry, the config (``eval.<name>``), the key and the
    report; ``protocol``: run on every trial, with no settings of its own (the key's version
    names it); ``after``: the tests whose outcomes :meth:`run` reads (run before it).
    """

    name: ClassVar[str]
    protocol: ClassVar[bool] = False
    after: ClassVar[tuple[str, ...]] = ()
    config_path: ClassVar[str] = "eval"

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        if "name" in cls.__dict__:
            cls.config_path = f"eval.{cls.name}"  # how a bad setting is named in its error

    def __post_init__(self) -> None:
        """Every setting checked by type (a test checks its values in its own)."""
        check_fields(self)

    @abstractmethod
    def run(self, bench: Bench, earlier: Mapping[str, Outcome]) -> Outcome:
        """Test the bench's controller; ``earlier``: the outcomes of ``after``."""
