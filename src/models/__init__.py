"""Controllers behind one interface (:class:`~src.models.base.Controller`), and their registry.

Adding an architecture: a subclass of one family (``value``, ``costate``, ``control``) or of
:class:`~src.models.base.Controller` in a module here, one line in ``ARCHITECTURES`` and a
``conf/arch/<name>.yaml`` whose keys (besides ``name``) are its constructor's arguments.
"""

from __future__ import annotations

from typing import Any

import torch

from src.control.lqr import LQR
from src.models.base import Controller, Prediction
from src.models.control import ControlNN, UJacQRnet, UQRnet
from src.models.costate import CostateNN, LambdaJacQRnet, LambdaQRnet
from src.models.lqr_feedback import LQRController
from src.models.scaling import Scaling
from src.models.value import QRnet, SQRnet, ValueNN
from src.problems.base import OptimalControlProblem
from src.settings import SettingsError, check_parameters, setting_error

#: Constructor arguments the platform supplies itself (not settings of an architecture).
_SUPPLIED = ("problem", "lqr", "scaling", "n_out", "generator")

#: name -> class (protocol §3 plus the two jac variants).
ARCHITECTURES: dict[str, type[Controller]] = {
    cls.name: cls
    for cls in (
        LQRController,
        ValueNN,
        QRnet,
        SQRnet,
        CostateNN,
        LambdaQRnet,
        LambdaJacQRnet,
        ControlNN,
        UQRnet,
        UJacQRnet,
    )
}


def controller_class(arch: str) -> type[Controller]:
    """The class registered as ``arch``."""
    if arch not in ARCHITECTURES:
        raise setting_error(
            "arch.name",
            f"unknown architecture {arch!r}; available: {', '.join(sorted(ARCHITECTURES))}",
        )
    return ARCHITECTURES[arch]


def make_controller(
    arch: str,
    problem: OptimalControlProblem,
    lqr: LQR,
    scaling: Scaling | None = None,
    seed: int = 0,
    **params: Any,
) -> Controller:
    """Build architecture ``arch`` for ``problem`` with weights drawn from ``seed``.

    ``scaling`` defaults to none (fit one with :meth:`Scaling.from_data` before training);
    ``params`` are the architecture's hyperparameters (``conf/arch/<arch>.yaml``), checked by
    name and type first: a bad one is a :class:`~src.settings.SettingsError` naming it
    (``arch.<parameter>``).
    """
    cls = controller_class(arch)
    params = check_parameters(cls, params, "arch", exclude=_SUPPLIED)
    scaling = scaling or Scaling.identity(problem.n_states, problem.n_controls)
    if cls.family != "lqr":
        params["generator"] = torch.Generator().manual_seed(int(seed))
    try:
        return cls(problem, lqr, scaling, **params)
    except SettingsError:
        raise
    except ValueError as exc:
        raise SettingsError(f"arch: {exc}") from exc


__all__ = ["ARCHITECTURES", "Controller", "Prediction", "Scaling", "make_controller"]
