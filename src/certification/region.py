"""A certified region of attraction: a sublevel set ``Ω_c = {W ≤ c}`` of ``W(x) = eᵀPe``,
``e = x - x_f``, on which ``Ẇ = ∇W·F < 0`` except at ``x_f``.

``Ω_c`` is then compact and forward invariant, and every trajectory from it tends to ``x_f``
(Lyapunov, LaSalle). Two arguments prove the decrease, both over the enclosures of
:mod:`src.certification.enclosure`, so for every point of a set, not for samples:

1. **The inner ellipsoid** ``E = {eᵀPe ≤ c}`` (:func:`inner_level`): ``F(x_f) = 0`` and, by
   the mean value theorem (Clarke's, for the clip), ``F(x) = J e`` with ``J`` in the affine
   form of ``∂F/∂x`` over ``E`` (:func:`ellipsoid_forms`); hence ``Ẇ = eᵀ(PJ + JᵀP)e < 0``
   for ``e ≠ 0`` if every matrix of the form of ``PJ + JᵀP`` is negative definite
   (:func:`form_negative_definite`, Weyl's inequality with the eigensolver's backward error
   added). The largest such ``c`` is found over a geometric grid. This is the whole
   certificate in high dimension (Burgers, 64 states).
2. **Branch and bound** (low dimension, :func:`certify_region`): the bounding box of
   ``{eᵀPe ≤ c_max}`` is split, boxes in the order of their least ``W``, until on each box
   ``Ẇ``'s upper bound is negative (:func:`lyapunov_derivative_bound`), the box lies in
   ``E``, or ``W`` exceeds the level already lost. A box that stays unproven at the finest
   ``resolution`` lowers the level to its least ``W``: the largest ``c`` is found in one pass,
   which bisection over ``c`` would find with many. Every point with ``W < c`` lies in a
   proven box or in ``E``.

A point whose enclosure of ``Ẇ`` is non-negative is a proven counterexample: its ``W`` bounds
the certifiable level from above (``Certificate.counterexample_level``), so the gap between the
two says how tight the certificate is.
"""

from __future__ import annotations

import heapq
import time
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from src.certification.affine import Affine
from src.certification.enclosure import ClosedLoopEnclosure
from src.certification.interval import Interval, gamma, up
from src.certification.lyapunov import LyapunovFunction, Quadratic

_EPS = float(np.finfo(np.float64).eps)


@dataclass(frozen=True)
class Certificate:
    """``Ω_c = {W ≤ level}`` is a proven region of attraction of ``x_f`` (``level = 0``:
    nothing is proven); ``W`` is :attr:`lyapunov`, its inner ellipsoid's matrix ``P``.

    ``inner_level``: the level the inner ellipsoid proves alone; ``counterexample_level``: ``W`` at
    the best proven counterexample found (``inf``: none); ``boxes``: boxes bounded;
    ``complete``: the branch and bound ran out of boxes (not out of its budget)."""

    lyapunov: LyapunovFunction
    level: float
    inner_level: float
    counterexample_level: float
    boxes: int
    complete: bool
    seconds: float

    @property
    def P(self) -> np.ndarray:
        return self.lyapunov.P

    def contains(self, x: np.ndarray) -> np.ndarray:
        """Whether each state lies in ``Ω_c`` (floating point, for cross-checks)."""
        return self.lyapunov.value(x) <= self.level


def ellipsoid_halfwidths(P: np.ndarray) -> np.ndarray:
    """``s`` with ``{eᵀPe ≤ c} ⊂ {|e_i| ≤ √c s_i}``: ``s_i = √(P⁻¹)_ii``, rounded up by a margin
    far above the inverse's error."""
    return np.sqrt(np.diag(np.linalg.inv(P))) * (1.0 + 1e-9)


def check_lyapunov_matrix(P: np.ndarray) -> np.ndarray:
    """``P`` symmetrised, after checking it is positive definite with a margin."""
    P = np.asarray(P, dtype=np.float64)
    P = 0.5 * (P + P.T)
    eig = np.linalg.eigvalsh(P)
    if not eig[0] > 64 * P.shape[0] * _EPS * np.abs(eig).max():
        raise ValueError("the Lyapunov matrix is not positive definite")
    return P


