"""The Hamiltonian vector field of the BVP (`eq: BVP`) as the collocation solver sees it
(:mod:`src.data.collocation`): its callables, and its Jacobian in block form, which makes the
Newton matrices cheap to build."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class HamiltonianBlocks:
    """``∂[ẋ; λ̇]/∂[x; λ] = [[A, -F Fᵀ], [-diag(d), -Aᵀ]]`` at ``N`` points.

    The form of the Hamiltonian system's Jacobian for a constant input matrix, an unbounded
    control and a diagonal ``H_xx`` (Burgers): ``A = f_x`` ``(N, n, n)``, ``F`` ``(n, r)``
    with ``F Fᵀ = f_u R⁻¹ f_uᵀ / 2``, ``d = diag H_xx`` ``(N, n)``. Products of two such
    Jacobians then cost two ``n³`` products instead of one ``(2n)³``.
    """

    A: np.ndarray
    F: np.ndarray
    d: np.ndarray

    def dense(self) -> np.ndarray:
        """The ``(N, 2n, 2n)`` matrix."""
        N, n, _ = self.A.shape
        out = np.empty((N, 2 * n, 2 * n))
        out[:, :n, :n] = self.A
        out[:, :n, n:] = -(self.F @ self.F.T)
        out[:, n:, :n] = 0.0
        idx = np.arange(n)
        out[:, n + idx, idx] = -self.d
        out[:, n:, n:] = -self.A.transpose(0, 2, 1)
        return out

    def affine_product(
        self, other: HamiltonianBlocks, a: np.ndarray, b: np.ndarray, c: np.ndarray
    ) -> np.ndarray:
        """``I + a·self + b·other + c·(self @ other)`` pointwise, dense ``(N, 2n, 2n)``;
        ``a, b, c`` have shape ``(N, 1, 1)``. Built block by block, never forming either
        Jacobian densely."""
        Am, dm, F = self.A, self.d, self.F
        A, d = other.A, other.d
        N, n, _ = A.shape
        r = F.shape[1]
        idx = np.arange(n)
        out = np.empty((N, 2 * n, 2 * n))
        # self @ other = [[Am, -G], [-Dm, -Amᵀ]] [[A, -G], [-D, -Aᵀ]], G = F Fᵀ, D = diag(d):
        #   [[Am A + G D, G Aᵀ - Am G], [Amᵀ D - Dm A, Dm G + Amᵀ Aᵀ]].
        # Each block is one batched product whose rank-r terms ride along as r extra columns,
        # so every block is written in a pass or two.
        # top left: (c Am + b I) A + c F (Fᵀ D) + a Am + I
        lhs = np.empty((N, n, n + r))
        np.multiply(Am, c, out=lhs[:, :, :n])
        lhs[:, idx, idx] += b[:, :, 0]
        np.multiply(F, c, out=lhs[:, :, n:])
        rhs = np.empty((N, n + r, n))
        rhs[:, :n] = A
        np.multiply(F.T[None], d[:, None, :], out=rhs[:, n:])
        tl = np.matmul(lhs, rhs, out=out[:, :n, :n])
        tl += a * Am
        tl[:, idx, idx] += 1.0
        # top right: c (G Aᵀ - Am G) - (a + b) G = [F, -(c Am F + (a + b) F)] [c (A F)ᵀ; Fᵀ]
        u = np.empty((N, n, 2 * r))
        u[:, :, :r] = F
        np.multiply(Am @ F, -c, out=u[:, :, r:])
        u[:, :, r:] -= (a + b) * F
        v = np.empty((N, 2 * r, n))
        np.multiply((A @ F).transpose(0, 2, 1), c, out=v[:, :r])
        v[:, r:] = F.T
        np.matmul(u, v, out=out[:, :n, n:])
        # bottom left: c (Amᵀ D - Dm A) - a Dm - b D
        bl = out[:, n:, :n]
        np.multiply(Am.transpose(0, 2, 1), c * d[:, None, :], out=bl)
        bl -= (c * dm[:, :, None]) * A
        bl[:, idx, idx] -= a[:, :, 0] * dm + b[:, :, 0] * d
        # bottom right, transposed: (c A - a I) Am + c G Dm - b A, plus I
        lhs[:, :, :n] = A
        lhs[:, :, :n] *= c
        lhs[:, idx, idx] -= a[:, :, 0]
        lhs[:, :, n:] = F
        rhs[:, :n] = Am
        np.multiply(F.T[None], (c[:, :, 0] * dm)[:, None, :], out=rhs[:, n:])
        br_t = np.matmul(lhs, rhs)
        br_t -= b * A
        out[:, n:, n:] = br_t.transpose(0, 2, 1)
        out[:, n + idx, n + idx] += 1.0
        return out

    def points(self, index: slice) -> HamiltonianBlocks:
        """The Jacobians at ``index`` of the points."""
        return HamiltonianBlocks(self.A[index], self.F, self.d[index])


#: f(y) -> (ẏ, L) for y of shape (N, 2n): the Hamiltonian vector field and the running cost.
VectorField = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]
#: J(y) -> ∂ẏ/∂y: dense, shape (N, 2n, 2n), or structured (:class:`HamiltonianBlocks`).
VectorFieldJacobian = Callable[[np.ndarray], "np.ndarray | HamiltonianBlocks"]
