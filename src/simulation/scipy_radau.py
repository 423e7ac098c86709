"""scipy's Radau IIA, one solver per trajectory, as an integrator of the simulation driver.

The reference path of the closed-loop tests: the integrator every batched result is checked
against (tight tolerances, scipy's own step-size control, exact Jacobian). It offers the
interface of :class:`~src.simulation.radau.BatchedRadau` that :func:`~src.simulation.driver.
integrate` uses, so that both run under the same driver, events and save policy; its
:meth:`step` advances each active trajectory by one accepted step (scipy retries a rejected
step inside it).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.integrate import Radau

from src.simulation.radau import BatchedFunction


@dataclass
class ScipyState:
    """The active trajectories: their solvers and their points (refreshed after each step)."""

    index: np.ndarray
    solvers: list[Radau]
    t: np.ndarray
    y: np.ndarray
    f: np.ndarray
    t_old: np.ndarray
    h_step: np.ndarray
    n_steps: np.ndarray

    @classmethod
    def of(cls, index: np.ndarray, solvers: list[Radau], n_steps: np.ndarray) -> ScipyState:
        d = solvers[0].n if solvers else 1
        return cls(
            index=index,
            solvers=solvers,
            t=np.array([s.t for s in solvers], dtype=np.float64),
            y=np.array([s.y for s in solvers], dtype=np.float64).reshape(-1, d),
            f=np.array([s.f for s in solvers], dtype=np.float64).reshape(-1, d),
            t_old=np.array([s.t if s.t_old is None else s.t_old for s in solvers], dtype=float),
            h_step=np.array([0.0 if s.t_old is None else s.t - s.t_old for s in solvers]),
            n_steps=n_steps,
        )

    def take(self, keep: np.ndarray) -> ScipyState:
        rows = np.flatnonzero(keep)
        return ScipyState.of(
            self.index[rows], [self.solvers[i] for i in rows], self.n_steps[rows].copy()
        )


class ScipyRadau:
    """``y' = fun(t, y)`` from each row of ``y0``, by :class:`scipy.integrate.Radau`."""

    def __init__(
        self,
        fun: BatchedFunction,
        jac: BatchedFunction,
        t0: float,
        y0: np.ndarray,
        t_bound: float,
        rtol: float,
        atol: float,
    ) -> None:
        self.t_bound = float(t_bound)

        def one(t, y):
            return fun(np.array([t]), y[None, :])[0]

        def one_jacobian(t, y):
            return jac(np.array([t]), y[None, :])[0]

        y0 = np.array(y0, dtype=np.float64, ndmin=2)
        solvers = [
            Radau(one, t0, row, self.t_bound, rtol=rtol, atol=atol, jac=one_jacobian) for row in y0
        ]
        self.state = ScipyState.of(np.arange(len(y0)), solvers, np.zeros(len(y0), np.int64))

    @property
    def n_active(self) -> int:
        return int(self.state.index.size)

    def step(self) -> tuple[np.ndarray, np.ndarray]:
        """One accepted step of every active trajectory: ``(accepted, failed)`` masks."""
        failed = np.zeros(self.n_active, dtype=bool)
        for i, solver in enumerate(self.state.solvers):
            with np.errstate(all="ignore"):
                solver.step()
            failed[i] = solver.status == "failed"
        n_steps = self.state.n_steps + ~failed
        self.state = ScipyState.of(self.state.index, self.state.solvers, n_steps)
        return ~failed, failed

    def reached(self, accepted: np.ndarray) -> np.ndarray:
        """Accepted steps that ended at ``t_bound`` (scipy's last step ends on it)."""
        return accepted & (self.state.t >= self.t_bound)

    def dense(self, which: np.ndarray, t: np.ndarray) -> np.ndarray:
        """``y(t)`` inside the last accepted step of the trajectories ``which``."""
        t = np.broadcast_to(np.asarray(t, dtype=np.float64), (len(which),))
        solvers = [self.state.solvers[i] for i in which]
        return np.array([s.dense_output()(t_k) for s, t_k in zip(solvers, t, strict=True)])

    def take_out(self, rows: np.ndarray) -> ScipyState:
        out = self.state.take(rows)
        self.state = self.state.take(~np.asarray(rows, dtype=bool))
        return out

    def put_back(self, parked: list[ScipyState]) -> None:
        states = [s for s in (self.state, *parked) if s.index.size]
        index = np.concatenate([s.index for s in states]) if states else self.state.index
        solvers = [solver for s in states for solver in s.solvers]
        n_steps = np.concatenate([s.n_steps for s in states]) if states else self.state.n_steps
        self.state = ScipyState.of(index, solvers, n_steps)
