"""An MLflow ``pyfunc`` controller: ``predict`` maps states ``(N, n)`` to controls ``(N, m)``.

The model's artifact ``controller`` is a qrlab model file (safetensors, no pickle), written by
:func:`src.tracking.controller_model.save_controller_model`, and its code path is qrlab's
``src`` package, which rebuilds the controller from it (:func:`src.models.io.load_model_file`);
this file is the model's code (MLflow's models from code)::

    controller = mlflow.pyfunc.load_model("runs:/<run id>/controller")
    u = controller.predict(x)  # float64 or float32 rows, a list of rows, a DataFrame
"""

import mlflow
import numpy as np
import pandas as pd
from mlflow.pyfunc import PythonModel


class SavedController(PythonModel):
    """``u = û(x)`` of the controller in the model file."""

    def load_context(self, context):
        from src.models.io import load_model_file

        self.controller = load_model_file(context.artifacts["controller"])

    def predict(self, context, model_input: pd.DataFrame, params=None) -> np.ndarray:
        # MLflow's schema check hands every batch over as a DataFrame; copied, since torch
        # warns about its read-only buffer
        states = np.array(model_input, dtype=np.float64)
        return self.controller.control(states)


mlflow.models.set_model(SavedController())
