"""A trained controller as an MLflow model (a ``pyfunc`` of :mod:`.pyfunc_controller`).

The model's artifact is the controller's model file (safetensors: loading it runs no pickle,
:mod:`src.models.io`), and its code is qrlab's ``src`` package (MLflow's ``code_paths``), which
rebuilds the controller from the file, so that the logged model computes exactly
:meth:`~src.models.Controller.control` with nothing but the model folder and the packages of
its requirements. (A ``torch.export`` program would need no qrlab code, but torch loads one
with pickle.) Its signature is a float64 array ``(-1, n) → (-1, m)``; a few states of the test
set are its input example.
"""

from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

import numpy as np
import torch

from src.models import Controller
from src.models.io import save_controller

#: The model's code (MLflow's models from code).
CODE = Path(__file__).with_name("pyfunc_controller.py")
#: qrlab's package, shipped in the model.
PACKAGE = Path(__file__).resolve().parents[1]


def save_controller_model(controller: Controller, path: str | Path, example: np.ndarray) -> Path:
    """Write ``controller`` as an MLflow pyfunc model into the new folder ``path``."""
    import mlflow
    import safetensors
    import scipy
    from mlflow.models import infer_signature

    example = np.asarray(example, dtype=np.float64)
    with tempfile.TemporaryDirectory() as work:
        weights = save_controller(controller, Path(work, "controller.safetensors"))
        package = Path(work, "src")
        shutil.copytree(PACKAGE, package, ignore=shutil.ignore_patterns("__pycache__"))
        mlflow.pyfunc.save_model(
            path=str(path),
            python_model=str(CODE),
            artifacts={"controller": str(weights)},
            code_paths=[str(package)],
            signature=infer_signature(example, controller.control(example)),
            input_example=example,
            pip_requirements=[
                f"torch=={torch.__version__.split('+')[0]}",
                f"numpy=={np.__version__}",
                f"scipy=={scipy.__version__}",
                f"safetensors=={safetensors.__version__}",
                f"mlflow=={mlflow.__version__}",
            ],
        )
    return Path(path)
