"""One trial of the paper's protocol: data → train → evaluate → MLflow run (protocol §2–4).

A trial is fixed by a :class:`TrialSpec` (problem, architecture, training-set size and seed,
training and solver settings, the evaluation sets); its key hashes all of it, so a rerun of
the same spec finds the finished run and skips it. The trained model is kept under
``models_dir`` by a key that leaves the evaluation out: a trial whose evaluation failed (or
was changed) retrains nothing. The seed draws both the training set's initial conditions
and the network's weights ("ten trials each with different random initial
conditions (and weight initialisations)", protocol §2).

``spec.py``: the spec and its keys; ``model_store.py``: trained models by model key;
``pipeline.py``: :func:`run_trial`, the run itself; ``shipped.py``: the release's trained
controllers by trial (:func:`load_shipped`).
"""

from src.trial.model_store import trained_model
from src.trial.pipeline import TrialOutcome, TrialRuntime, run_trial
from src.trial.shipped import Shipped, load_shipped, reevaluate
from src.trial.spec import TRIAL_VERSION, TrialSpec

__all__ = [
    "TRIAL_VERSION",
    "Shipped",
    "TrialOutcome",
    "TrialRuntime",
    "TrialSpec",
    "load_shipped",
    "reevaluate",
    "run_trial",
    "trained_model",
]
