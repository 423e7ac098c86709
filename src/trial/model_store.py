"""Trained models kept on disk by model key, so that a trial run again retrains nothing."""

from __future__ import annotations

import dataclasses
import logging
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from src.control.lqr import LQR
from src.data.dataset import Dataset
from src.files import file_sha256
from src.models import Controller, Scaling, make_controller
from src.models.io import MODEL_SUFFIX, load_controller_with_extra, save_controller
from src.problems.base import OptimalControlProblem
from src.sampling import adaptive_training
from src.training import train
from src.trial.spec import TrialSpec

log = logging.getLogger(__name__)

#: What tells one training run from another of the same model key: a model retrained with
#: other kernels ends elsewhere (float32 rounding), and these figures with it.
TRAINING_FINGERPRINT = ("iterations", "evaluations", "initial_loss", "final_loss")
#: What a training record holds that the model file leaves out: the times (another run,
#: another clock: the file would not be reproducible) and the loss history (an array there).
NOT_IN_MODEL_FILE = ("seconds", "cpu_seconds", "loss_history")


def model_path(spec: TrialSpec, models_dir: str | Path) -> Path:
    """Where the model of ``spec`` is kept: ``<models_dir>/<name>-<model key>.safetensors``."""
    return Path(models_dir) / f"{spec.name}-{spec.model_key()}{MODEL_SUFFIX}"


def verify_kept_model(
    path: Path, sha256: str, restore: Callable[[Path], Path | None] | None = None
) -> str | None:
    """``None`` where the model file at ``path`` is absent or is the one its run recorded
    (``sha256``), after restoring it from ``restore`` (the run's copy, written into the
    folder it is given) where it was not; else why it is damaged. A damaged file is never
    left in place of a good copy, and never deleted: it is the only one there is."""
    if not path.exists() or file_sha256(path) == sha256:
        return None
    log.warning("%s is not the model file its run recorded (sha256)", path)
    if restore is not None:
        with tempfile.TemporaryDirectory(dir=path.parent) as work:
            copy = restore(Path(work))
            if copy is not None and file_sha256(copy) == sha256:
                os.replace(copy, path)
                log.warning("%s restored from its run's copy", path)
                return None
    return (
        f"{path}: damaged (its sha256 is not the {sha256[:12]}… its run recorded) and no "
        "good copy in the store; delete it (and the trial's record and run) to train again"
    )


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
    path = model_path(spec, models_dir)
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


def adaptive_trained_model(
    spec: TrialSpec,
    problem: OptimalControlProblem,
    lqr: LQR,
    cache_dir: str | Path,
    models_dir: str | Path,
    n_jobs: int = 1,
    progress: bool = False,
) -> tuple[Dataset, Controller, dict[str, Any], Path, bool]:
    """The adaptive trial's training set, controller, training record (summed over the
    rounds, each round's log under ``rounds_log``), model file and whether every round was
    reused: the sampler's rounds (:func:`src.sampling.adaptive_training`, cached under
    ``cache_dir``), the final model kept in ``models_dir`` as any trial's is."""
    result = adaptive_training(
        spec.sampling, problem, lqr, spec.arch, spec.seed, spec.ntraj, spec.train,
        spec.solver, cache_dir, spec.consulted_models(), n_jobs, progress,
    )  # fmt: skip
    training = {**result.training(), "rounds_log": result.rounds}
    path = model_path(spec, models_dir)
    if not path.exists() or not result.reused:
        kept = ("loss_history", "rounds_log", "bvp_seconds", "probe_cpu_seconds")
        saved = {k: v for k, v in training.items() if k not in NOT_IN_MODEL_FILE + kept}
        history = {"loss_history": np.asarray(result.loss_history, dtype=np.float64)}
        save_controller(
            result.controller, path, {"training": saved, "spec": spec.model_identity()}, history
        )
    return result.dataset, result.controller, training, path, result.reused