def lyapunov_matrix(
    A_cl: np.ndarray, P_lqr: np.ndarray, Q: np.ndarray, choice: str = "auto"
) -> tuple[np.ndarray, str]:
    """``P`` of ``W = eᵀPe`` and which it is: ``lqr`` (LQR's ``P``), ``closed_loop`` (the
    solution of ``A_clᵀP + PA_cl = -Q`` for the model's own linearisation ``A_cl`` at ``x_f``),
    or ``auto``: LQR's where it is a Lyapunov matrix of ``A_cl`` (``A_clᵀP + PA_cl ≺ 0``), else
    the closed loop's."""
    if choice not in ("auto", "lqr", "closed_loop"):
        raise ValueError(f"unknown Lyapunov matrix {choice!r}: auto, lqr or closed_loop")
    P_lqr = 0.5 * (P_lqr + P_lqr.T)
    if choice == "lqr" or (
        choice == "auto" and np.linalg.eigvalsh(A_cl.T @ P_lqr + P_lqr @ A_cl)[-1] < 0
    ):
        return P_lqr, "lqr"
    P = scipy.linalg.solve_continuous_lyapunov(A_cl.T, -Q)
    return 0.5 * (P + P.T), "closed_loop"


def quadratic_bounds(P: np.ndarray, x_f: np.ndarray, box: Interval) -> Interval:
    """``W = eᵀPe`` over boxes ``(N, n)``: the interval product, its lower end raised to
    ``λ_min(P)·dist(x_f, box)²`` where that is larger."""
    e = box - x_f
    W = (e.matmul(P) * e).sum(-1)
    gap = np.maximum(np.maximum(box.lo - x_f, x_f - box.hi), 0.0)
    eig = np.linalg.eigvalsh(P)
    smallest = max(eig[0] - 32 * P.shape[0] * _EPS * eig[-1], 0.0)
    floor = smallest * np.sum(gap * gap, axis=1) * (1.0 - 1e-12)
    return Interval(np.maximum(W.lo, np.minimum(floor, W.hi)), W.hi)


def lyapunov_derivative(P: np.ndarray, x_f: np.ndarray, box, field):
    """``Ẇ = 2 eᵀ P F`` from an enclosure of ``F`` over the boxes."""
    return ((box - x_f).matmul(2.0 * P) * field).sum(-1)


def lyapunov_derivative_bound(
    enclosure: ClosedLoopEnclosure, P: np.ndarray, box: Interval
) -> tuple[np.ndarray, Interval]:
    """Upper bounds of ``Ẇ`` over boxes ``(N, n)``: the lesser of the natural enclosure and
    the mean-value form ``Ẇ(m) + [∇Ẇ]·(x - m)``, ``∇Ẇ = 2PF + 2(∂F/∂x)ᵀPe``; and the
    enclosure of ``Ẇ`` at each box's midpoint ``m`` (its lower end ≥ 0: a counterexample)."""
    x_f = enclosure.x_f
    form = Affine.from_box(box)
    F, J = enclosure.field_and_jacobian(form)
    natural = lyapunov_derivative(P, x_f, form, F).to_interval()
    F, J = F.to_interval(), J.to_interval()
    m = Interval.point(box.mid)
    at_mid = lyapunov_derivative(P, x_f, m, enclosure.field(m))
    Pe = (box - x_f).matmul(2.0 * P)
    gradient = F.matmul(2.0 * P) + (J * Pe[:, :, None]).sum(1)
    mean_value = at_mid + (gradient * (box - m.lo)).sum(-1)
    return np.minimum(natural.hi, mean_value.hi), at_mid


