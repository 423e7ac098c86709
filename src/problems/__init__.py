"""Optimal control problems behind one interface, and their registry.

Adding a problem: write ``src/problems/<name>.py`` with a subclass of
:class:`~src.problems.base.OptimalControlProblem`, add one line to ``PROBLEMS`` below and a
``conf/problem/<name>.yaml`` whose keys are the constructor's arguments.
"""

from __future__ import annotations

import importlib
from typing import Any

from src.problems.base import OptimalControlProblem

#: name -> "module:Class"; modules are imported on first use.
PROBLEMS: dict[str, str] = {
    "burgers": "src.problems.burgers:Burgers",
    "van_der_pol": "src.problems.van_der_pol:VanDerPol",
}


def make_problem(name: str, **params: Any) -> OptimalControlProblem:
    """Build the problem registered as ``name`` with constructor ``params``."""
    if name not in PROBLEMS:
        raise ValueError(f"unknown problem {name!r}; available: {', '.join(sorted(PROBLEMS))}")
    module, cls = PROBLEMS[name].split(":")
    problem_cls = getattr(importlib.import_module(module), cls)
    try:
        return problem_cls(**params)
    except TypeError as exc:
        raise ValueError(f"bad parameters for problem {name!r}: {exc}") from exc


__all__ = ["PROBLEMS", "OptimalControlProblem", "make_problem"]
