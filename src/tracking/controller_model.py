"""A trained controller as an MLflow model (a ``pyfunc`` of :mod:`.pyfunc_controller`).

The controller's map ``x ↦ û(x)`` is exported in float64 by ``torch.export`` (a batch of
any size), so the logged model reproduces :meth:`~src.models.Controller.control` without
qrlab's code; its signature is a float64 tensor ``(-1, n) → (-1, m)`` and a few states of the
test set are its input example.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
import torch
from torch import nn

from src.models import Controller

#: The model's code (MLflow's models from code).
CODE = Path(__file__).with_name("pyfunc_controller.py")


class _ControlMap(nn.Module):
    """``x ↦ û(x)`` of ``controller`` (the evaluation path: no autograd)."""

    def __init__(self, controller: Controller) -> None:
        super().__init__()
        self.controller = controller

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.controller.predict(x).u


def export_controller(controller: Controller, example: np.ndarray) -> torch.export.ExportedProgram:
    """The exported program of ``x ↦ û(x)``, from ``example`` states ``(N, n)``, with the
    batch dimension free."""
    x = torch.as_tensor(np.asarray(example, dtype=np.float64))
    batch = torch.export.Dim("batch", min=1)
    with torch.no_grad():
        return torch.export.export(
            _ControlMap(controller).eval(), (x,), dynamic_shapes=({0: batch},)
        )


def save_controller_model(controller: Controller, path: str | Path, example: np.ndarray) -> Path:
    """Write ``controller`` as an MLflow pyfunc model into the new folder ``path``."""
    import mlflow
    from mlflow.models import infer_signature

    example = np.asarray(example, dtype=np.float64)
    program = export_controller(controller, example)
    with tempfile.TemporaryDirectory() as work:
        exported = Path(work, "controller.pt2")
        torch.export.save(program, str(exported))
        mlflow.pyfunc.save_model(
            path=str(path),
            python_model=str(CODE),
            artifacts={"controller": str(exported)},
            signature=infer_signature(example, controller.control(example)),
            input_example=example,
            pip_requirements=[
                f"torch=={torch.__version__.split('+')[0]}",
                f"numpy=={np.__version__}",
                f"mlflow=={mlflow.__version__}",
            ],
        )
    return Path(path)