def form_negative_definite(P: np.ndarray, jacobian: Affine) -> np.ndarray:
    """Whether every ``PJ + JᵀP`` with ``J`` in each affine form ``(N, n, n)`` is negative
    definite: ``S(ε) = S₀ + Σ_q ε_q S_q + R`` with ``|R| ≤ r``, so
    ``λ_max(S) ≤ λ_max(S₀) + ‖(‖S_q‖₂)_q‖ + ‖r‖₂`` (the dual norm of the symbols' set:
    Euclidean over the ball, the sum over the cube), each spectral norm with the eigensolver's
    backward error added (Weyl's inequality)."""
    PJ = jacobian.rmatmul(P)
    S = PJ + PJ.swapaxes(1, 2)
    n = P.shape[0]

    def symmetric(m: np.ndarray, axes: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
        t = np.swapaxes(m, *axes)
        return 0.5 * (m + t), 0.5 * np.abs(m - t)

    c, c_asym = symmetric(S.c, (1, 2))
    a, a_asym = symmetric(S.a, (1, 2))
    a = np.moveaxis(a, -1, 1)  # (N, Q, n, n)

    def spectral(m: np.ndarray) -> np.ndarray:
        frobenius = np.sqrt(np.sum(m * m, axis=(-2, -1)))
        with np.errstate(invalid="ignore"):
            largest = np.abs(np.linalg.eigvalsh(m)).max(-1) if m.size else frobenius
        return up(largest + 32 * n * _EPS * frobenius)

    finite = np.isfinite(c).all((1, 2)) & np.isfinite(a).all((1, 2, 3))
    finite &= np.isfinite(S.r).all((1, 2))
    out = np.zeros(len(c), dtype=bool)
    if not finite.any():
        return out
    c, a, a_asym, c_asym, r = c[finite], a[finite], a_asym[finite], c_asym[finite], S.r[finite]
    norms = spectral(a)
    linear = np.sqrt(np.sum(norms * norms, axis=1)) if jacobian.ball else norms.sum(axis=1)
    spread = np.sqrt(np.sum(a_asym * a_asym, -1)) if jacobian.ball else a_asym.sum(-1)
    rest = r + c_asym + spread
    rest_norm = np.minimum(rest.sum(axis=2).max(axis=1), np.sqrt(np.sum(rest * rest, axis=(1, 2))))
    frobenius = np.sqrt(np.sum(c * c, axis=(1, 2)))
    largest = np.linalg.eigvalsh(c)[:, -1] + 32 * n * _EPS * frobenius
    total = (largest + (linear + rest_norm) * (1.0 + 2 * gamma(n * n))) * (1.0 + 8 * _EPS)
    out[finite] = total < 0
    return out


#: The relative margin by which an inner ellipsoid's parametrisation is enlarged, so that it
#: contains the ellipsoid despite the rounding of ``L⁻ᵀ``.
_ELLIPSOID_MARGIN = 1e-6


def ellipsoid_forms(P: np.ndarray, x_f: np.ndarray, levels: np.ndarray) -> Affine:
    """Affine forms ``x_f + T z``, ``|z|₂ ≤ 1``, each containing ``{eᵀPe ≤ level}``:
    ``T = √level (1 + δ) L⁻ᵀ`` with ``P = LLᵀ``, checked by ``σ_min(LᵀT) ≥ √level``."""
    L = np.linalg.cholesky(P)
    T = scipy.linalg.solve_triangular(L.T, np.eye(P.shape[0]), lower=False)
    T *= 1.0 + _ELLIPSOID_MARGIN
    if not np.linalg.svd(L.T @ T, compute_uv=False).min() >= 1.0 + _ELLIPSOID_MARGIN / 2:
        raise ValueError("the Lyapunov matrix is too ill-conditioned for its ellipsoids")
    roots = np.sqrt(np.asarray(levels, dtype=np.float64)) * (1.0 + 4 * _EPS)
    centres = np.broadcast_to(x_f, (len(roots), x_f.size))
    return Affine.ellipsoid(centres, roots[:, None, None] * T)


def inner_level(
    enclosure: ClosedLoopEnclosure,
    P: np.ndarray,
    level_max: float,
    grid: int = 32,
    chunk: int = 8,
) -> float:
    """The largest level of a geometric grid in ``(0, level_max]`` whose ellipsoid passes
    :func:`form_negative_definite` over its affine form (0: none does), refined twice."""
    x_f = enclosure.x_f
    best = 0.0
    lo_exp, hi_exp = -28.0, 0.0
    for _ in range(3):
        levels = level_max * np.logspace(lo_exp, hi_exp, grid)
        ok = np.zeros(grid, dtype=bool)
        for start in range(0, grid, chunk):
            forms = ellipsoid_forms(P, x_f, levels[start : start + chunk])
            _, J = enclosure.field_and_jacobian(forms)
            ok[start : start + chunk] = form_negative_definite(P, J)
        if not ok.any():
            return best
        k = int(np.nonzero(ok)[0].max())
        best = max(best, float(levels[k]))
        if k == grid - 1:
            return best
        step = (hi_exp - lo_exp) / (grid - 1)
        lo_exp, hi_exp = lo_exp + k * step, lo_exp + (k + 1) * step
    return best


def certify_region(
    enclosure: ClosedLoopEnclosure,
    P: np.ndarray,
    level_max: float,
    lyapunov: LyapunovFunction | None = None,
    branch: bool = True,
    resolution: float = 1e-3,
    max_boxes: int = 2_000_000,
    batch: int = 4096,
) -> Certificate:
    """The largest ``c`` for which ``Ω_c = {x ∈ D : W(x) ≤ c}`` is proven a region of
    attraction, ``D`` the bounding box of ``{eᵀPe ≤ level_max}``.

    The inner ellipsoid ``E = {eᵀPe ≤ c_in}`` is proven first (:func:`inner_level`). For
    ``W = eᵀPe`` that is the certificate without ``branch``. Otherwise the branch and bound
    proves ``Ẇ < 0`` on ``Ω_c ∖ E``; a box that reaches ``∂D`` counts as unproven (so
    ``W > c`` on ``∂D``: ``Ω_c`` is compact), and ``E ⊂ Ω_c`` is checked at the end. Then a
    trajectory from ``Ω_c`` stays in it, reaches ``E`` in finite time (``Ẇ`` is bounded away
    from 0 on the compact ``Ω_c ∖ int E``) and converges.

    Parameters
    ----------
    enclosure
        The closed loop's enclosures.
    P
        The inner ellipsoid's matrix (checked positive definite, symmetrised).
    level_max
        ``D``'s level: the boxes cover ``{eᵀPe ≤ level_max}``.
    lyapunov
        ``W`` (:mod:`src.certification.lyapunov`); ``None``: ``eᵀPe``, at most ``level_max``.
    branch
        Run the branch and bound (exponential in the dimension: for a few states only).
    resolution
        The finest box's width, as a fraction of the bounding box of the ``eᵀPe`` sublevel set
        through the box (at least the inner ellipsoid's).
    max_boxes
        The branch and bound's budget of boxes; once spent, the level is the least ``W`` of
        the boxes still open.
    batch
        Boxes bounded at once.
    """
    start = time.process_time()
    P = check_lyapunov_matrix(P)
    W_fn = lyapunov if lyapunov is not None else Quadratic(P, enclosure.x_f)
    quadratic = isinstance(W_fn, Quadratic)
    inner = inner_level(enclosure, P, level_max)
    if not branch or inner == 0.0:
        level = inner if quadratic else 0.0
        return Certificate(W_fn, level, inner, np.inf, 0, not branch, time.process_time() - start)
    search = _BoxSearch(enclosure, W_fn, P, inner, level_max, resolution)
    level = level_max if quadratic else np.inf
    counterexample, boxes, count = np.inf, 0, 0
    heap = [(0.0, 0, search.domain.lo[0], search.domain.hi[0])]
    while heap:
        if boxes >= max_boxes:
            level = min(level, heap[0][0])
            break
        chunk = [heapq.heappop(heap) for _ in range(min(batch, len(heap)))]
        chunk = [item for item in chunk if item[0] < level]
        if not chunk:
            continue
        box = Interval(np.stack([c[2] for c in chunk]), np.stack([c[3] for c in chunk]))
        boxes += len(chunk)
        open_, finest, W, worst = search.examine(box)
        counterexample = min(counterexample, worst)
        stuck = open_ & finest
        if stuck.any():
            level = min(level, float(W[stuck].min()))
        split = np.nonzero(open_ & ~finest)[0]
        if split.size:
            parts = _halves(Interval(box.lo[split], box.hi[split]), search.scale)
            w = search.least_W(parts)
            for k in np.nonzero(w < level)[0]:
                count += 1
                heapq.heappush(heap, (float(w[k]), count, parts.lo[k], parts.hi[k]))
    level = float(np.nextafter(level, 0.0)) if np.isfinite(level) else 0.0
    if not quadratic and search.inner_cap() > level:
        level = 0.0  # E ⊂ Ω_c fails: W's largest value over E exceeds the level
    seconds = time.process_time() - start
    return Certificate(W_fn, level, inner, counterexample, boxes, not heap, seconds)


class _BoxSearch:
    """The bounds :func:`certify_region`'s branch and bound takes of a batch of boxes: ``D``
    (``domain``), the units boxes are split in (``scale``: ``E``'s half-widths), and per box
    whether it stays open, is at the finest width, and its least ``W``."""

    def __init__(
        self,
        enclosure: ClosedLoopEnclosure,
        W: LyapunovFunction,
        P: np.ndarray,
        inner: float,
        level_max: float,
        resolution: float,
    ) -> None:
        self.enclosure, self.W, self.P, self.inner = enclosure, W, P, inner
        self.x_f, self.resolution = enclosure.x_f, resolution
        self.quadratic = isinstance(W, Quadratic)
        self.scale = ellipsoid_halfwidths(P)
        self.domain = Interval.around(self.x_f[None], (np.sqrt(level_max) * self.scale)[None])

    def least_W(self, box: Interval) -> np.ndarray:
        """A lower bound of ``W`` over each box (``W ≥ 0``)."""
        if self.quadratic:
            return quadratic_bounds(self.P, self.x_f, box).lo
        return np.maximum(self.W.bounds(Affine.from_box(box)).lo, 0.0)

    def examine(self, box: Interval) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        """Per box: still open (``Ẇ < 0`` unproven, outside ``E``; for a non-quadratic ``W``,
        also any box touching ``∂D``), at the finest width, its least ``W``; and the least
        ``W`` of the proven counterexamples among the midpoints (``inf``: none)."""
        form = Affine.from_box(box)
        q = quadratic_bounds(self.P, self.x_f, box)
        W = q.lo if self.quadratic else np.maximum(self.W.bounds(form).lo, 0.0)
        inside = q.hi < self.inner  # in the inner ellipsoid, proven already
        edge = np.any((box.lo <= self.domain.lo) | (box.hi >= self.domain.hi), axis=1)
        bound, at_mid = _decrease_bound(self.enclosure, self.W, box, form)
        bad = (at_mid.lo >= 0) & np.any(box.mid != self.x_f, axis=1)
        worst = float(self.W.bounds(Interval.point(box.mid[bad])).hi.min()) if bad.any() else np.inf
        open_ = ~inside & (~(bound < 0) | (edge & (not self.quadratic)))
        # the finest width is relative to the distance from x_f (√(eᵀPe), in the units of s),
        # so that the boxes around the inner ellipsoid can be as fine as it is small
        reach = np.sqrt(np.maximum(q.lo, self.inner))[:, None] * self.scale
        finest = np.all(box.width() <= self.resolution * 2.0 * reach, axis=1)
        return open_, finest, W, worst

    def inner_cap(self) -> float:
        """An upper bound of ``W`` over the inner ellipsoid ``E``."""
        forms = ellipsoid_forms(self.P, self.x_f, np.array([self.inner]))
        return float(self.W.bounds(forms).hi[0])


def _halves(box: Interval, scale: np.ndarray) -> Interval:
    """Each box cut in two across its widest side (in the units of ``scale``): the left
    halves, then the right ones."""
    lo, hi = box.lo, box.hi
    rows = np.arange(len(lo))
    j = np.argmax((hi - lo) / scale, axis=1)
    cut = 0.5 * (lo[rows, j] + hi[rows, j])
    left_hi, right_lo = hi.copy(), lo.copy()
    left_hi[rows, j], right_lo[rows, j] = cut, cut
    return Interval(np.concatenate([lo, right_lo]), np.concatenate([left_hi, hi]))


def _decrease_bound(
    enclosure: ClosedLoopEnclosure, W: LyapunovFunction, box: Interval, form: Affine
) -> tuple[np.ndarray, Interval]:
    """Upper bounds of (a positive multiple of) ``Ẇ`` over the boxes, and its enclosure at their
    midpoints (whose lower end ≥ 0 makes a counterexample): for a quadratic ``W`` the lesser of
    its affine enclosure and the mean-value form (:func:`lyapunov_derivative_bound`)."""
    if isinstance(W, Quadratic):
        return lyapunov_derivative_bound(enclosure, W.P, box)
    F = enclosure.field(form)
    m = Interval.point(box.mid)
    return W.decrease(form, F).hi, W.decrease(m, enclosure.field(m))
