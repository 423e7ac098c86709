"""Affine arithmetic: first-order forms ``x = c + Σ_q a_q ε_q + ρ``, ``|ρ| ≤ r`` a remainder and
the symbols ``ε`` ranging over the cube ``[-1, 1]^Q`` (a box's own coordinates) or over the
Euclidean unit ball (an ellipsoid's), batched like :class:`Interval`.

Interval arithmetic forgets that every neuron of a layer depends on the same inputs, and its
bounds on a network widen with each layer (the wrapping effect); a form keeps that dependence
exactly through every linear map and linearises the rest:

- a smooth or Lipschitz map ``φ`` (``tanh``, ``exp``, the clip, ``σ``) by the mean value theorem
  about the centre: ``φ(x) = φ(c) + α (x - c) + (ζ - α)(x - c)`` with ``ζ`` in the enclosure
  ``[φ']`` of ``φ'`` over the form's range (Clarke's for the clip), ``α`` its midpoint, so the
  remainder grows by ``rad([φ']) · rad(x)``;
- a product by the exact bilinear part and the bound ``(Σ|a_x| + r_x)(Σ|a_y| + r_y)`` of the
  rest.

Rounding: each result's centre, coefficients and remainder are computed to nearest; the
remainder then absorbs ``γ_k`` times the magnitude of every sum of ``k`` terms formed (the a
priori bound of :mod:`src.certification.interval`) and is itself rounded up.
"""

from __future__ import annotations

import numpy as np

from src.certification.interval import Interval, gamma, up

_U = float(np.finfo(np.float64).eps)  # twice the unit roundoff: also covers the slack's own
_TINY = float(np.finfo(np.float64).smallest_subnormal)


def _grow(r: np.ndarray, *magnitudes: np.ndarray, k: int = 1) -> np.ndarray:
    """``r`` plus the rounding of results of the given magnitudes (sums of ``k`` terms)."""
    g = max(gamma(k), _U)
    total = r
    for m in magnitudes:
        total = total + m * g
    return up(total * (1.0 + 4 * _U) + _TINY)


