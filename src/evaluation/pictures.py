"""Pictures of a trial (protocol §4), drawn by the tests' outcomes: the closed-loop spectrum
at the equilibrium, the Monte Carlo final norms, a closed-loop trajectory (Fig. 1's kind), and
the training loss.

Built on :class:`matplotlib.figure.Figure` directly (no pyplot state), so they can be drawn in
sweep workers and tests without a display.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
from matplotlib.figure import Figure

from src.models.base import Controller
from src.problems.base import OptimalControlProblem
from src.simulation.closed_loop import ClosedLoop
from src.simulation.simulate import SimulationSettings, simulate
from src.simulation.solution import Simulation

#: Points drawn per integrator step of a replayed trajectory (resolved in time, not in
#: step-long blocks).
DENSE_POINTS = 10


def replay_trajectory(
    problem: OptimalControlProblem,
    controller: Controller,
    x0: np.ndarray,
    settings: SimulationSettings | None = None,
) -> Simulation:
    """The closed loop from the one initial condition ``x0`` ``(n,)``, its trajectory recorded
    at :data:`DENSE_POINTS` per step, for a picture."""
    return simulate(
        ClosedLoop.feedback(problem, controller),
        np.asarray(x0)[None, :],
        settings,
        record=True,
        dense_points=DENSE_POINTS,
    )


def closed_loop_figure(
    t: np.ndarray,
    x: np.ndarray,
    u: np.ndarray,
    nodes: np.ndarray | None = None,
    title: str = "",
    state_names: Sequence[str] | None = None,
    optimal: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
    norm: Callable[[np.ndarray], np.ndarray] | None = None,
) -> Figure:
    """Fig. 1: a closed-loop simulation — the state ``x`` ``(T, n)`` over time as a heat map
    over the spatial ``nodes`` of a discretised PDE (zero boundary values added at ±1), or
    its components against time without nodes (named ``state_names``, else ``x1 … xn``) —
    and the control ``u`` ``(T, m)`` below. With ``optimal``, the optimal open-loop
    trajectory ``(t, x, u)`` from the same initial condition is drawn beside it: the state's
    ``norm`` (default: Euclidean) of both over time, and both controls."""
    fig = Figure(figsize=(8, 8 if optimal is not None else 6), layout="constrained")
    ratios = [2, 1, 1] if optimal is not None else [2, 1]
    axes = fig.subplots(len(ratios), 1, sharex=True, height_ratios=ratios)
    top, bottom = axes[0], axes[-1]
    if nodes is not None:
        xi = np.concatenate([[1.0], nodes, [-1.0]])
        X = np.pad(x, ((0, 0), (1, 1)))
        order = np.argsort(xi)
        mesh = top.pcolormesh(t, xi[order], X[:, order].T, shading="nearest", cmap="RdBu_r")
        fig.colorbar(mesh, ax=top, label="X(t, ξ)")
        top.set_ylabel("ξ")
    else:
        names = state_names or [f"x{j + 1}" for j in range(x.shape[1])]
        for j, name in enumerate(names):
            top.plot(t, x[:, j], label=name)
        top.set_ylabel("state")
        top.legend(fontsize="small")
    if optimal is not None:
        t_opt, x_opt, u_opt = optimal
        size = norm or (lambda states: np.linalg.norm(states, axis=-1))
        axes[1].semilogy(t, size(x), color="C3", label="feedback controller")
        axes[1].semilogy(t_opt, size(x_opt), color="black", ls="--", label="optimal (open loop)")
        axes[1].set_ylabel("‖x(t) − x_f‖" if norm else "‖x(t)‖")
        axes[1].legend(fontsize="small")
        for k in range(u.shape[1]):
            bottom.plot(t, u[:, k], color=f"C{3 + k}", label=f"u{k + 1}, feedback")
            color = "black" if u.shape[1] == 1 else f"C{3 + k}"
            bottom.plot(t_opt, u_opt[:, k], color=color, ls="--", label=f"u{k + 1}, optimal")
    else:
        for k in range(u.shape[1]):
            bottom.plot(t, u[:, k], label=f"u{k + 1}")
    bottom.set_xlabel("t")
    bottom.set_ylabel("control")
    bottom.legend(fontsize="small", ncols=2 if optimal is not None else 1)
    if title:
        top.set_title(title)
    return fig


def spectrum_figure(
    eigenvalues: np.ndarray, reference: np.ndarray | None = None, title: str = ""
) -> Figure:
    """The eigenvalues of the closed-loop Jacobian at the equilibrium in the complex plane
    (protocol §4.2), with LQR's ``A - BK`` as the ``reference`` where given."""
    fig = Figure(figsize=(6, 4.5), layout="constrained")
    ax = fig.add_subplot()
    if reference is not None:
        ref = np.asarray(reference, dtype=complex)
        ax.scatter(ref.real, ref.imag, s=40, facecolors="none", edgecolors="gray", label="LQR")
    values = np.asarray(eigenvalues, dtype=complex)
    if values.size:
        ax.scatter(values.real, values.imag, s=12, color="C0", label="closed loop")
    ax.axvline(0.0, color="black", lw=0.8)
    ax.set_xlabel("Re λ")
    ax.set_ylabel("Im λ")
    ax.legend(fontsize="small")
    ax.set_title(title or "closed-loop eigenvalues at the equilibrium")
    return fig


