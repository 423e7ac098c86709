"""Saving and loading controllers: one file that rebuilds the model without its data.

A model file is a safetensors file (written atomically): the state dict and any arrays (a
loss history) as tensors, and the rest — architecture, hyperparameters, problem, scaling and
the caller's ``extra`` — as one JSON string in its metadata, with a sha256 of the whole
content (:func:`content_digest`), checked on load: safetensors reads the bytes as they are,
so a flipped byte in the tensor data would otherwise load silently. Loading runs no pickle.

The file is a function of the trained model alone: no times, paths, dates or random ids (as
``torch.save`` writes), so a retraining that reproduces the model reproduces its file bit for
bit (its sha256, as a trial record carries it). Trainable weights that are float32 values (a
float32 training run) are stored as float32, half the bytes, and come back exactly; buffers
(LQR's ``P`` and ``K``) stay float64.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

import numpy as np
import torch
from safetensors import SafetensorError, safe_open
from safetensors.torch import save as safetensors_bytes

from src.control.lqr import solve_lqr
from src.files import atomic_write
from src.models import make_controller
from src.models.base import Controller
from src.models.scaling import Scaling
from src.problems import problem_from_config, problem_identity
from src.problems.base import OptimalControlProblem

FORMAT_VERSION = 3
#: The model files' suffix.
MODEL_SUFFIX = ".safetensors"
#: The metadata entry holding everything but the tensors.
_HEADER = "qrlab"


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
    atomically. ``extra["arrays"]`` (what :func:`load_controller_with_extra` gives back) is
    taken as ``arrays``: a loaded model saves again as it was."""
    path = Path(path)
    extra = dict(extra or {})
    arrays = {**extra.pop("arrays", {}), **(arrays or {})}
    trainable = {name for name, p in model.named_parameters() if p.requires_grad}
    payload = {
        "format_version": FORMAT_VERSION,
        "arch": model.name,
        "hyperparameters": model.hyperparameters(),
        "problem": model.problem_config,
        "scaling": model.scaling.to_dict(),
        "state_dict": {k: _stored(v, k in trainable) for k, v in model.state_dict().items()},
        # plain JSON values (numpy scalars made Python numbers)
        "extra": json.loads(json.dumps(extra, default=_plain_number)),
        "arrays": {k: torch.as_tensor(np.asarray(v, dtype=np.float64)) for k, v in arrays.items()},
    }
    payload["sha256"] = content_digest(payload)
    tensors = {f"state_dict/{k}": v.contiguous() for k, v in payload["state_dict"].items()}
    tensors.update({f"arrays/{k}": v.contiguous() for k, v in payload["arrays"].items()})
    rest = {k: v for k, v in payload.items() if k not in ("state_dict", "arrays")}
    data = safetensors_bytes(tensors, metadata={_HEADER: json.dumps(rest, sort_keys=True)})
    atomic_write(path, lambda f: f.write(data))
    return path


def _read(path: Path) -> dict[str, Any]:
    """A model file's payload as :func:`save_controller` built it."""
    with safe_open(str(path), framework="pt") as f:
        rest = json.loads((f.metadata() or {})[_HEADER])
        tensors = {k: f.get_tensor(k) for k in f.keys()}
    if not isinstance(rest, dict):
        raise ValueError("its metadata is not a controller's")
    groups: dict[str, dict[str, torch.Tensor]] = {"state_dict": {}, "arrays": {}}
    for name, tensor in tensors.items():
        group, _, key = name.partition("/")
        groups[group][key] = tensor
    return {**rest, **groups}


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
        payload = _read(path)
    except (OSError, SafetensorError, KeyError, ValueError, TypeError) as exc:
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


def load_model_file(path: str | Path) -> Controller:
    """The controller saved at ``path``, for the problem the file names (verified as
    :func:`load_controller` does)."""
    try:
        problem = _read(Path(path))["problem"]
    except (OSError, SafetensorError, KeyError, ValueError, TypeError) as exc:
        raise CorruptModelFile(f"{path} is not a readable controller file: {exc}") from exc
    return load_controller(path, problem_from_config(problem))
