"""A batched Radau IIA integrator (order 5): many independent stiff ODEs advanced together.

The Monte Carlo tests integrate one closed loop from a hundred initial conditions, and the
Burgers closed loop is stiff (``νD₂``, eigenvalues down to about ``-1.7e4``). Integrating them
one at a time spends nearly all its time in per-call overhead: a network evaluated on one
point, a 65 × 65 factorisation, Python bookkeeping. Here every trajectory keeps its own time,
step size, Jacobian and factorisations, exactly as a scalar Radau code would, but each sweep
advances *all* active trajectories by one step attempt: the right-hand side is evaluated once
on every stage of every trajectory (one batched network call), the Newton systems are solved
by batched LU (torch), and the step-size logic is vectorised with masks.

The method is the 3-stage Radau IIA collocation (order 5, stiffly accurate, L-stable) with the
simplified Newton iteration in the eigenbasis of ``A⁻¹`` (one real and one complex linear
system per iteration), the embedded order-3 error estimate filtered by ``(I - hγ₀J)⁻¹``,
Gustafsson's step-size predictor and Jacobian reuse while Newton converges fast (Hairer &
Wanner, *Solving ODEs II*, IV.8). The tableau is derived from the collocation nodes, not
tabulated (:mod:`src.simulation.radau_tableau`); the per-trajectory arrays are a
:class:`~src.simulation.radau_state.RadauState`.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch

from src.simulation.radau_state import RadauState
from src.simulation.radau_tableau import TABLEAU, rms

#: Batched right-hand side ``(t (A,), y (A, d)) -> (A, d)`` and Jacobian ``-> (A, d, d)``.
BatchedFunction = Callable[[np.ndarray, np.ndarray], np.ndarray]

NEWTON_MAXITER = 6
MIN_FACTOR = 0.2
MAX_FACTOR = 10.0


class BatchedRadau:
    """Integrate ``y' = fun(t, y)`` for a batch of initial values, each with its own steps.

    Parameters
    ----------
    fun, jac
        Batched right-hand side and its Jacobian (see :data:`BatchedFunction`); they are
        called on the active trajectories only.
    t0, y0
        Common start time and the initial values ``(B, d)``.
    t_bound
        Final time; no step goes past it.
    rtol, atol
        Error tolerances per component (scipy's meaning: ``atol + rtol·|y|``, RMS norm).
    first_step
        Initial step; by default chosen from ``f(t0, y0)`` as scipy does.
    even_steps
        Cover what is left to ``t_bound`` in equal steps no longer than the step-size
        control's proposal (a sampled-data loop: every interval then takes the same steps and
        reuses their factorisations), instead of cutting the last step short.

    After each :meth:`step`, :attr:`state` (a :class:`RadauState`) holds the active
    trajectories: ``state.t``, ``state.y``, ``state.f`` their current points, ``state.index``
    their positions in the original batch; :meth:`dense` interpolates inside the last
    accepted step. :meth:`remove` drops finished trajectories.
    """

    def __init__(
        self,
        fun: BatchedFunction,
        jac: BatchedFunction,
        t0: float,
        y0: np.ndarray,
        t_bound: float,
        rtol: float = 1e-8,
        atol: float = 1e-10,
        first_step: float | None = None,
        max_steps: int = 100_000,
        even_steps: bool = False,
    ) -> None:
        if not 100 * np.finfo(float).eps <= rtol < 1 or atol <= 0:
            raise ValueError(f"bad tolerances rtol={rtol}, atol={atol}")
        self.fun, self.jac = fun, jac
        self.rtol, self.atol, self.t_bound = float(rtol), float(atol), float(t_bound)
        self.t_start = float(t0)
        self.max_steps = int(max_steps)
        self.even_steps = bool(even_steps)
        self.newton_tol = max(10 * np.finfo(float).eps / rtol, min(0.03, rtol**0.5))
        y0 = np.array(y0, dtype=np.float64, ndmin=2)
        B, d = y0.shape
        t = np.full(B, float(t0))
        f = fun(t, y0)
        self.state = RadauState(
            index=np.arange(B),
            t=t,
            y=y0,
            f=f,
            h=np.full(B, float(first_step)) if first_step else self._initial_step(t, y0, f),
            h_old=np.full(B, np.nan),
            err_old=np.full(B, np.nan),
            J=jac(t, y0),
            jac_current=np.ones(B, dtype=bool),
            lu_h=np.full(B, np.nan),
            lu_real=torch.empty((B, d, d), dtype=torch.float64),
            piv_real=torch.empty((B, d), dtype=torch.int32),
            lu_complex=torch.empty((B, d, d), dtype=torch.complex128),
            piv_complex=torch.empty((B, d), dtype=torch.int32),
            rejected=np.zeros(B, dtype=bool),
            n_steps=np.zeros(B, dtype=np.int64),
            n_rejected=np.zeros(B, dtype=np.int64),
            has_step=np.zeros(B, dtype=bool),
            t_old=t.copy(),
            h_step=np.zeros(B),
            y_old=y0.copy(),
            Z=np.zeros((B, 3, d)),
        )

    # ------------------------------------------------------------------ bookkeeping
    @property
    def n_active(self) -> int:
        return int(self.state.index.size)

    def remove(self, drop: np.ndarray) -> None:
        """Stop integrating the trajectories where ``drop`` (shape ``(A,)``) is true."""
        keep = ~np.asarray(drop, dtype=bool)
        if not keep.all():
            self.state = self.state.take(keep)

    def take_out(self, rows: np.ndarray) -> RadauState:
        """Remove the trajectories where ``rows`` is true and return their state, to be put
        back (:meth:`put_back`) once the others have caught up with them."""
        rows = np.asarray(rows, dtype=bool)
        if rows.all():  # all of them (a sampled-data interval's usual end): no copy
            out, self.state = self.state, self.state.take(~rows)
            return out
        out = self.state.take(rows)
        if rows.any():
            self.state = self.state.take(~rows)
        return out

    def put_back(self, parked: list[RadauState]) -> None:
        """Return trajectories taken out by :meth:`take_out` to the active ones."""
        states = [s for s in (self.state, *parked) if s.index.size]
        if len(states) == 1:  # nothing to join (every trajectory was parked at once)
            self.state = states[0]
        elif states:
            self.state = RadauState.concatenate(states)

    def restart(self, t_bound: float, y: np.ndarray | None = None) -> None:
        """Go on to a later ``t_bound`` from the current points, replaced by ``y`` (rows in
        :attr:`state` order) where the solution jumps (a sampled-data input changing).

        Step sizes, Jacobians and factorisations are kept: the simplified Newton iteration
        only needs an approximate Jacobian (a slow one refreshes it), and an unchanged step
        reuses its factorisations. A jump invalidates the Newton predictor and the dense
        output of the last step, and ``f`` is evaluated afresh there.
        """
        t_start = float(np.max(self.state.t, initial=-np.inf))
        if t_bound <= t_start:
            raise ValueError(f"t_bound {t_bound} is not after the trajectories' times")
        self.t_start, self.t_bound = t_start, float(t_bound)
        if y is not None:
            st = self.state
            st.y = np.array(y, dtype=np.float64)
            st.f = self.fun(st.t, st.y)
            st.has_step[:] = False
            st.jac_current[:] = False

    def reached(self, accepted: np.ndarray) -> np.ndarray:
        """The ``accepted`` trajectories whose step ended at ``t_bound``; with equal steps, up
        to round-off (an equal step reused may end a hair before it)."""
        end = self.t_bound
        if self.even_steps:
            end = self.t_bound - 1e-9 * (self.t_bound - self.t_start)
        return accepted & (self.state.t >= end)

    def _initial_step(self, t: np.ndarray, y: np.ndarray, f: np.ndarray) -> np.ndarray:
        """Hairer's first step: ``0.01·‖y‖/‖f‖`` refined by one Euler step (error order 3)."""
        scale = self.atol + np.abs(y) * self.rtol
        d0, d1 = rms(y / scale), rms(f / scale)
        h0 = np.where((d0 < 1e-5) | (d1 < 1e-5), 1e-6, 0.01 * d0 / np.maximum(d1, 1e-300))
        h0 = np.minimum(h0, self.t_bound - t)
        f1 = self.fun(t + h0, y + h0[:, None] * f)
        d2 = rms((f1 - f) / scale) / h0
        small = (d1 <= 1e-15) & (d2 <= 1e-15)
        h1 = np.where(
            small,
            np.maximum(1e-6, h0 * 1e-3),
            (0.01 / np.maximum(np.maximum(d1, d2), 1e-300)) ** 0.25,
        )
        return np.minimum(100 * h0, h1)

    # -------------------------------------------------------------- linear algebra
    def _factorize(self, which: np.ndarray, h: np.ndarray) -> None:
        """LU of ``μ_r/h - J`` and ``μ_c/h - J`` for the trajectories ``which``."""
        st = self.state
        if not which.any():
            return
        J = torch.from_numpy(st.J[which])
        eye = torch.eye(J.shape[-1], dtype=torch.float64)
        inv_h = torch.from_numpy(1.0 / h[which])[:, None, None]
        sel = torch.from_numpy(which)
        # LAPACK's factors are column-major; they are stored transposed (row-major contiguous)
        # so that handing them back as ``.mT`` costs no copy in every solve.
        lu, piv = torch.linalg.lu_factor(TABLEAU.mu_real * inv_h * eye - J)
        st.lu_real[sel], st.piv_real[sel] = lu.mT, piv
        lu, piv = torch.linalg.lu_factor(TABLEAU.mu_complex * inv_h * eye - J.to(torch.complex128))
        st.lu_complex[sel], st.piv_complex[sel] = lu.mT, piv
        st.lu_h[which] = h[which]

    def _solve(self, real: bool, rhs: np.ndarray, which: np.ndarray | None) -> np.ndarray:
        st = self.state
        lu, piv = (st.lu_real, st.piv_real) if real else (st.lu_complex, st.piv_complex)
        if which is not None and not which.all():
            sel = torch.from_numpy(which)
            lu, piv = lu[sel], piv[sel]
        out = torch.linalg.lu_solve(lu.mT, piv, torch.from_numpy(rhs)[..., None])
        return out[..., 0].numpy()

    # -------------------------------------------------------------------- one sweep
    def step(self) -> tuple[np.ndarray, np.ndarray]:
        """Attempt one step on every active trajectory.

        Returns ``(accepted, failed)`` masks over the active trajectories: ``accepted`` ones
        moved to a new point (``t``, ``y``, ``f`` updated, :meth:`dense` valid on the step);
        ``failed`` ones cannot go on (step size underflow, step limit, non-finite values) and
        should be removed by the caller. The others retry with a smaller step next sweep.
        """
        st = self.state
        t, y = st.t, st.y
        if self.even_steps:
            # the rest of the way in equal steps no longer than the proposed one; a step equal
            # to the factorised one up to round-off keeps its factorisations
            remaining = self.t_bound - t
            h = remaining / np.maximum(np.ceil(remaining / st.h * (1 - 1e-9)), 1.0)
            h = np.where(np.abs(st.lu_h - h) <= 1e-9 * h, st.lu_h, h)
        else:
            h = np.minimum(st.h, self.t_bound - t)
        self._factorize(~(st.lu_h == h), h)

        Z, converged, n_iter, rate = self._newton(h)

        not_converged = ~converged
        # Newton failed: a fresh Jacobian first, then halve the step.
        stale = not_converged & ~st.jac_current
        if stale.any():
            st.J[stale] = self.jac(t[stale], y[stale])
            st.jac_current[stale] = True
        halve = not_converged & ~stale
        st.h = np.where(halve, 0.5 * h, h)
        st.lu_h[not_converged] = np.nan

        accepted = np.zeros(self.n_active, dtype=bool)
        ok = np.flatnonzero(converged)
        if ok.size:
            self._finish(ok, h, Z, n_iter, rate, accepted)
        failed = self._failures(accepted)
        return accepted, failed

    def _newton(self, h: np.ndarray):
        """The simplified Newton iteration of one step of size ``h`` on every active
        trajectory: ``(Z, converged, n_iter, rate)``, the stage increments, whether the
        iteration converged, its iterations and its last contraction rate."""
        st = self.state
        tab = TABLEAU
        A, d = st.y.shape
        t, y = st.t, st.y
        # Newton predictor: the previous step's collocation polynomial extrapolated.
        Z = np.zeros((A, 3, d))
        if st.has_step.any():
            s = 1.0 + np.outer(h / np.where(st.h_step > 0, st.h_step, 1.0), tab.c)
            q = np.einsum("ki,aid->akd", tab.P, st.Z)
            powers = np.stack([s, s**2, s**3], axis=-1)  # (A, 3, 3): stage, power
            extrap = np.einsum("aik,akd->aid", powers, q) - q.sum(axis=1)[:, None, :]
            Z = np.where(st.has_step[:, None, None], extrap, 0.0)
        W = np.einsum("ij,ajd->aid", tab.TI, Z)

        scale = self.atol + np.abs(y) * self.rtol
        iterating = np.ones(A, dtype=bool)
        converged = np.zeros(A, dtype=bool)
        n_iter = np.zeros(A, dtype=np.int64)
        rate = np.full(A, np.nan)
        dW_norm_old = np.full(A, np.nan)
        ti_complex = tab.TI[1] + 1j * tab.TI[2]
        for k in range(NEWTON_MAXITER):
            it = np.flatnonzero(iterating)
            if it.size == 0:
                break
            mask = iterating if it.size < A else None
            stage_t = (t[it, None] + h[it, None] * tab.c).reshape(-1)
            F = self.fun(stage_t, (y[it, None, :] + Z[it]).reshape(-1, d)).reshape(-1, 3, d)
            finite = np.isfinite(F).all(axis=(1, 2))
            F = np.where(finite[:, None, None], F, 0.0)
            inv_h = (1.0 / h[it])[:, None]
            f_real = np.einsum("j,ajd->ad", tab.TI[0], F) - tab.mu_real * inv_h * W[it, 0]
            f_complex = np.einsum("j,ajd->ad", ti_complex, F) - tab.mu_complex * inv_h * (
                W[it, 1] + 1j * W[it, 2]
            )
            dW_real = self._solve(True, f_real, mask)
            dW_complex = self._solve(False, f_complex, mask)
            dW = np.stack([dW_real, dW_complex.real, dW_complex.imag], axis=1)
            dW_norm = rms(dW / scale[it, None, :])
            with np.errstate(divide="ignore", invalid="ignore"):
                r = dW_norm / dW_norm_old[it]
                slow = np.isfinite(r) & (
                    (r >= 1) | (r ** (NEWTON_MAXITER - k) / (1 - r) * dW_norm > self.newton_tol)
                )
                done = (dW_norm == 0) | (np.isfinite(r) & (r / (1 - r) * dW_norm < self.newton_tol))
            fail = ~finite | ~np.isfinite(dW_norm) | slow
            go = ~fail
            W[it[go]] += dW[go]
            Z[it[go]] = np.einsum("ij,ajd->aid", tab.T, W[it[go]])
            n_iter[it] = k + 1
            rate[it] = r
            dW_norm_old[it] = dW_norm
            newly = go & done
            converged[it[newly]] = True
            iterating[it[newly | fail]] = False
        return Z, converged, n_iter, rate

    def _finish(self, ok, h, Z, n_iter, rate, accepted) -> None:
        """Error estimate, acceptance and the next step size for converged trajectories."""
        st = self.state
        tab = TABLEAU
        mask = np.zeros(self.n_active, dtype=bool)
        mask[ok] = True
        which = None if ok.size == self.n_active else mask
        t, y, hk = st.t[ok], st.y[ok], h[ok]
        Zk = Z[ok]
        y_new = y + Zk[:, 2]
        ZE = np.einsum("ajd,j->ad", Zk, tab.E) / hk[:, None]
        err = self._solve(True, st.f[ok] + ZE, which)
        scale = self.atol + np.maximum(np.abs(y), np.abs(y_new)) * self.rtol
        err_norm = rms(err / scale)
        # After a rejection the estimate is refined once (Hairer's second filter).
        again = st.rejected[ok] & (err_norm > 1)
        if again.any():
            sub = mask.copy()
            sub[ok[~again]] = False
            err2 = self._solve(True, self.fun(t[again], y[again] + err[again]) + ZE[again], sub)
            err_norm[again] = rms(err2 / scale[again])
        err_norm = np.where(np.isfinite(err_norm), err_norm, np.inf)
        safety = 0.9 * (2 * NEWTON_MAXITER + 1) / (2 * NEWTON_MAXITER + n_iter[ok])
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            known = np.isfinite(st.h_old[ok]) & np.isfinite(st.err_old[ok]) & (err_norm > 0)
            multiplier = np.where(
                known, hk / st.h_old[ok] * (st.err_old[ok] / err_norm) ** 0.25, 1.0
            )
            factor = np.minimum(1.0, multiplier) * err_norm**-0.25
        factor = np.where(np.isfinite(factor), factor, MAX_FACTOR)

        reject = err_norm > 1
        bad, good = ok[reject], ok[~reject]
        st.h[bad] = hk[reject] * np.maximum(MIN_FACTOR, safety[reject] * factor[reject])
        st.lu_h[bad] = np.nan
        st.rejected[bad] = True
        st.n_rejected[bad] += 1
        if good.size == 0:
            return
        g = ~reject
        accepted[good] = True
        st.has_step[good] = True
        st.t_old[good], st.y_old[good], st.h_step[good] = t[g], y[g], hk[g]
        st.Z[good] = Zk[g]
        st.t[good] = t[g] + hk[g]
        st.y[good] = y_new[g]
        st.h_old[good], st.err_old[good] = hk[g], err_norm[g]
        st.rejected[good] = False
        st.n_steps[good] += 1
        st.f[good] = self.fun(st.t[good], st.y[good])

        with np.errstate(invalid="ignore"):
            recompute = (n_iter[good] > 2) & (rate[good] > 1e-3)
        grow = np.minimum(MAX_FACTOR, safety[g] * factor[g])
        keep = ~recompute & (grow < 1.2)
        st.h[good] = hk[g] * np.where(keep, 1.0, grow)
        if recompute.any():
            fresh = good[recompute]
            st.J[fresh] = self.jac(st.t[fresh], st.y[fresh])
        st.jac_current[good] = recompute
        # a fresh Jacobian needs fresh factorisations; a new step size is caught by lu_h
        st.lu_h[good[recompute]] = np.nan

    def _failures(self, accepted: np.ndarray) -> np.ndarray:
        """Trajectories that cannot continue: step underflow, step limit, non-finite state."""
        st = self.state
        tiny = st.h < 10 * np.finfo(float).eps * np.maximum(np.abs(st.t), 1.0)
        too_many = (st.n_steps + st.n_rejected) >= self.max_steps
        non_finite = ~np.isfinite(st.y).all(axis=1)
        return (tiny | too_many | non_finite) & ~(accepted & (st.t >= self.t_bound))

    # ----------------------------------------------------------------- dense output
    def dense(self, which: np.ndarray, t: np.ndarray) -> np.ndarray:
        """``y(t)`` inside the last accepted step of the active trajectories ``which``."""
        st = self.state
        which = np.asarray(which)
        s = (np.asarray(t, dtype=np.float64) - st.t_old[which]) / st.h_step[which]
        q = np.einsum("ki,aid->akd", TABLEAU.P, st.Z[which])
        powers = np.stack([s, s**2, s**3], axis=-1)
        return st.y_old[which] + np.einsum("ak,akd->ad", powers, q)
