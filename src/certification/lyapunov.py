"""The Lyapunov functions ``W`` a region is certified with, and their enclosures.

- :class:`Quadratic`: ``W = eᵀPe`` (LQR's ``P`` or the model's closed-loop one).
- :class:`Shaped`: ``W = eᵀPe · exp(g(x) - g(x_f))`` with ``g`` a tanh network (a learned
  Lyapunov function: fitted, e.g., to ``log(V_cl / eᵀPe)`` with ``V_cl`` the loop's own
  cost-to-go). ``W`` is positive definite, has ``P``'s quadratic at ``x_f`` (so the inner
  ellipsoid's argument meets it there) and, ``g`` being bounded, bounded sublevel sets.

Each gives its value over forms and an enclosure of a positive multiple of ``Ẇ = ∇W·F`` (for
:class:`Shaped`, ``Ẇ e^{-(g - g_f)}``: the sign is what is proven).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any

import numpy as np
import torch

from src.certification.enclosure import NetworkEnclosure
from src.certification.interval import Interval
from src.models.mlp import MLP


class LyapunovFunction(ABC):
    """``W`` with ``W(x_f) = 0``, ``W ≥ eᵀPe · m`` for some ``m > 0``."""

    name: str

    def __init__(self, P: np.ndarray, x_f: np.ndarray) -> None:
        self.P, self.x_f = np.asarray(P, dtype=np.float64), np.asarray(x_f, dtype=np.float64)

    def quadratic(self, x) -> Any:
        e = x - self.x_f
        return (e.matmul(self.P) * e).sum(-1)

    @abstractmethod
    def value(self, x: np.ndarray) -> np.ndarray:
        """``W`` at states ``(N, n)``, in floating point."""

    @abstractmethod
    def bounds(self, x) -> Interval:
        """``W`` over forms or boxes ``(N, n)``."""

    @abstractmethod
    def decrease(self, x, field) -> Interval:
        """A positive multiple of ``Ẇ`` over forms ``x`` with ``F``'s enclosure ``field``."""


class Quadratic(LyapunovFunction):
    """``W = eᵀPe``; ``Ẇ = 2eᵀPF``."""

    name = "quadratic"

    def value(self, x: np.ndarray) -> np.ndarray:
        e = np.atleast_2d(x) - self.x_f
        return np.einsum("ni,ij,nj->n", e, self.P, e)

    def bounds(self, x) -> Interval:
        return self.quadratic(x).to_interval()

    def decrease(self, x, field) -> Interval:
        return ((x - self.x_f).matmul(2.0 * self.P) * field).sum(-1).to_interval()


class Shaped(LyapunovFunction):
    """``W = eᵀPe · exp(g(x) - g(x_f))``, ``g`` an :class:`~src.models.mlp.MLP` on inputs scaled
    by ``center``, ``half_range``; ``Ẇ e^{-(g - g_f)} = 2eᵀPF + eᵀPe ∇g·F``."""

    name = "shaped"

    def __init__(
        self,
        P: np.ndarray,
        x_f: np.ndarray,
        network: MLP,
        center: np.ndarray,
        half_range: np.ndarray,
    ) -> None:
        super().__init__(P, x_f)
        self.network = network
        self.center, self.half_range = center, half_range
        self.enclosure = NetworkEnclosure(network, center, half_range)
        self.at_f = self.enclosure.value(Interval.point(self.x_f[None]))

    def _g(self, x: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            t = torch.as_tensor(np.atleast_2d(x))
            c, h = torch.as_tensor(self.center), torch.as_tensor(self.half_range)
            out = (
                self.network(t, c, h)[:, 0]
                - self.network(torch.as_tensor(self.x_f)[None], c, h)[:, 0]
            )
        return out.numpy()

    def value(self, x: np.ndarray) -> np.ndarray:
        e = np.atleast_2d(x) - self.x_f
        return np.einsum("ni,ij,nj->n", e, self.P, e) * np.exp(self._g(x))

    def bounds(self, x) -> Interval:
        g = (self.enclosure.value(x) - self.at_f)[:, 0]
        return (self.quadratic(x) * g.exp()).to_interval()

    def decrease(self, x, field) -> Interval:
        _, grad = self.enclosure.value_and_jacobian(x)
        e = x - self.x_f
        linear = (e.matmul(2.0 * self.P) * field).sum(-1)
        shaping = self.quadratic(x) * (grad[:, 0, :] * field).sum(-1)
        return (linear + shaping).to_interval()
