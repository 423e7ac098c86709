"""The simulation engine's one driver: an integrator, the events it watches, a save policy.

:func:`integrate` advances every trajectory of a batched integrator (:class:`~src.simulation.
radau.BatchedRadau`, or the reference :class:`~src.simulation.scipy_radau.ScipyRadau`) to its
end time ``t_bound``. At every accepted step it checks the stopping rules of
:class:`StepEvents` (leaving the ball: the step's end; a steady state: located inside the
step), keeps what :class:`SaveAt` asks for, and writes each trajectory that ends into the
:class:`LoopState`, the per-initial-condition bookkeeping shared by the calls of one
simulation. Trajectories that reach ``t_bound`` stay in the integrator, so that a caller goes
on from there: the continuous loop with looser tolerances, the sampled-data loop with the next
interval's input (:mod:`src.simulation.simulate`, :mod:`src.simulation.sampled_data`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from src.simulation.closed_loop import ClosedLoop
from src.simulation.events import LeavesBall, Status, SteadyState


class Integrator(Protocol):
    """What the driver needs of an integrator (:class:`~src.simulation.radau.BatchedRadau`).

    ``state`` holds the active trajectories (``index``: their rows in the integrator's first
    batch; ``t``, ``y``, ``f``: their current points; ``t_old``, ``h_step``: the last accepted
    step; ``n_steps``: accepted steps so far).
    """

    state: object
    t_bound: float

    @property
    def n_active(self) -> int: ...

    def step(self) -> tuple[np.ndarray, np.ndarray]: ...

    def reached(self, accepted: np.ndarray) -> np.ndarray: ...

    def dense(self, which: np.ndarray, t: np.ndarray) -> np.ndarray: ...

    def take_out(self, rows: np.ndarray) -> object: ...

    def put_back(self, parked: list) -> None: ...


@dataclass(frozen=True)
class SaveAt:
    """The save policy: nothing but each trajectory's end (default), or every accepted step
    as ``dense_points`` points evenly spaced in it (the collocation polynomial's dense output;
    the last is the step's end), so that a plot is resolved in time however long the steps."""

    steps: bool = False
    dense_points: int = 1

    def __post_init__(self) -> None:
        points = self.dense_points
        if isinstance(points, bool) or not isinstance(points, int) or points < 1:
            raise ValueError(f"dense_points: must be a positive integer, got {points!r}")


@dataclass
class LoopState:
    """Per initial condition of the batch: the last point reached ``z`` at time ``t``, the
    status, the accepted steps, and (save policy ``steps``) the saved points ``(t, z)``."""

    z: np.ndarray
    t: np.ndarray
    status: np.ndarray
    n_steps: np.ndarray
    records: list[list[tuple[float, np.ndarray]]] | None

    @classmethod
    def start(cls, z0: np.ndarray, status: Status, save: SaveAt) -> LoopState:
        B = z0.shape[0]
        return cls(
            z=z0.copy(),
            t=np.zeros(B),
            status=np.full(B, status, dtype=object),
            n_steps=np.zeros(B, dtype=np.int64),
            records=[[(0.0, z0[i])] for i in range(B)] if save.steps else None,
        )

    def end(self, rows: np.ndarray, z: np.ndarray, t: np.ndarray, status: Status) -> None:
        """The trajectories ``rows`` (batch numbers) ended at ``(t, z)`` as ``status``."""
        self.z[rows], self.t[rows], self.status[rows] = z, t, status


@dataclass
class StepEvents:
    """The stopping rules checked at every accepted step, with the steady-state rule's value
    at each initial condition's last accepted point (the left end of the bracket in which a
    steady state is located)."""

    closed_loop: ClosedLoop
    leaves: LeavesBall
    steady: SteadyState
    v_last: np.ndarray

    @classmethod
    def start(
        cls, closed_loop: ClosedLoop, rules: tuple[LeavesBall, SteadyState], x0: np.ndarray
    ) -> StepEvents:
        leaves, steady = rules
        return cls(closed_loop, leaves, steady, steady.value(closed_loop, np.zeros(len(x0)), x0))

    def check(
        self, integrator: Integrator, acc: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(blown, met, v_new)`` over the integrator's accepted rows ``acc``: left the ball
        (or stopped being finite), met the steady state, and the steady-state value there."""
        n, st = self.closed_loop.n_states, integrator.state
        z, t = st.y[acc], st.t[acc]
        x, f = z[:, :n], st.f[acc, :n]
        v_new = self.steady.value(self.closed_loop, t, x, f)
        broken = ~np.isfinite(z).all(axis=1) | ~np.isfinite(v_new)
        blown = broken | (self.leaves.value(self.closed_loop, t, x, f) < 0)
        met = ~blown & (v_new < 0)
        return blown, met, v_new

    def locate(
        self, integrator: Integrator, which: np.ndarray, v_old: np.ndarray, v_new: np.ndarray
    ) -> np.ndarray:
        """Times inside the last step of the rows ``which`` where the steady-state value
        crosses zero, from ``v_old`` (step start) and ``v_new`` (step end), by Illinois regula
        falsi on the dense output."""
        n, st, event = self.closed_loop.n_states, integrator.state, self.steady
        a, b = st.t_old[which].copy(), st.t[which].copy()
        ga, gb = v_old, v_new
        side = np.zeros(which.size, dtype=int)
        for _ in range(40):
            width = b - a
            if np.all(width <= 1e-13 * np.maximum(np.abs(b), 1.0)):
                break
            m = b - gb * width / (gb - ga)
            m = np.where(np.isfinite(m) & (m > a) & (m < b), m, 0.5 * (a + b))
            x = integrator.dense(which, m)[:, :n]
            gm = event.value(self.closed_loop, m, x)
            left = gm * ga > 0  # same sign as a: the root is right of m
            a, ga = np.where(left, m, a), np.where(left, gm, ga)
            b, gb = np.where(left, b, m), np.where(left, gb, gm)
            # Illinois: halve the stale end's value when the same end survives twice.
            gb = np.where(left & (side == 1), 0.5 * gb, gb)
            ga = np.where(~left & (side == -1), 0.5 * ga, ga)
            side = np.where(left, 1, -1)
            if np.all(np.abs(gm) <= 1e-9 * event.scale):
                break
        return b


def integrate(
    integrator: Integrator,
    loop: LoopState,
    rows: np.ndarray,
    events: StepEvents | None = None,
    save: SaveAt = SaveAt(),
) -> None:
    """Advance the integrator's trajectories, rows ``rows`` of the batch (``rows[index]``),
    until each reaches ``integrator.t_bound``, fails, or meets an event.

    The ones that end are written into ``loop``: ``failed`` (the integrator broke down), the
    events' statuses, or ``time_limit`` at ``t_bound`` (the caller may go on with those: they
    are the integrator's active trajectories when it returns, at ``t_bound``).
    """
    st = integrator.state
    base = np.zeros(st.index.max(initial=-1) + 1, dtype=np.int64)
    base[st.index] = loop.n_steps[rows[st.index]] - st.n_steps
    parked = []
    while integrator.n_active:
        accepted, failed = integrator.step()
        st = integrator.state
        idx = rows[st.index]
        loop.status[idx[failed]] = Status.FAILED
        reached = integrator.reached(accepted) & ~failed
        stopped = failed.copy()
        acc = np.flatnonzero(accepted)
        met = np.zeros(acc.size, dtype=bool)
        if events is not None and acc.size:
            blown, met, v_new = events.check(integrator, acc)
            reached[acc[blown | met]] = False
            stopped[acc[blown | met]] = True
        if loop.records is not None:
            _save_steps(loop.records, integrator, idx, acc[~met], save.dense_points)
        if events is not None and acc.size:
            if met.any():
                which = acc[met]
                t_hit = events.locate(integrator, which, events.v_last[idx[which]], v_new[met])
                z_hit = integrator.dense(which, t_hit)
                loop.end(idx[which], z_hit, t_hit, events.steady.status)
                if loop.records is not None:
                    for k, i in enumerate(idx[which]):
                        loop.records[i].append((t_hit[k], z_hit[k]))
            which = acc[blown]
            loop.end(idx[which], st.y[which], st.t[which], events.leaves.status)
            events.v_last[idx[acc]] = v_new
        loop.end(idx[reached], st.y[reached], st.t[reached], Status.TIME_LIMIT)
        loop.z[idx[failed]], loop.t[idx[failed]] = st.y[failed], st.t[failed]
        loop.n_steps[idx] = base[st.index] + st.n_steps
        done = reached | stopped
        if not done.any():
            continue
        gone = integrator.take_out(done)
        if stopped.any():
            gone = gone.take(reached[done])
        gone.t[:] = integrator.t_bound  # a hair before it, after equal steps
        parked.append(gone)
    integrator.put_back(parked)


def _save_steps(records, integrator: Integrator, idx, rows, points: int) -> None:
    """Append the last accepted step of the integrator's ``rows`` to their records, as
    ``points`` points of its dense output (the last one the step's end itself)."""
    if rows.size == 0:
        return
    st = integrator.state
    t_old, h = st.t_old[rows], st.h_step[rows]
    inside = [integrator.dense(rows, t_old + h * (j / points)) for j in range(1, points)]
    for k, row in enumerate(rows):
        trajectory = records[idx[row]]
        for j, z_inside in enumerate(inside, start=1):
            trajectory.append((t_old[k] + h[k] * (j / points), z_inside[k]))
        trajectory.append((st.t[row], st.y[row].copy()))  # y is updated in place
