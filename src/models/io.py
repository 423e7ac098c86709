"""Saving and loading controllers: one file that rebuilds the model without its data.

A model file (``torch.save``, written atomically) holds plain data only — tensors, dicts,
lists, strings and numbers — so it is read with ``weights_only=True``, and a sha256 of its
whole content (:func:`content_digest`), checked on load: ``torch.load`` does not verify the
zip CRCs, so a flipped byte in the tensor data would otherwise load silently.

The file is a function of the trained model alone: no times, paths or dates, so a retraining
that reproduces the model reproduces its file bit for bit (its sha256, as a trial record
carries it). Trainable weights that are float32 values (a float32 training run) are stored
as float32, half the bytes, and come back exactly; buffers (LQR's ``P`` and ``K``, the
scaling) stay float64.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

import numpy as np
import torch

from src.control.lqr import solve_lqr
from src.files import atomic_write
from src.models import make_controller
from src.models.base import Controller
from src.models.scaling import Scaling
from src.problems import problem_identity
from src.problems.base import OptimalControlProblem

FORMAT_VERSION = 3


class CorruptModelFile(ValueError):
    """A model file that cannot be read back whole, or that is not a controller file."""


def content_digest(payload: dict[str, Any]) -> str:
    """sha256 of a model file's content: every entry but ``sha256`` as JSON, tensors by name,
    dtype, shape and bytes."""
    h = hashlib.sha256()
    tensors: dict[str, torch.Tensor] = {}

    def plain(value: Any, where: str) -> Any:
        if isinstance(value, torch.Tensor):
            tensors[where] = value
            return f"<tensor {where}>"
        if isinstance(value, dict):
            return {str(k): plain(v, f"{where}/{k}") for k, v in value.items()}
        if isinstance(value, list | tuple):
            return [plain(v, f"{where}/{i}") for i, v in enumerate(value)]
        return value

    rest = plain({k: v for k, v in payload.items() if k != "sha256"}, "")
    h.update(json.dumps(rest, sort_keys=True).encode())
    for where in sorted(tensors):
        t = tensors[where].detach().cpu().contiguous()
        h.update(f"{where}:{t.dtype}:{tuple(t.shape)}".encode())
        h.update(t.numpy().tobytes())
    return h.hexdigest()


def _plain_number(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"not storable in a model file: {type(value).__name__}")


def _stored(tensor: torch.Tensor, trainable: bool) -> torch.Tensor:
    """A state-dict entry as stored: a trainable float64 tensor of float32 values as float32."""
    tensor = tensor.detach().cpu().clone()
    if trainable and tensor.dtype == torch.float64:
        single = tensor.to(torch.float32)
        if torch.equal(single.to(torch.float64), tensor):
            return single
    return tensor


def save_controller(
    model: Controller,
    path: str | Path,
    extra: dict[str, Any] | None = None,
    arrays: dict[str, np.ndarray] | None = None,
) -> Path:
    """Write ``model`` (state dict, scaling, architecture, problem identity), ``extra``
    (plain JSON values), ``arrays`` (float64 vectors: a loss history) and the checksum
    atomically."""
    path = Path(path)
    trainable = {name for name, p in model.named_parameters() if p.requires_grad}
    payload = {
        "format_version": FORMAT_VERSION,
        "arch": model.name,
        "hyperparameters": model.hyperparameters(),
        "problem": model.problem_config,
        "scaling": model.scaling.to_dict(),
        "state_dict": {k: _stored(v, k in trainable) for k, v in model.state_dict().items()},
        # plain JSON values (numpy scalars made Python numbers): what weights_only loads
        "extra": json.loads(json.dumps(extra or {}, default=_plain_number)),
        "arrays": {
            k: torch.as_tensor(np.asarray(v, dtype=np.float64)) for k, v in (arrays or {}).items()
        },
    }
    payload["sha256"] = content_digest(payload)
    atomic_write(path, lambda f: torch.save(payload, f))
    return path


def load_controller(
    path: str | Path, problem: OptimalControlProblem, arch: str | None = None
) -> Controller:
    """Rebuild the controller saved at ``path`` for ``problem``.

    Refuses, with a message that says why (:class:`CorruptModelFile`), a file that is not a
    controller, whose content does not match its checksum, was saved for another problem (or
    other parameters of it), or holds another architecture than ``arch``.
    """
    return load_controller_with_extra(path, problem, arch)[0]


def load_controller_with_extra(
    path: str | Path, problem: OptimalControlProblem, arch: str | None = None
) -> tuple[Controller, dict[str, Any]]:
    """:func:`load_controller` and the ``extra`` dict saved with the model, its ``arrays``
    under ``extra["arrays"]`` as float64 numpy vectors."""
    path = Path(path)
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:
        raise CorruptModelFile(f"{path} is not a readable controller file: {exc}") from exc
    if not isinstance(payload, dict) or payload.get("format_version") != FORMAT_VERSION:
        raise CorruptModelFile(f"{path} is not a controller file of format {FORMAT_VERSION}")
    if payload.get("sha256") != content_digest(payload):
        raise CorruptModelFile(f"{path}: content does not match its checksum (corrupt file)")
    if problem_identity(payload["problem"]) != problem_identity(problem.config()):
        raise ValueError(
            f"{path} was saved for problem {payload['problem']}, not {problem.config()}"
        )
    if arch is not None and payload["arch"] != arch:
        raise ValueError(f"{path} holds architecture {payload['arch']!r}, not {arch!r}")
    scaling = Scaling(
        **{
            k: (np.asarray(v, dtype=np.float64) if isinstance(v, list) else float(v))
            for k, v in payload["scaling"].items()
        }
    )
    model = make_controller(
        payload["arch"], problem, solve_lqr(problem), scaling, **payload["hyperparameters"]
    )
    model.load_state_dict(payload["state_dict"], strict=True)  # float32 weights: exact
    arrays = {k: v.numpy() for k, v in payload["arrays"].items()}
    return model, {**payload["extra"], "arrays": arrays}
