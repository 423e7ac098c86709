"""Interval arithmetic with outward rounding, batched over boxes, in numpy float64.

An :class:`Interval` is a pair of arrays ``lo ≤ hi`` of one shape; every operation returns an
interval that contains the exact result for every choice of the operands in theirs. numpy
rounds to nearest and has no directed rounding, so each result is moved outward afterwards:

- ``+``, ``-``, ``*`` of scalars and ``/`` by a point are correctly rounded (error ≤ ½ ulp):
  one :func:`numpy.nextafter` step outward covers it;
- a product with a point matrix is formed in midpoint–radius form (Rump 1999) with the a priori
  bound ``|fl(Σ aᵢbᵢ) - Σ aᵢbᵢ| ≤ γ_k Σ|aᵢbᵢ|``, ``γ_k = k u / (1 - k u)``, valid for any
  summation order (BLAS blocking and FMA included), plus ``k`` times the smallest subnormal
  for underflow;
- ``tanh`` and ``exp`` are monotone: their values at the ends, widened by :data:`LIBM_ULPS`
  units in the last place (libm and numpy's SIMD kernels are accurate to 4 ulp).

Nothing here is a library's: the verifiers that would carry it (auto_LiRPA's PyPI release
needs torch < 1.13; dReal's wheel lacks its ``libibex``) do not install beside torch 2.13, and
the closed loops certified here need only these few operations.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Units in the last place by which the values of ``tanh`` and ``exp`` are widened.
LIBM_ULPS = 8
_UNIT = np.finfo(np.float64).eps / 2  # unit roundoff u
_TINY = float(np.finfo(np.float64).smallest_subnormal)


def down(a: np.ndarray) -> np.ndarray:
    """The next float below ``a``."""
    return np.nextafter(a, -np.inf)


def up(a: np.ndarray) -> np.ndarray:
    """The next float above ``a``."""
    return np.nextafter(a, np.inf)


def gamma(k: int) -> float:
    """``γ_k = k u / (1 - k u)`` rounded up: the relative error bound of a ``k``-term sum."""
    ku = (k + 1) * _UNIT  # one more term than summed: the products' own rounding
    return float(up(np.float64(ku / (1.0 - ku)) * (1.0 + 4 * _UNIT)))


def _widen(lo: np.ndarray, hi: np.ndarray, ulps: int) -> tuple[np.ndarray, np.ndarray]:
    """``[lo, hi]`` widened by ``ulps`` units in the last place of each end (and a subnormal)."""
    with np.errstate(invalid="ignore"):
        return (
            np.where(np.isfinite(lo), lo - ulps * np.spacing(np.abs(lo)) - _TINY, lo),
            np.where(np.isfinite(hi), hi + ulps * np.spacing(np.abs(hi)) + _TINY, hi),
        )


@dataclass(frozen=True)
class Interval:
    """Boxes ``[lo, hi]`` of one shape (a batch of intervals, elementwise)."""

    lo: np.ndarray
    hi: np.ndarray

    #: numpy arrays defer to the interval's reflected operators (``a - box``)
    __array_ufunc__ = None

    def __post_init__(self) -> None:
        lo, hi = np.asarray(self.lo, dtype=np.float64), np.asarray(self.hi, dtype=np.float64)
        if lo.shape != hi.shape:
            raise ValueError(f"interval ends of shapes {lo.shape} and {hi.shape}")
        # a NaN end comes of inf - inf or 0·inf after an overflow: the whole line encloses it
        lo, hi = np.where(np.isnan(lo), -np.inf, lo), np.where(np.isnan(hi), np.inf, hi)
        if np.any(~(lo <= hi)):
            raise ValueError("an interval's lower end exceeds its upper end")
        object.__setattr__(self, "lo", lo)
        object.__setattr__(self, "hi", hi)

    # --------------------------------------------------------------- construction
    @classmethod
    def point(cls, a: np.ndarray) -> Interval:
        """The degenerate interval ``[a, a]``."""
        a = np.asarray(a, dtype=np.float64)
        return cls(a, a.copy())

    @classmethod
    def around(cls, center: np.ndarray, radius: np.ndarray) -> Interval:
        """``[center - radius, center + radius]``, rounded outward."""
        center, radius = np.asarray(center, float), np.asarray(radius, float)
        return cls(down(center - radius), up(center + radius))

    @property
    def shape(self) -> tuple[int, ...]:
        return self.lo.shape

    @property
    def mid(self) -> np.ndarray:
        """A midpoint (rounded; :meth:`midrad` says by how much the radius covers it)."""
        return 0.5 * self.lo + 0.5 * self.hi

    def midrad(self) -> tuple[np.ndarray, np.ndarray]:
        """``(c, r)`` with ``[lo, hi] ⊆ [c - r, c + r]`` exactly."""
        c = self.mid
        return c, up(np.maximum(up(self.hi - c), up(c - self.lo)))

    def to_interval(self) -> Interval:
        return self

    def width(self) -> np.ndarray:
        return up(self.hi - self.lo)

    def contains(self, a: np.ndarray) -> np.ndarray:
        """Whether each ``a`` lies in its interval."""
        return (self.lo <= a) & (a <= self.hi)

    def __getitem__(self, index) -> Interval:
        return Interval(self.lo[index], self.hi[index])

    def reshape(self, *shape: int) -> Interval:
        return Interval(self.lo.reshape(*shape), self.hi.reshape(*shape))

    def swapaxes(self, a: int, b: int) -> Interval:
        return Interval(np.swapaxes(self.lo, a, b), np.swapaxes(self.hi, a, b))

    @staticmethod
    def stack(parts: list[Interval], axis: int = 0) -> Interval:
        return Interval(
            np.stack([p.lo for p in parts], axis=axis), np.stack([p.hi for p in parts], axis=axis)
        )

    # ------------------------------------------------------------- arithmetic
    def __neg__(self) -> Interval:
        return Interval(-self.hi, -self.lo)

    def __add__(self, other: Interval | np.ndarray | float) -> Interval:
        if _is_form(other):
            return NotImplemented
        o = _as_interval(other)
        return Interval(down(self.lo + o.lo), up(self.hi + o.hi))

    __radd__ = __add__

    def __sub__(self, other: Interval | np.ndarray | float) -> Interval:
        if _is_form(other):
            return NotImplemented
        o = _as_interval(other)
        return Interval(down(self.lo - o.hi), up(self.hi - o.lo))

    def __rsub__(self, other: np.ndarray | float) -> Interval:
        return _as_interval(other) - self

    def __mul__(self, other: Interval | np.ndarray | float) -> Interval:
        if _is_form(other):
            return NotImplemented
        o = _as_interval(other)
        products = np.stack(
            np.broadcast_arrays(self.lo * o.lo, self.lo * o.hi, self.hi * o.lo, self.hi * o.hi)
        )
        return Interval(down(products.min(axis=0)), up(products.max(axis=0)))

    __rmul__ = __mul__

    def __truediv__(self, other: np.ndarray | float) -> Interval:
        """Division by a positive point (all the enclosures need)."""
        d = np.asarray(other, dtype=np.float64)
        if np.any(~(d > 0)):
            raise ValueError("an interval is divided by positive points only")
        return Interval(down(self.lo / d), up(self.hi / d))

    def reciprocal(self) -> Interval:
        """``1 / ·`` of positive intervals."""
        if np.any(~(self.lo > 0)):
            raise ValueError("a reciprocal is taken of positive intervals only")
        return Interval(down(1.0 / self.hi), up(1.0 / self.lo))

    def square(self) -> Interval:
        """``{a² : a ∈ [lo, hi]}`` (tighter than ``self * self``)."""
        lo2, hi2 = self.lo * self.lo, self.hi * self.hi
        straddles = (self.lo <= 0) & (self.hi >= 0)
        low = np.where(straddles, 0.0, down(np.minimum(lo2, hi2)))
        return Interval(np.maximum(low, 0.0), up(np.maximum(lo2, hi2)))

    def matmul(self, matrix: np.ndarray) -> Interval:
        """``self @ matrix`` for a point ``matrix`` ``(k, m)``: the last axis is summed."""
        return _product(self, np.asarray(matrix, dtype=np.float64), left=False)

    def rmatmul(self, matrix: np.ndarray) -> Interval:
        """``matrix @ self`` for a point ``matrix`` ``(m, k)``: the second-to-last axis is
        summed (``self`` is a batch of matrices ``(..., k, p)``)."""
        return _product(self, np.asarray(matrix, dtype=np.float64), left=True)

    def sum(self, axis: int) -> Interval:
        """The sum over ``axis``."""
        k = self.lo.shape[axis]
        ones = np.ones((k, 1))
        moved = Interval(np.moveaxis(self.lo, axis, -1), np.moveaxis(self.hi, axis, -1))
        return moved.matmul(ones)[..., 0]

    # --------------------------------------------------------- monotone maps
    def tanh(self) -> Interval:
        lo, hi = _widen(np.tanh(self.lo), np.tanh(self.hi), LIBM_ULPS)
        return Interval(np.maximum(lo, -1.0), np.minimum(hi, 1.0))

    def exp(self) -> Interval:
        lo, hi = _widen(np.exp(self.lo), np.exp(self.hi), LIBM_ULPS)
        return Interval(np.maximum(lo, 0.0), hi)

    def clip(self, lower: np.ndarray, upper: np.ndarray) -> Interval:
        """``min(max(·, lower), upper)``, exact (no rounding)."""
        return Interval(np.clip(self.lo, lower, upper), np.clip(self.hi, lower, upper))

    def saturate(self, u_min, u_max, u_f, c1, c2) -> Interval:
        """``σ(v) = u_min + (u_max - u_min) / (1 + c1 exp(-c2 (v - u_f)))`` (`eq: saturation
        function`), with the constants as the model holds them."""
        denominator = ((self - u_f) * -c2).exp() * c1 + 1.0
        return denominator.reciprocal() * (u_max - u_min) + u_min

    def clip_derivative(self, lower: np.ndarray, upper: np.ndarray) -> Interval:
        """The generalised derivative of :meth:`clip` over each interval (Clarke): 1 strictly
        inside the bounds, 0 strictly outside, ``[0, 1]`` where the interval reaches a bound —
        what a mean-value argument over a clipped map needs."""
        inside = (self.lo > lower) & (self.hi < upper)
        outside = (self.hi < lower) | (self.lo > upper)
        lo = np.where(inside, 1.0, 0.0)
        hi = np.where(outside, 0.0, 1.0)
        return Interval(lo, hi)


def _is_form(a) -> bool:
    """Whether ``a`` is a richer enclosure (an affine form), which then does the operation."""
    return hasattr(a, "to_interval") and not isinstance(a, Interval)


def _as_interval(a: Interval | np.ndarray | float) -> Interval:
    return a if isinstance(a, Interval) else Interval.point(a)


def _product(x: Interval, matrix: np.ndarray, left: bool) -> Interval:
    """``x @ matrix`` (``left=False``) or ``matrix @ x``, in midpoint–radius form with the
    a priori rounding bound of the module's docstring."""
    c, r = x.midrad()
    A = np.abs(matrix)
    if left:
        k = matrix.shape[1]
        center, spread, magnitude = matrix @ c, A @ r, A @ np.abs(c)
    else:
        k = matrix.shape[0]
        center, spread, magnitude = c @ matrix, r @ A, np.abs(c) @ A
    g = gamma(k)
    # spread and magnitude are sums of non-negative terms: (1 + γ) bounds their own rounding
    radius = up(up(spread * (1.0 + 2 * g)) + up(magnitude * (g * (1.0 + 2 * g))) + k * _TINY)
    return Interval(down(center - radius), up(center + radius))
