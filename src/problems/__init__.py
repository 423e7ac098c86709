"""Optimal control problems behind one interface, and their registry.

Adding a problem: write ``src/problems/<name>.py`` with a subclass of
:class:`~src.problems.base.OptimalControlProblem`, add one line to ``PROBLEMS`` below and a
``conf/problem/<name>.yaml`` whose keys are the constructor's arguments.
"""

from __future__ import annotations

import importlib
from collections.abc import Mapping
from typing import Any

from src.problems.base import OptimalControlProblem
from src.settings import SettingsError, check_parameters, setting_error

#: name -> "module:Class"; modules are imported on first use.
PROBLEMS: dict[str, str] = {
    "burgers": "src.problems.burgers:Burgers",
    "satellite": "src.problems.satellite:Satellite",
    "van_der_pol": "src.problems.van_der_pol:VanDerPol",
}


def _problem_class(name: str) -> type[OptimalControlProblem]:
    module, cls = PROBLEMS[name].split(":")
    return getattr(importlib.import_module(module), cls)


def problem_identity(config: Mapping[str, Any]) -> dict[str, Any]:
    """A problem's parameters (its ``config()`` or its settings) as every key names them:
    without the parameters at their :attr:`~src.problems.base.OptimalControlProblem.
    implicit_parameters` value, so that a parameter added later keeps the keys of what was
    computed before it existed."""
    name = config.get("name")
    implicit = _problem_class(name).implicit_parameters if name in PROBLEMS else {}
    return {k: v for k, v in config.items() if not (k in implicit and v == implicit[k])}


def problem_from_config(config: Mapping[str, Any]) -> OptimalControlProblem:
    """:func:`make_problem` of a problem's settings as the ``problem`` group (and every
    record and key) holds them: ``{"name": …, **params}``."""
    params = dict(config)
    return make_problem(params.pop("name"), **params)


def make_problem(name: str, **params: Any) -> OptimalControlProblem:
    """Build the problem registered as ``name`` with constructor ``params``, checked by name
    and type first; a bad parameter is a :class:`~src.settings.SettingsError` naming it
    (``problem.<parameter>``)."""
    if name not in PROBLEMS:
        raise setting_error(
            "problem.name", f"unknown problem {name!r}; available: {', '.join(sorted(PROBLEMS))}"
        )
    problem_cls = _problem_class(name)
    params = check_parameters(problem_cls, params, "problem")
    try:
        return problem_cls(**params)
    except SettingsError:
        raise
    except ValueError as exc:
        raise SettingsError(f"problem.{exc}") from exc


__all__ = [
    "PROBLEMS",
    "OptimalControlProblem",
    "make_problem",
    "problem_from_config",
    "problem_identity",
]
