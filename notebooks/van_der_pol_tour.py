# %% [markdown]
# # A tour of the platform on Van der Pol
#
# Run top to bottom as a script (`python notebooks/van_der_pol_tour.py`) or cell by cell in
# Jupyter / VS Code (the `# %%` cells). Everything is small: a few seconds of BVPs and training.
# Figures go to `$QRLAB_NOTEBOOK_OUT` (default `outputs/notebooks/`).

# %%
import os
import tempfile
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from src.config import solver_settings
from src.control import solve_lqr
from src.data.cache import DatasetCache
from src.evaluation import evaluate, monte_carlo_set
from src.models import Scaling, make_controller
from src.problems import make_problem
from src.training import TrainSettings, train

out = Path(os.environ.get("QRLAB_NOTEBOOK_OUT", "outputs/notebooks"))
out.mkdir(parents=True, exist_ok=True)
cache_dir = Path(tempfile.mkdtemp(prefix="qrlab-tour-"))

# %% [markdown]
# ## Problem, LQR and optimal open-loop data (Pontryagin BVPs with an LQR warm start)

# %%
problem = make_problem("van_der_pol")
settings = solver_settings("van_der_pol")  # the indirect solver's settings the CLIs use
lqr = solve_lqr(problem)
print(
    "LQR gain K =",
    lqr.K,
    " closed-loop eigenvalues:",
    np.linalg.eigvals(problem.linearize()[0] - problem.linearize()[1] @ lqr.K),
)


def data_set(split: str, ntraj: int):
    return DatasetCache(cache_dir, problem, split, 0, settings).get(ntraj, progress=False)[0]


train_set, test_set = data_set("train", 8), data_set("test", 8)
mc_set = monte_carlo_set(
    problem, cache_dir, count=20, radius=1.2, settings=settings, progress=False
)
print(
    f"{train_set.n_points} training points, {test_set.n_points} test points, "
    f"{len(mc_set.V0)} Monte Carlo ICs"
)

# %% [markdown]
# ## Train a plain control network and u-QRnet on the same data, then test both in closed loop

# %%
scaling = Scaling.from_data(train_set.x, train_set.lam, train_set.u, train_set.V)
reports = {}
for arch in ("u_nn", "u_qrnet"):
    model = make_controller(arch, problem, lqr, scaling, seed=0)
    result = train(model, train_set, TrainSettings(max_iter=300))
    reports[arch] = evaluate(problem, model, test_set, mc_set, record=True)
    m = reports[arch].metrics()
    print(
        f"{arch:8s} trained {result.iterations} iterations in {result.seconds:.1f} s; "
        f"rel. error {m['u_relative_mean_l2']:.3f}, ‖x̄ - x_f‖ {m['equilibrium_distance']:.1e}, "
        f"max Re λ {m['max_real_eigenvalue']:+.3f}, worst final norm {m['worst_final_norm']:.1e}"
    )
lqr_report = evaluate(problem, make_controller("lqr", problem, lqr), test_set, mc_set)
print(f"LQR      mean extra cost {lqr_report.metrics()['mean_percent_extra_cost']:.2f} %")

# %% [markdown]
# ## The closed-loop trajectories in the phase plane

# %%
fig = Figure(figsize=(10, 4.5), layout="constrained")
for ax, (arch, report) in zip(fig.subplots(1, 2, sharey=True), reports.items(), strict=True):
    for trajectory in report.simulation.trajectories:
        ax.plot(trajectory.x[:, 0], trajectory.x[:, 1], linewidth=0.8)
    ax.plot(*problem.x_f, "k*", markersize=10)
    ax.set_title(f"{arch}: worst final norm {report.stability.worst_final_norm:.1e}")
    ax.set_xlabel("x1")
fig.axes[0].set_ylabel("x2")
fig.savefig(out / "van_der_pol_phase_plane.png", dpi=120)
print("figure:", out / "van_der_pol_phase_plane.png")
