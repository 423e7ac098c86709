"""Trained models kept on disk by model key, so that a trial run again retrains nothing."""

from __future__ import annotations

import dataclasses
import logging
from pathlib import Path
from typing import Any

import numpy as np

from src.control.lqr import LQR
from src.data.dataset import Dataset
from src.models import Controller, Scaling, make_controller
from src.models.io import MODEL_SUFFIX, load_controller_with_extra, save_controller
from src.problems.base import OptimalControlProblem
from src.training import train
from src.trial.spec import TrialSpec

log = logging.getLogger(__name__)

#: What tells one training run from another of the same model key: a model retrained with
#: other kernels ends elsewhere (float32 rounding), and these figures with it.
TRAINING_FINGERPRINT = ("iterations", "evaluations", "initial_loss", "final_loss")
#: What a training record holds that the model file leaves out: the times (another run,
#: another clock: the file would not be reproducible) and the loss history (an array there).
NOT_IN_MODEL_FILE = ("seconds", "cpu_seconds", "loss_history")


def is_recorded_model(extra: dict[str, Any], training: dict[str, Any]) -> bool:
    """Whether the model saved with ``extra`` is the one a trial record's ``training``
    describes, and not a retraining of the same key (:data:`TRAINING_FINGERPRINT`)."""
    saved = extra.get("training") or {}
    return all(saved.get(k) == training.get(k) for k in TRAINING_FINGERPRINT)


def trained_model(
    spec: TrialSpec,
    problem: OptimalControlProblem,
    lqr: LQR,
    train_set: Dataset,
    models_dir: str | Path,
    progress: bool = False,
) -> tuple[Controller, dict[str, Any], Path, bool]:
    """The trial's trained controller, its training record, the model file and whether it
    was reused: from ``models_dir`` if a previous run trained it (an unreadable file is
    reported and trained again; a reused model's record has no times); a new one is trained
    on the caller's threads."""
    path = Path(models_dir) / f"{spec.name}-{spec.model_key()}{MODEL_SUFFIX}"
    arch = dict(spec.arch)
    name = arch.pop("name")
    if path.exists():
        try:
            model, extra = load_controller_with_extra(path, problem, arch=name)
            history = extra["arrays"].get("loss_history", np.zeros(0))
            return model, {**extra["training"], "loss_history": history.tolist()}, path, True
        except (ValueError, KeyError) as exc:  # a corrupt file included (CorruptModelFile)
            log.warning("%s: %s; training again", path, exc)
            path.unlink(missing_ok=True)
    scaling = Scaling.from_data(train_set.x, train_set.lam, train_set.u, train_set.V)
    model = make_controller(name, problem, lqr, scaling, seed=spec.seed, **arch)
    result = dataclasses.asdict(train(model, train_set, spec.train, None, progress))
    result["n_points"] = train_set.n_points
    saved = {k: v for k, v in result.items() if k not in NOT_IN_MODEL_FILE}
    history = {"loss_history": np.asarray(result["loss_history"], dtype=np.float64)}
    save_controller(model, path, {"training": saved, "spec": spec.model_identity()}, history)
    return model, result, path, False