class Affine:
    """First-order forms of one batch shape ``S``: centres ``c`` ``S``, coefficients ``a``
    ``S + (Q,)``, remainders ``r`` ``S``."""

    __array_ufunc__ = None

    def __init__(self, c: np.ndarray, a: np.ndarray, r: np.ndarray, ball: bool = False) -> None:
        # after an overflow (inf - inf, 0·inf) a form that lost its value encloses everything
        lost = ~np.isfinite(c) | ~np.isfinite(r) | ~np.all(np.isfinite(a), axis=-1)
        if lost.any():
            c, a, r = np.where(lost, 0.0, c), np.where(lost[..., None], 0.0, a), r.copy()
            r = np.where(lost, np.inf, np.broadcast_to(r, c.shape))
        self.c, self.a, self.r, self.ball = c, a, r, ball

    def _new(self, c: np.ndarray, a: np.ndarray, r: np.ndarray) -> Affine:
        """A form over the same symbols."""
        return Affine(c, a, r, self.ball)

    # --------------------------------------------------------------- construction
    @classmethod
    def from_box(cls, box: Interval) -> Affine:
        """The boxes ``(N, n)`` as forms in their own ``n`` coordinates."""
        c, rad = box.midrad()
        n = c.shape[-1]
        a = rad[..., None] * np.eye(n)
        return cls(c, a, np.zeros_like(c))

    @classmethod
    def ellipsoid(cls, center: np.ndarray, T: np.ndarray) -> Affine:
        """The ellipsoids ``{center + T z : |z|₂ ≤ 1}``, ``center`` ``(N, n)``, ``T``
        ``(N, n, Q)``: forms over the Euclidean unit ball of symbols."""
        c = np.asarray(center, dtype=np.float64)
        return cls(c, np.asarray(T, dtype=np.float64), np.zeros_like(c), ball=True)

    @classmethod
    def stack(cls, parts: list[Affine], axis: int = 0) -> Affine:
        return cls(
            np.stack([p.c for p in parts], axis=axis),
            np.stack([p.a for p in parts], axis=axis),
            np.stack([p.r for p in parts], axis=axis),
            parts[0].ball,
        )

    @property
    def shape(self) -> tuple[int, ...]:
        return self.c.shape

    @property
    def symbols(self) -> int:
        return self.a.shape[-1]

    def radius(self) -> np.ndarray:
        """How far the form reaches from its centre: ``Σ|a| + r`` over the cube of symbols,
        ``‖a‖₂ + r`` over the ball."""
        k = self.symbols
        spread = np.sqrt(np.sum(self.a * self.a, -1)) if self.ball else np.abs(self.a).sum(-1)
        return up((spread + self.r) * (1.0 + 2 * gamma(k + 2)) + _TINY)

    def to_interval(self) -> Interval:
        return Interval.around(self.c, self.radius())

    @property
    def lo(self) -> np.ndarray:
        return self.to_interval().lo

    @property
    def hi(self) -> np.ndarray:
        return self.to_interval().hi

    def _norm_axis(self, axis: int) -> int:
        return axis if axis >= 0 else axis + self.c.ndim

    def __getitem__(self, index) -> Affine:
        index = index if isinstance(index, tuple) else (index,)
        return self._new(self.c[index], self.a[(*index, slice(None))], self.r[index])

    def swapaxes(self, i: int, j: int) -> Affine:
        i, j = self._norm_axis(i), self._norm_axis(j)
        return self._new(
            np.swapaxes(self.c, i, j), np.swapaxes(self.a, i, j), np.swapaxes(self.r, i, j)
        )

    # ------------------------------------------------------------- arithmetic
    def _coerce(self, other) -> Affine | np.ndarray:
        """A form, or a point array; an :class:`Interval` becomes a form without coefficients."""
        if isinstance(other, Affine):
            return other
        if isinstance(other, Interval):
            c, rad = other.midrad()
            return self._new(c, np.zeros((*c.shape, self.symbols)), rad)
        return np.asarray(other, dtype=np.float64)

    def __neg__(self) -> Affine:
        return self._new(-self.c, -self.a, self.r)

    def __add__(self, other) -> Affine:
        o = self._coerce(other)
        if isinstance(o, Affine):
            c, a = self.c + o.c, self.a + o.a
            return self._new(c, a, _grow(self.r + o.r, np.abs(c), np.abs(a).sum(-1)))
        c = self.c + o
        a = np.broadcast_to(self.a, (*c.shape, self.symbols))
        return self._new(c, a, _grow(np.broadcast_to(self.r, c.shape), np.abs(c)))

    __radd__ = __add__

    def __sub__(self, other) -> Affine:
        return self + (-self._coerce(other))

    def __rsub__(self, other) -> Affine:
        return (-self) + other

    def __mul__(self, other) -> Affine:
        o = self._coerce(other)
        if not isinstance(o, Affine):
            c, a = self.c * o, self.a * o[..., None]
            return self._new(c, a, _grow(self.r * np.abs(o), np.abs(c), np.abs(a).sum(-1)))
        c = self.c * o.c
        a = self.c[..., None] * o.a + o.c[..., None] * self.a
        rest = self.radius() * o.radius()
        r = np.abs(self.c) * o.r + np.abs(o.c) * self.r + rest
        return self._new(c, a, _grow(r, np.abs(c), np.abs(a).sum(-1), k=3))

    __rmul__ = __mul__

    def __truediv__(self, other) -> Affine:
        """Division by a positive point, as the product by its reciprocal's enclosure."""
        d = np.asarray(other, dtype=np.float64)
        if np.any(~(d > 0)):
            raise ValueError("a form is divided by positive points only")
        return self * Interval(np.nextafter(1.0 / d, 0.0), np.nextafter(1.0 / d, np.inf))

    def square(self) -> Affine:
        """``x²``: ``c² + 2c a·ε`` and the rest ``(a·ε + ρ)² + 2cρ`` in ``[0, rad²] + 2|c|r``."""
        rad = self.radius()
        half = up(rad * rad) * 0.5
        c = self.c * self.c + half
        a = 2.0 * self.c[..., None] * self.a
        r = 2.0 * np.abs(self.c) * self.r + half
        return self._new(c, a, _grow(r, np.abs(c), np.abs(a).sum(-1), k=2))

    def matmul(self, matrix: np.ndarray) -> Affine:
        """``self @ matrix`` for a point ``(k, m)`` matrix over the last axis."""
        W = np.asarray(matrix, dtype=np.float64)
        A = np.abs(W)
        c = self.c @ W
        a = np.swapaxes(np.swapaxes(self.a, -1, -2) @ W, -1, -2)
        magnitude = np.abs(self.c) @ A + np.abs(self.a).sum(-1) @ A
        return self._new(c, a, _grow(up(self.r @ A), magnitude, k=W.shape[0]))

    def rmatmul(self, matrix: np.ndarray) -> Affine:
        """``matrix @ self`` for a point ``(m, k)`` matrix over the second-to-last axis."""
        W = np.asarray(matrix, dtype=np.float64)
        A = np.abs(W)
        c = W @ self.c
        a = np.einsum("mk,...kpq->...mpq", W, self.a)
        magnitude = A @ np.abs(self.c) + A @ np.abs(self.a).sum(-1)
        return self._new(c, a, _grow(up(A @ self.r), magnitude, k=W.shape[1]))

    def sum(self, axis: int) -> Affine:
        axis = self._norm_axis(axis)
        k = self.c.shape[axis]
        c, a = self.c.sum(axis), self.a.sum(axis)
        magnitude = np.abs(self.c).sum(axis) + np.abs(self.a).sum(-1).sum(axis)
        return self._new(c, a, _grow(self.r.sum(axis), magnitude, k=k))

    # ----------------------------------------------------- mean-value maps
    def _map(self, value_at: Interval, slope: Interval) -> Affine:
        """``φ(self)`` from an enclosure of ``φ(c)`` and one of ``φ'`` over the range."""
        alpha, spread = slope.midrad()
        fc, fc_rad = value_at.midrad()
        a = self.a * alpha[..., None]
        r = np.abs(alpha) * self.r + spread * self.radius() + fc_rad
        return self._new(fc, a, _grow(r, np.abs(fc), np.abs(a).sum(-1), k=2))

    def tanh(self) -> Affine:
        t = self.to_interval().tanh()
        return self._map(Interval.point(self.c).tanh(), 1.0 - t.square())

    def exp(self) -> Affine:
        return self._map(Interval.point(self.c).exp(), self.to_interval().exp())

    def clip(self, lower: np.ndarray, upper: np.ndarray) -> Affine:
        box = self.to_interval()
        return self._map(
            Interval.point(self.c).clip(lower, upper), box.clip_derivative(lower, upper)
        )

    def clip_derivative(self, lower: np.ndarray, upper: np.ndarray) -> Interval:
        return self.to_interval().clip_derivative(lower, upper)

    def saturate(self, u_min, u_max, u_f, c1, c2) -> Affine:
        """``σ`` of `eq: saturation function`, with ``σ' = c2 (σ - u_min)(u_max - σ)/Δ``."""
        box = self.to_interval()
        s = box.saturate(u_min, u_max, u_f, c1, c2)
        slope = (s - u_min) * (u_max - s) * c2 / (u_max - u_min)
        return self._map(Interval.point(self.c).saturate(u_min, u_max, u_f, c1, c2), slope)
