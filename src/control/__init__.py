"""Control-theoretic building blocks shared by data generation and the models."""

from src.control.lqr import LQR, solve_lqr
from src.control.saturation import saturate, saturation_constants

__all__ = ["LQR", "saturate", "saturation_constants", "solve_lqr"]
