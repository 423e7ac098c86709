"""The closed-loop tests by name, in the order they run.

Adding a test: write ``src/evaluation/<name>.py`` with a :class:`~src.evaluation.base.
ClosedLoopTest` subclass (its settings as fields, its ``run``, an
:class:`~src.evaluation.base.Outcome`), add one line to ``TESTS`` below, and a
``conf/eval/<name>/<option>.yaml`` with its settings; a sweep turns it on with
``+eval/<name>=<option>``. A test runs after the tests it reads (its ``after``),
which come before it here.
"""

from __future__ import annotations

from src.evaluation.accuracy import AccuracyTest
from src.evaluation.base import ClosedLoopTest
from src.evaluation.certificate import CertificateTest
from src.evaluation.monte_carlo import MonteCarloTest
from src.evaluation.robustness import RobustnessTest
from src.evaluation.stability import LinearStabilityTest
from src.settings import setting_error

TESTS: dict[str, type[ClosedLoopTest]] = {
    "accuracy": AccuracyTest,
    "linear_stability": LinearStabilityTest,
    "monte_carlo": MonteCarloTest,
    "robustness": RobustnessTest,
    "certificate": CertificateTest,
}


def closed_loop_test(name: str) -> type[ClosedLoopTest]:
    """The test registered as ``name``."""
    if name not in TESTS:
        raise setting_error(
            f"eval.{name}", f"unknown closed-loop test; available: {', '.join(TESTS)}"
        )
    return TESTS[name]


def protocol_tests() -> list[ClosedLoopTest]:
    """The tests every trial runs (protocol §4), in order."""
    return [test() for test in TESTS.values() if test.protocol]


def in_order(tests: list[ClosedLoopTest]) -> list[ClosedLoopTest]:
    """``tests`` in the registry's order."""
    order = list(TESTS)
    return sorted(tests, key=lambda test: order.index(test.name))
