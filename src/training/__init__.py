"""Training of the network controllers: full-batch L-BFGS on the scaled losses (protocol §3)."""

from src.training.lbfgs import (
    TrainResult,
    TrainSettings,
    loss_and_gradient,
    train,
    training_tensors,
)

__all__ = ["TrainResult", "TrainSettings", "loss_and_gradient", "train", "training_tensors"]