def final_norm_figure(
    final_norm: Sequence[float], status: Sequence[str], threshold: float, title: str = ""
) -> Figure:
    """The final norm ``‖x(t_f) - x_f‖`` of each Monte Carlo initial condition (protocol §4.3),
    one marker per IC, coloured by how its simulation ended, with the threshold line."""
    fig = Figure(figsize=(7, 4), layout="constrained")
    ax = fig.add_subplot()
    norms = np.asarray(final_norm, dtype=float)
    shown = np.where(np.isfinite(norms) & (norms > 0), norms, np.nan)
    status = np.asarray(status)
    for i, kind in enumerate(sorted(set(status.tolist()))):
        where = np.flatnonzero(status == kind)
        ax.scatter(where, shown[where], s=14, color=f"C{i}", label=kind)
    ax.axhline(threshold, color="red", lw=1, ls="--", label=f"threshold {threshold:g}")
    ax.set_yscale("log")
    ax.set_xlabel("Monte Carlo initial condition")
    ax.set_ylabel("final norm ‖x(t_f) - x_f‖")
    ax.legend(fontsize="small")
    ax.set_title(title or "Monte Carlo final norms")
    return fig


def loss_figure(history: Sequence[float], title: str = "") -> Figure:
    """The training loss per L-BFGS iteration."""
    fig = Figure(figsize=(6, 4), layout="constrained")
    ax = fig.add_subplot()
    loss = np.asarray(history, dtype=float)
    ax.semilogy(np.arange(1, loss.size + 1), loss)
    ax.set_xlabel("L-BFGS iteration")
    ax.set_ylabel("training loss")
    ax.set_title(title or "training loss")
    return fig


def trajectory_figure(
    problem: OptimalControlProblem,
    controller: Controller,
    x0: np.ndarray,
    heading: str,
    settings: SimulationSettings | None = None,
    title: str = "",
) -> Figure:
    """The closed loop from ``x0`` simulated again with its trajectory recorded (Fig. 1's
    picture for one model), headed ``heading``, its ending and final norm."""
    replay = replay_trajectory(problem, controller, x0, settings)
    trajectory = replay.trajectories[0]
    heading = f"{heading}: {replay.status[0]}, final norm {replay.final_norm[0]:.2e}"
    return closed_loop_figure(
        trajectory.t,
        trajectory.x,
        trajectory.u,
        getattr(problem, "xi", None),
        f"{title}: {heading}" if title else heading,
        problem.state_names,
    )


def _region(ax, x1, x2, converged) -> None:
    """The empirical region of attraction on its grid (light: converged, dark: not), the
    grid's box (the sampler's) outlined and the shading named."""
    x1, x2 = np.asarray(x1), np.asarray(x2)
    ax.plot(
        [x1[0], x1[-1], x1[-1], x1[0], x1[0]],
        [x2[0], x2[0], x2[-1], x2[-1], x2[0]],
        color="0.4",
        lw=0.8,
    )
    ax.text(x1[0], x2[-1], " grid: light converged, dark not", va="bottom", fontsize=7, color="0.3")
    ax.pcolormesh(
        x1,
        x2,
        np.asarray(converged, dtype=float),
        cmap="Greys_r",
        vmin=-1.5,
        vmax=1.0,
        shading="nearest",
        rasterized=True,
    )


