"""Saving and loading controllers: one file that rebuilds the model without its data."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch

from src.control.lqr import solve_lqr
from src.files import atomic_write
from src.models import make_controller
from src.models.base import Controller
from src.models.scaling import Scaling
from src.problems.base import OptimalControlProblem

FORMAT_VERSION = 1


def save_controller(
    model: Controller, path: str | Path, extra: dict[str, Any] | None = None
) -> Path:
    """Write ``model`` (state dict, scaling, architecture, problem identity) atomically."""
    path = Path(path)
    payload = {
        "format_version": FORMAT_VERSION,
        "arch": model.name,
        "hyperparameters": model.hyperparameters(),
        "problem": model.problem_config,
        "scaling": model.scaling.to_dict(),
        "state_dict": model.state_dict(),
        "extra": extra or {},
    }
    atomic_write(path, lambda f: torch.save(payload, f))
    return path


def load_controller(
    path: str | Path, problem: OptimalControlProblem, arch: str | None = None
) -> Controller:
    """Rebuild the controller saved at ``path`` for ``problem``.

    Refuses, with a message that says why, a file that is not a controller, was saved for
    another problem (or other parameters of it), or holds another architecture than ``arch``.
    """
    return load_controller_with_extra(path, problem, arch)[0]


def load_controller_with_extra(
    path: str | Path, problem: OptimalControlProblem, arch: str | None = None
) -> tuple[Controller, dict[str, Any]]:
    """:func:`load_controller` and the ``extra`` dict saved with the model."""
    path = Path(path)
    try:
        payload = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as exc:
        raise ValueError(f"{path} is not a readable controller file: {exc}") from exc
    if not isinstance(payload, dict) or payload.get("format_version") != FORMAT_VERSION:
        raise ValueError(f"{path} is not a controller file of format {FORMAT_VERSION}")
    if payload["problem"] != problem.config():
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
    model.load_state_dict(payload["state_dict"], strict=True)
    return model, payload["extra"]
