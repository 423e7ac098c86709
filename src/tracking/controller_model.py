"""A trained controller as an MLflow model (a ``pyfunc`` of :mod:`.pyfunc_controller`).

The model's artifact is the controller's model file (safetensors: loading it runs no pickle,
:mod:`src.models.io`), and its code is qrlab's ``src`` package (MLflow's ``code_paths``), which
rebuilds the controller from the file, so that the model computes exactly
:meth:`~src.models.Controller.control` with nothing but the model folder and the packages of
its requirements. (A ``torch.export`` program would need no qrlab code, but torch loads one
with pickle.)

Its signature is one unnamed ``double`` column per state, in the problem's order, to one per
control: MLflow then takes a batch as a float64 or float32 array, a list of rows or a
DataFrame (its columns by position). A single state is a batch of one (``x[None]``): MLflow's
schema check refuses a 1-D array before the model sees it. A few states of the test set are
its input example.

In a run, the model is the run's MLflow 3 *logged model* (:func:`log_controller`: the
experiment's Models tab, ``models:/<model id>``, ``runs:/<run id>/controller``), and a version
of the registered model named after the trial (``models:/<problem>-<arch>-n<N>-s<S>/<v>``).
"""

from __future__ import annotations

import contextlib
import shutil
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import torch

from src.models import Controller
from src.models.io import save_controller

if TYPE_CHECKING:
    from mlflow import MlflowClient

    from src.tracking.store import TrackedRun

#: The model's code (MLflow's models from code).
CODE = Path(__file__).with_name("pyfunc_controller.py")
#: qrlab's package, shipped in the model.
PACKAGE = Path(__file__).resolve().parents[1]
#: The name of a run's controller model (``runs:/<run id>/controller``).
MODEL_NAME = "controller"


def save_controller_model(controller: Controller, path: str | Path, example: np.ndarray) -> Path:
    """Write ``controller`` as an MLflow pyfunc model into the new folder ``path``."""
    import mlflow
    import safetensors
    import scipy
    from mlflow.models import ModelSignature
    from mlflow.types import ColSpec, Schema

    example = np.asarray(example, dtype=np.float64)
    n_controls = controller.control(example[:1]).shape[1]
    signature = ModelSignature(
        inputs=Schema([ColSpec("double") for _ in range(example.shape[1])]),
        outputs=Schema([ColSpec("double") for _ in range(n_controls)]),
    )
    with tempfile.TemporaryDirectory() as work:
        weights = save_controller(controller, Path(work, "controller.safetensors"))
        package = Path(work, "src")
        shutil.copytree(PACKAGE, package, ignore=shutil.ignore_patterns("__pycache__"))
        mlflow.pyfunc.save_model(
            path=str(path),
            python_model=str(CODE),
            artifacts={"controller": str(weights)},
            code_paths=[str(package)],
            signature=signature,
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


def log_controller(
    run: TrackedRun,
    controller: Controller,
    example: np.ndarray,
    params: dict[str, str],
    registered_name: str,
) -> str:
    """``controller`` as the logged model of ``run`` (a :class:`~src.tracking.store.TrackedRun`),
    with ``params`` (the trial's headline settings), and as a new version of the registered
    model ``registered_name``; the model's id, which the run's later metrics are linked to."""
    from mlflow.entities import LoggedModelOutput

    model_id = register_controller(
        run.client,
        run.experiment_id,
        controller,
        example,
        params,
        registered_name,
        run_id=run.run_id,
        lock=run.lock,
    )
    run.client.log_outputs(run.run_id, [LoggedModelOutput(model_id, 0)])
    run.model_id = model_id
    return model_id


def register_controller(
    client: MlflowClient,
    experiment_id: str,
    controller: Controller,
    example: np.ndarray,
    params: dict[str, str],
    registered_name: str,
    run_id: str | None = None,
    tags: dict[str, str] | None = None,
    lock: Callable[[str], contextlib.AbstractContextManager[None]] | None = None,
) -> str:
    """``controller`` as a logged model of the experiment (made by run ``run_id``, if any)
    and as a new version of the registered model ``registered_name`` with ``tags``; the
    logged model's id. ``lock``: the store's lock, under which a missing registered model is
    made (two processes may make the same name at once)."""
    from mlflow.entities import LoggedModelStatus
    from mlflow.exceptions import MlflowException
    from mlflow.models import Model

    logged = client.create_logged_model(
        experiment_id, MODEL_NAME, run_id, params=params, model_type="controller"
    )
    try:
        with tempfile.TemporaryDirectory() as work:
            folder = save_controller_model(controller, Path(work, MODEL_NAME), example)
            model = Model.load(folder)  # the MLmodel file names its logged model and run
            model.model_id, model.run_id = logged.model_id, run_id
            model.save(folder / "MLmodel")
            client.log_model_artifacts(logged.model_id, str(folder))
    except BaseException:
        client.finalize_logged_model(logged.model_id, LoggedModelStatus.FAILED)
        raise
    client.finalize_logged_model(logged.model_id, LoggedModelStatus.READY)
    with (lock or (lambda name: contextlib.nullcontext()))("registry"):
        try:
            client.create_registered_model(registered_name)
        except MlflowException as exc:
            if exc.error_code != "RESOURCE_ALREADY_EXISTS":
                raise
    # without a run, MLflow 3.18 looks the model id up in the default store, not the client's
    linked = logged.model_id if run_id is not None else None
    client.create_model_version(
        registered_name, logged.artifact_location, run_id, tags=tags, model_id=linked
    )
    return logged.model_id
