"""Full-batch L-BFGS training (`sec: model training`).

The optimiser is scipy's L-BFGS-B driven by torch's loss and gradient, the optimiser the
paper's experiments ran, so its stopping rule is scipy's: the loss change relative to
``max(|f_k|, |f_{k+1}|, 1)`` below ``ftol`` (default ``2.2e-9``, protocol §3). ``max_iter``
(30,000, the authors' ``maxiter``) is a safety cap only; ``gtol`` defaults to a value that keeps
the projected-gradient test out of the way.

``dtype`` is the precision of the loss and its gradient while training (the authors' own
implementation trained float32 networks through the same scipy optimiser), ``device`` where
they are computed (``cpu``, ``cuda``, ``cuda:<n>``). Whatever they are, the controller handed
back is float64 on the CPU: a float32 or CUDA run trains a copy of the model in that precision
on that device and writes its parameters back (exactly: every float32 is a float64), so the
model's buffers (``x_f``, LQR's ``P`` and ``K``, the scaling) never lose digits and the
closed-loop tests evaluate the trained weights in float64. On a GPU only the loss and its
gradient run there; L-BFGS-B's own updates stay scipy's, on the CPU, so its stopping rule is
the same.
"""

from __future__ import annotations

import contextlib
import copy
import re
import time
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np
import scipy.optimize
import torch
from torch.nn.utils import parameters_to_vector, vector_to_parameters

from src.models.base import Controller
from src.progress import bar as progress_bar
from src.runtime import limited_threads
from src.settings import SettingsError, check_fields, require, settings_from_dict

#: The training precisions.
DTYPES = {"float32": torch.float32, "float64": torch.float64}
#: The training devices: the CPU or a CUDA GPU (by index).
DEVICE = re.compile(r"cpu|cuda(:\d+)?")
DEVICE_HINT = "must be cpu, cuda or cuda:<index>"


def check_device(device: str) -> None:
    """Refuse a CUDA device this machine does not have (before any work)."""
    if device == "cpu":
        return
    count = torch.cuda.device_count() if torch.cuda.is_available() else 0
    index = int(device.partition(":")[2] or 0)
    if index >= count:
        have = f"{count} CUDA device(s)" if count else "no CUDA device (a CPU build of torch?)"
        raise SettingsError(f"train.device: {device} is not available: this machine has {have}")


@dataclass(frozen=True)
class TrainSettings:
    """L-BFGS options; ``dtype``: the training precision (``float32`` or ``float64``). Only
    what changes the result: the threads and the progress bar are arguments of :func:`train`.

    From Python the default precision is float64, the exact arithmetic; the platform's config
    (``conf/train/lbfgs.yaml``, what ``src.run``, the sweeps and the experiments use) trains in
    float32, the default the precision panel decided (experiments/burgers/precision/README.md)."""

    config_path: ClassVar[str] = "train"

    max_iter: int = 30000
    dtype: str = "float64"
    ftol: float = 2.220446049250313e-09
    gtol: float = 1e-12
    history: int = 10
    device: str = "cpu"

    def __post_init__(self) -> None:
        check_fields(self)
        require(DEVICE.fullmatch(self.device) is not None, self, "device", DEVICE_HINT)
        require(self.max_iter >= 1, self, "max_iter", "must be at least 1")
        require(self.ftol > 0, self, "ftol", "must be positive")
        require(self.gtol >= 0, self, "gtol", "must be non-negative")
        require(self.history >= 1, self, "history", "must be at least 1")
        require(self.dtype in DTYPES, self, "dtype", f"must be one of {', '.join(DTYPES)}")

    @classmethod
    def from_dict(cls, params: dict[str, Any]) -> TrainSettings:
        """Build from a plain mapping (a Hydra group), refusing unknown keys."""
        return settings_from_dict(cls, params, "training")


@dataclass
class TrainResult:
    """What a training run did: its wall and CPU time (the training process's, all its
    threads), iterations, loss evaluations, losses, why it stopped."""

    seconds: float
    cpu_seconds: float
    iterations: int
    evaluations: int
    initial_loss: float
    final_loss: float
    stop_reason: str
    converged: bool
    loss_history: list[float] = field(default_factory=list)


def training_tensors(model: Controller, data: Any) -> dict[str, Any]:
    """The arguments of ``model.loss``: ``x, u, lam, V`` of a data set (anything with those
    arrays) as tensors of the model's precision, checked against the model's dimensions, and
    ``lqr``, the model's LQR terms at ``x`` (built on the first evaluation, then kept:
    constants)."""
    x, u = np.asarray(data.x), np.asarray(data.u)
    if x.ndim != 2 or x.shape[0] == 0:
        raise ValueError("the training data are empty")
    if x.shape[1] != model.n_states:
        raise ValueError(
            f"the data have {x.shape[1]} states but the model expects {model.n_states}"
        )
    if u.shape != (x.shape[0], model.n_controls):
        raise ValueError(f"controls of shape {u.shape} do not match {x.shape[0]} states")
    device, dtype = model.x_f.device, model.x_f.dtype
    out = {
        "x": torch.as_tensor(x, dtype=dtype, device=device),
        "u": torch.as_tensor(u, dtype=dtype, device=device),
    }
    for key, shape in (("lam", x.shape), ("V", (x.shape[0],))):
        value = getattr(data, key, None)
        if value is not None:
            value = np.asarray(value)
            if value.shape != shape:
                raise ValueError(f"{key} of shape {value.shape} does not match {shape}")
            out[key] = torch.as_tensor(value, dtype=dtype, device=device)
    out["lqr"] = model.lqr_terms(out["x"])
    return out


