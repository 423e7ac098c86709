"""An MLflow ``pyfunc`` controller: ``predict`` maps states ``(N, n)`` to controls ``(N, m)``.

The model is a ``torch.export`` program (the artifact ``controller``) exported from a trained
qrlab controller in float64 by :func:`src.tracking.controller_model.save_controller_model`; this
file is the model's code (MLflow's models from code), so loading it needs torch, numpy and
mlflow only::

    controller = mlflow.pyfunc.load_model("runs:/<run id>/controller")
    u = controller.predict(x)
"""

import warnings

import mlflow
import numpy as np
import torch
from mlflow.pyfunc import PythonModel


class ExportedController(PythonModel):
    """``u = û(x)`` of an exported controller."""

    def load_context(self, context):
        with warnings.catch_warnings():
            # torch's loader warns about its own packing of the constants; they load whole
            warnings.filterwarnings("ignore", "No complete tensor found", UserWarning)
            self.module = torch.export.load(context.artifacts["controller"]).module()

    def predict(self, context, model_input: np.ndarray, params=None) -> np.ndarray:
        x = torch.as_tensor(np.asarray(model_input, dtype=np.float64))
        with torch.no_grad():
            return self.module(x).numpy()


mlflow.models.set_model(ExportedController())
