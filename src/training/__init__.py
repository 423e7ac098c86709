"""Training of the network controllers: full-batch L-BFGS on the scaled losses (protocol §3)."""

from src.training.lbfgs import (
    TrainResult,
    TrainSettings,
    check_device,
    loss_and_gradient,
    train,
    training_tensors,
)

__all__ = [
    "TrainResult",
    "TrainSettings",
    "check_device",
    "loss_and_gradient",
    "train",
    "training_tensors",
]