def loss_and_gradient(
    model: Controller, tensors: dict[str, Any], params: list[torch.nn.Parameter]
) -> torch.Tensor:
    """Evaluate the loss and put its gradient into ``params``' ``.grad``.

    ``backward(inputs=params)`` keeps autograd from also differentiating with respect to
    the states, which value models mark as requiring gradients.
    """
    for p in params:
        p.grad = None
    loss = model.loss(**tensors)
    loss.backward(inputs=params)
    return loss


def train(
    model: Controller,
    data: Any,
    settings: TrainSettings | None = None,
    threads: int | None = 1,
    progress: bool = False,
) -> TrainResult:
    """Fit ``model`` to ``data`` (``x, u`` and, for the optional losses, ``lam, V``) in the
    precision ``settings.dtype``; ``model`` keeps its own precision (see the module).

    ``threads``: torch and BLAS threads while training (a sweep runs one process per core);
    ``None`` leaves the caller's limit as it is (a trial limits all its work at once);
    ``progress``: a progress bar."""
    settings = settings or TrainSettings()
    bad = isinstance(threads, bool) or not isinstance(threads, int) or threads < 1
    if threads is not None and bad:
        raise ValueError(f"threads: must be a positive integer or None, got {threads!r}")
    dtype, device = DTYPES[settings.dtype], torch.device(settings.device)
    if dtype == model.x_f.dtype and device == model.x_f.device:
        return _train(model, data, settings, threads, progress)
    working = copy.deepcopy(model).to(device=device, dtype=dtype)
    result = _train(working, data, settings, threads, progress)
    with torch.no_grad():
        for target, trained in zip(model.parameters(), working.parameters(), strict=True):
            target.copy_(trained)
    return result


def _train(
    model: Controller, data: Any, settings: TrainSettings, threads: int | None, progress: bool
) -> TrainResult:
    tensors = training_tensors(model, data)
    params = [p for p in model.parameters() if p.requires_grad]
    if not params:
        with torch.no_grad():
            loss = float(model.loss(**tensors))
        return TrainResult(0.0, 0.0, 0, 1, loss, loss, "no trainable parameters", True, [loss])

    history: list[float] = []
    evaluations = 0

    def loss_and_grad(theta: np.ndarray) -> tuple[float, np.ndarray]:
        nonlocal evaluations
        evaluations += 1
        with torch.no_grad():
            vector_to_parameters(torch.from_numpy(theta).to(device, dtype), params)
        loss = loss_and_gradient(model, tensors, params)
        grad = torch.cat([p.grad.reshape(-1) for p in params])
        return float(loss.detach()), grad.cpu().numpy().astype(np.float64, copy=False)

    dtype, device = params[0].dtype, params[0].device
    bar = progress_bar(total=settings.max_iter, desc=f"train {model.name}", disable=not progress)

    def callback(intermediate_result: scipy.optimize.OptimizeResult) -> None:
        history.append(float(intermediate_result.fun))
        bar.update(1)
        bar.set_postfix(loss=f"{intermediate_result.fun:.3e}", refresh=False)

    model.train()
    start, cpu_start = time.perf_counter(), time.process_time()
    try:
        with limited_threads(threads) if threads is not None else contextlib.nullcontext():
            theta0 = parameters_to_vector(params).detach().cpu().numpy().astype(np.float64)
            initial = loss_and_grad(theta0)[0]
            result = scipy.optimize.minimize(
                loss_and_grad,
                theta0,
                jac=True,
                method="L-BFGS-B",
                callback=callback,
                options={
                    "maxiter": settings.max_iter,
                    "maxfun": 10 * settings.max_iter,
                    "ftol": settings.ftol,
                    "gtol": settings.gtol,
                    "maxcor": settings.history,
                },
            )
        with torch.no_grad():
            vector_to_parameters(torch.from_numpy(result.x).to(device, dtype), params)
    finally:
        bar.close()
        model.eval()
    seconds, cpu_seconds = time.perf_counter() - start, time.process_time() - cpu_start
    for p in params:
        p.grad = None
    return TrainResult(
        seconds=seconds,
        cpu_seconds=cpu_seconds,
        iterations=int(result.nit),
        evaluations=evaluations,
        initial_loss=initial,
        final_loss=float(result.fun),
        stop_reason=str(result.message),
        converged=bool(result.success),
        loss_history=history,
    )
