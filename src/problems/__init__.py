"""Optimal control problems behind one interface, and their registry.

Adding a problem: write ``src/problems/<name>.py`` with a subclass of
:class:`~src.problems.base.OptimalControlProblem`, add one line to ``PROBLEMS`` below and a
``conf/problem/<name>.yaml`` whose keys are the constructor's arguments.
"""

from __future__ import annotations

import importlib
from typing import Any

from src.problems.base import OptimalControlProblem
from src.settings import SettingsError, check_parameters, setting_error

#: name -> "module:Class"; modules are imported on first use.
PROBLEMS: dict[str, str] = {
    "burgers": "src.problems.burgers:Burgers",
    "van_der_pol": "src.problems.van_der_pol:VanDerPol",
}


def make_problem(name: str, **params: Any) -> OptimalControlProblem:
    """Build the problem registered as ``name`` with constructor ``params``, checked by name
    and type first; a bad parameter is a :class:`~src.settings.SettingsError` naming it
    (``problem.<parameter>``)."""
    if name not in PROBLEMS:
        raise setting_error(
            "problem.name", f"unknown problem {name!r}; available: {', '.join(sorted(PROBLEMS))}"
        )
    module, cls = PROBLEMS[name].split(":")
    problem_cls = getattr(importlib.import_module(module), cls)
    params = check_parameters(problem_cls, params, "problem")
    try:
        return problem_cls(**params)
    except SettingsError:
        raise
    except ValueError as exc:
        raise SettingsError(f"problem.{exc}") from exc


__all__ = ["PROBLEMS", "OptimalControlProblem", "make_problem"]