def _ellipse(P: np.ndarray, level: float, x_f: np.ndarray, points: int = 400) -> np.ndarray:
    """The boundary ``{eᵀPe = level}`` of a two-state ellipse, ``(points, 2)``."""
    theta = np.linspace(0.0, 2.0 * np.pi, points)
    circle = np.stack([np.cos(theta), np.sin(theta)], axis=1) * np.sqrt(level)
    return x_f + np.linalg.solve(np.linalg.cholesky(P).T, circle.T).T


def certificate_figure(
    certificate,
    x_f: np.ndarray,
    checked: np.ndarray,
    region=None,
    state_names: Sequence[str] | None = None,
    title: str = "",
) -> Figure:
    """A two-state certified set ``{eᵀPe ≤ c}`` (:mod:`src.evaluation.certificate`): its
    boundary over the empirical region of attraction on a grid (where given: converged
    points light, failed dark), with the initial conditions simulated inside it."""
    fig = Figure(figsize=(5.2, 4.6), constrained_layout=True)
    ax = fig.add_subplot()
    if region is not None:
        _region(ax, *region.axes, region.converged)
    boundary = _ellipse(certificate.P, certificate.level, x_f)
    if len(checked):
        ax.plot(
            checked[:, 0],
            checked[:, 1],
            ".",
            ms=1.5,
            color="tab:blue",
            alpha=0.4,
            label=f"{len(checked)} checked",
        )
    ax.plot(
        boundary[:, 0],
        boundary[:, 1],
        color="tab:red",
        lw=1.6,
        label=f"certified, c = {certificate.level:.3g}",
    )
    names = state_names or ("x1", "x2")
    ax.set(xlabel=names[0], ylabel=names[1], title=title)
    ax.legend(loc="upper right", fontsize=8)
    return fig


def certified_radius_figure(rows: Sequence[dict], mc_radius: float, title: str = "") -> Figure:
    """The certified radius (the largest ball of the problem's norm in the certified set) of
    each model against its number of training trajectories, one colour per architecture,
    beside the Monte Carlo radius."""
    fig = Figure(figsize=(6.0, 4.2), constrained_layout=True)
    ax = fig.add_subplot()
    archs = sorted({row["arch"] for row in rows})
    for k, arch in enumerate(archs):
        mine = [row for row in rows if row["arch"] == arch and row["certified_radius"] > 0]
        jitter = 1.0 + 0.04 * (k - (len(archs) - 1) / 2)
        ax.scatter(
            [row["ntraj"] * jitter for row in mine],
            [row["certified_radius"] for row in mine],
            s=18,
            label=arch,
        )
    ax.axhline(mc_radius, color="k", ls="--", lw=1, label=f"Monte Carlo radius {mc_radius:g}")
    ax.set(
        xscale="log",
        yscale="log",
        xlabel="training trajectories",
        ylabel="certified radius",
        title=title,
    )
    ax.legend(fontsize=8)
    return fig


def certified_regions_figure(
    entries: Sequence[dict],
    x_f: np.ndarray,
    state_names: Sequence[str] | None = None,
    title: str = "",
) -> Figure:
    """Two-state certified sets ``{eᵀPe ≤ c}`` of several models (a colour per
    architecture) over the empirical region of attraction of the first that has one."""
    fig = Figure(figsize=(5.6, 5.0), constrained_layout=True)
    ax = fig.add_subplot()
    grid = next(
        (e["certificate"]["roa_grid"] for e in entries if "roa_grid" in e.get("certificate", {})),
        None,
    )
    if grid is not None:
        _region(ax, *grid["axes"], grid["converged"])
    colours: dict[str, str] = {}
    for entry in entries:
        cert = entry.get("certificate", {})
        if not cert.get("applicable") or cert.get("level", 0.0) <= 0:
            continue
        arch = entry["name"].rsplit("-", 3)[0]
        first = arch not in colours
        colour = colours.setdefault(arch, f"C{len(colours)}")
        boundary = _ellipse(np.asarray(cert["P"]), cert["level"], x_f)
        label = arch if first else None
        ax.plot(boundary[:, 0], boundary[:, 1], color=colour, lw=1.0, label=label)
    names = state_names or ("x1", "x2")
    ax.set(xlabel=names[0], ylabel=names[1], title=title)
    if colours:
        ax.legend(fontsize=8, loc="upper right")
    return fig
