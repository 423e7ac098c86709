"""Aggregation and figures from a real MLflow store filled with runs of known metrics."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from conftest import small_trial_spec
from matplotlib.image import imread

from src.analysis import (
    architecture_summary,
    closed_loop_figure,
    eigenvalue_figure,
    final_state_figure,
    margin_figures,
    margin_markdown,
    margin_summary,
    save_figure,
    suboptimality_figure,
    training_time_figure,
    trial_statistics,
)
from src.analysis.__main__ import check_one_protocol, problem_trials
from src.analysis.fig1 import (
    example_run,
    example_source,
    keep_model,
    least_stable_run,
    replay,
)
from src.models import ARCHITECTURES
from src.settings import SettingsError
from src.tracking import Tracker, TrackingSettings, results_table
from src.tracking.records import export_records
from src.tracking.tags import COMMIT_TAG, DIRTY_TAG, EDITED_TAG
from src.trial import TrialRuntime, run_trial

ARCHS, SIZES, SEEDS = ("v_nn", "u_qrnet"), (8, 16), (0, 1, 2, 3)

ROOT = Path(__file__).resolve().parents[1]


def _metrics(arch, ntraj, seed):
    """Made-up but distinct metrics; v_nn with seed 0 is unstable."""
    unstable = arch == "v_nn" and seed == 0
    return {
        "train_seconds": 10.0 * ntraj + seed + (50.0 if arch == "v_nn" else 0.0),
        "u_relative_mean_l2": 0.1 / ntraj + 0.001 * seed,
        "max_real_eigenvalue": 0.2 if unstable else -0.3,
        "locally_stable": 0.0 if unstable else 1.0,
        "worst_final_norm": 5.0 if unstable else 1e-6,
        "mc_stable": 0.0 if unstable else 1.0,
        "mean_percent_extra_cost": np.nan if unstable else 1.0 + seed,
    }


#: The code version the made-up runs say they ran with (whatever the checkout's state).
CLEAN = {COMMIT_TAG: "c0ffee" * 6 + "c0ff", DIRTY_TAG: "False"}


def _fill(tracker, tags=CLEAN):
    """Runs of every (arch, size, seed), an LQR run, a failed run and a superseded run."""
    specs = [(a, n, s) for a in ARCHS for n in SIZES for s in SEEDS] + [("lqr", 8, 0)]
    for arch, ntraj, seed in specs:
        key = f"{arch}-{ntraj}-{seed}"
        with tracker.start(key, key, tags) as run:
            run.log_params(
                {
                    "arch": {"name": arch},
                    "problem": {"name": "burgers"},
                    "ntraj": ntraj,
                    "seed": seed,
                }
            )
            metrics = _metrics(arch, ntraj, seed)
            if arch == "lqr":
                metrics.update(mean_percent_extra_cost=8.0, train_seconds=0.0)
            run.log_metrics(metrics)
    with pytest.raises(RuntimeError), tracker.start("broken", "broken") as run:
        run.log_params(
            {"arch": {"name": "v_nn"}, "problem": {"name": "burgers"}, "ntraj": 8, "seed": 9}
        )
        raise RuntimeError("boom")


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    root = tmp_path_factory.mktemp("store")
    tracker = Tracker(TrackingSettings(f"sqlite:///{root}/mlflow.db", "qrlab"))
    _fill(tracker)
    return root, tracker


def test_the_results_table_holds_each_finished_trial_once(store):
    _, tracker = store
    table = results_table(tracker)
    assert len(table) == len(ARCHS) * len(SIZES) * len(SEEDS) + 1  # the failed run is out
    assert table["ntraj"].dtype.kind == "i" and set(table["arch"]) == {*ARCHS, "lqr"}
    row = table[(table["arch"] == "u_qrnet") & (table["ntraj"] == 16) & (table["seed"] == 2)]
    assert row["train_seconds"].item() == 162.0
    # a trial run again: only its newest finished run counts
    with tracker.start("u_qrnet-16-2", "again", CLEAN) as run:
        run.log_params(
            {"arch": {"name": "u_qrnet"}, "problem": {"name": "burgers"}, "ntraj": 16, "seed": 2}
        )
        run.log_metrics({**_metrics("u_qrnet", 16, 2), "train_seconds": 1.0})
    again = results_table(tracker)
    assert len(again) == len(table)
    row = again[(again["arch"] == "u_qrnet") & (again["ntraj"] == 16) & (again["seed"] == 2)]
    assert row["train_seconds"].item() == 1.0


def test_trial_statistics_are_the_quantiles_over_seeds():
    table = pd.DataFrame(
        [
            {"arch": a, "ntraj": n, "seed": s, **_metrics(a, n, s)}
            for a in ARCHS
            for n in SIZES
            for s in SEEDS
        ]
    )
    stats = trial_statistics(table, "train_seconds").set_index(["arch", "ntraj"])
    values = np.array([10.0 * 8 + s + 50.0 for s in SEEDS])
    got = stats.loc[("v_nn", 8)]
    assert got["median"] == np.median(values) and got["trials"] == len(SEEDS)
    assert got["q25"] == np.percentile(values, 25) and got["q75"] == np.percentile(values, 75)
    assert (got["min"], got["max"]) == (values.min(), values.max())
    # NaN (a test that did not apply) is left out, not counted as a trial
    cost = trial_statistics(table, "mean_percent_extra_cost").set_index(["arch", "ntraj"])
    assert cost.loc[("v_nn", 8), "trials"] == len(SEEDS) - 1
    assert cost.loc[("v_nn", 8), "median"] == np.median([2.0, 3.0, 4.0])
    with pytest.raises(ValueError, match="no column 'colour'"):
        trial_statistics(table, "colour")
    summary = architecture_summary(table).set_index(["arch", "ntraj"])
    assert summary.loc[("v_nn", 16), "fraction_mc_stable"] == 0.75
    assert summary.loc[("u_qrnet", 16), "fraction_locally_stable"] == 1.0


def test_figures_show_one_marker_per_model_and_the_reference_lines(store, tmp_path):
    _, tracker = store
    table = results_table(tracker)
    n_models = len(ARCHS) * len(SIZES) * len(SEEDS)

    fig = training_time_figure(trial_statistics(table, "train_seconds"))
    ax = fig.axes[0]
    assert len(ax.patches) == len(ARCHS) * len(SIZES)  # one bar per architecture and size
    assert ax.get_yscale() == "log"
    tallest = max(p.get_height() for p in ax.patches)
    assert tallest == np.median([10.0 * 16 + s + 50.0 for s in SEEDS])

    def points(figure):
        return sum(len(c.get_offsets()) for c in figure.axes[0].collections)

    def dashed(figure):
        return [ln.get_ydata()[0] for ln in figure.axes[0].lines if ln.get_linestyle() == "--"]

    eig = eigenvalue_figure(table)
    assert points(eig) == n_models and dashed(eig) == [0.0]  # LQR is not a model marker
    final = final_state_figure(table)
    assert points(final) == n_models and dashed(final) == [1e-3]
    assert final.axes[0].get_yscale() == "log"
    cost = suboptimality_figure(table)  # the paper's two panels: by data, by test error
    assert points(cost) == n_models - len(SIZES)  # the unstable v_nn of seed 0 is left out
    assert dashed(cost) == [8.0]  # LQR's extra cost
    by_data, by_error = cost.axes
    stable = table[(table["mc_stable"] == 1.0) & (table["arch"] != "lqr")]
    for ax in (by_data, by_error):
        xy = np.concatenate([c.get_offsets() for c in ax.collections])
        assert sorted(xy[:, 1]) == sorted(stable["mean_percent_extra_cost"])
        assert [ln.get_ydata()[0] for ln in ax.lines] == [8.0]
    sizes = np.concatenate([c.get_offsets() for c in by_data.collections])[:, 0]
    np.testing.assert_allclose(np.sort(sizes), np.sort(stable["ntraj"]), rtol=0.1)
    assert not np.isin(sizes, stable["ntraj"]).all()  # the architectures' markers apart
    errors = np.concatenate([c.get_offsets() for c in by_error.collections])[:, 0]
    assert sorted(errors) == sorted(stable["u_relative_mean_l2"])

    path = save_figure(cost, tmp_path / "fig5.png")
    image = imread(path)
    assert image.ndim == 3 and image.shape[0] > 300 and image.shape[1] > 300


def test_a_problems_table_leaves_out_the_margins_only_other_problems_have():
    table = pd.DataFrame(
        {
            "problem": ["burgers", "satellite", "satellite"],
            "margin_delay": [0.5, 5.0, np.nan],
            "margin_nu_down": [0.09, np.nan, np.nan],
            "margin_input_gain_down": [0.56, 0.65, 0.63],
            "u_relative_mean_l2": [0.2, np.nan, np.nan],
        }
    )
    satellite = problem_trials(table, "satellite")
    assert list(satellite.columns) == [
        "problem",
        "margin_delay",
        "margin_input_gain_down",
        "u_relative_mean_l2",  # not a margin: kept, empty or not
    ]
    assert list(satellite.index) == [1, 2]
    assert list(problem_trials(table, "burgers").columns) == list(table.columns)


def test_a_table_mixing_protocols_is_refused():
    """Two trials of one architecture, size and seed (another study's runs in the store) would
    be counted twice; the committed experiments hold one each."""
    table = pd.DataFrame(
        {"arch": ["u_nn", "u_nn", "lqr"], "ntraj": [128, 64, 128], "seed": [1, 1, 0]}
    ).assign(key=["a", "b", "c"])
    check_one_protocol(table)
    mixed = pd.concat([table, table.iloc[[0]].assign(key="d")])
    with pytest.raises(SettingsError, match="u_nn at 128 trajectories seed 1"):
        check_one_protocol(mixed)
    check_one_protocol(pd.concat([table, table.iloc[[0]]]))  # the same trial twice: one key
    for problem in ("burgers", "van_der_pol", "satellite"):
        check_one_protocol(pd.read_csv(ROOT / "experiments" / problem / "results.csv"))


def test_margin_summary_is_over_the_stable_trials_and_its_cost_over_all():
    table = pd.DataFrame(
        {
            "arch": ["u_qrnet"] * 3 + ["u_nn"] * 2 + ["qrnet"],
            "ntraj": [8] * 6,
            "seed": [0, 1, 2, 0, 1, 0],
            "mc_stable": [1.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            "margin_noise": [0.1, 0.3, 0.0, 0.0, 0.0, 0.2],
            "margin_nu_down": [0.05, 0.05, 0.0, 0.0, 0.0, 0.07],
            "margin_delay": [0.5, 0.7, 0.0, 0.0, 0.0, 0.6],
            "seconds_robustness": [40.0, 60.0, 3.0, 2.0, 4.0, 1500.0],
            "u_relative_mean_l2": [0.01] * 6,
        }
    )
    summary = margin_summary(table).set_index("arch")
    assert list(summary.columns[3:9:3]) == ["margin_delay", "margin_noise"]  # timing first
    u = summary.loc["u_qrnet"]
    assert (u["trials"], u["mc_stable"]) == (3, 2)
    assert (u["margin_delay"], u["margin_delay_min"], u["margin_delay_max"]) == (0.6, 0.5, 0.7)
    assert (u["seconds_robustness"], u["seconds_robustness_max"]) == (40.0, 60.0)  # all three
    assert np.isnan(summary.loc["u_nn", "margin_delay"])
    assert summary.loc["u_nn", "seconds_robustness"] == 3.0
    rows = {
        line.split(" | ")[0]: line for line in margin_markdown(summary.reset_index()).splitlines()
    }
    assert rows["| u_qrnet n8"] == (
        "| u_qrnet n8 | 3 | 2 | 0.6 [0.5, 0.7] | 0.2 [0.1, 0.3] | 0.05 | 40 [3, 60] |"
    )
    assert rows["| u_nn n8"].endswith("| 0 | — | — | — | 3 [2, 4] |")
    assert rows["| qrnet n8"].endswith("| 1500 |")
    assert margin_summary(table.drop(columns=[c for c in table if "margin" in c])).empty


def test_margin_figures_show_each_margin_with_lqrs_line(store):
    _, tracker = store
    table = results_table(tracker)
    assert margin_figures(table) == {}  # the paper's trials have no margins
    table = table.assign(
        margin_delay=np.where(table["arch"] == "lqr", 0.4, 0.1 + table["seed"]),
        margin_mu_down=np.nan,  # never measured: no figure
        margin_b_up=0.25,
    )
    figures = margin_figures(table)
    assert set(figures) == {"margin_delay", "margin_b_up"}
    ax = figures["margin_delay"].axes[0]
    assert sum(len(c.get_offsets()) for c in ax.collections) == len(ARCHS) * len(SIZES) * len(SEEDS)
    assert [ln.get_ydata()[0] for ln in ax.lines if ln.get_linestyle() == "--"] == [0.4]
    assert figures["margin_b_up"].axes[0].get_ylabel() == (
        "largest stable relative deviation of b (+)"
    )


@pytest.mark.slow
def test_the_cli_writes_tables_and_figures(store, tmp_path):
    root, _ = store
    env = {**os.environ, "MLFLOW_DISABLE_TELEMETRY": "true"}
    out = tmp_path / "out"
    command = [
        sys.executable,
        "-m",
        "src.analysis",
        f"tracking.uri=sqlite:///{root}/mlflow.db",
        f"out_dir={out}",
    ]
    done = subprocess.run(command, cwd=tmp_path, env=env, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr[-3000:]
    assert f"{len(ARCHS) * len(SIZES) * len(SEEDS) + 1} trials" in done.stdout
    names = {p.name for p in out.iterdir() if p.is_file()}
    folders = {p.name for p in out.iterdir() if p.is_dir()}
    assert folders == {"metrics"}  # dvc metrics show's rows: one file per architecture
    rows = {p.name for p in (out / "metrics").iterdir()}
    assert rows == {f"{arch}.json" for arch in ARCHITECTURES} | {"claims.json"}
    assert names == {
        "results.csv",
        "training_time.csv",
        "summary.csv",
        "metrics.json",
        "claims.md",
        "claims.json",
        "fig1_closed_loop.png",  # saying why there is no example: these runs have no models
        "fig2_training_time.png",
        "fig3_eigenvalues.png",
        "fig4_final_state.png",
        "fig5_suboptimality.png",
    }
    assert len(pd.read_csv(out / "results.csv")) == len(ARCHS) * len(SIZES) * len(SEEDS) + 1
    headline = json.loads((out / "metrics.json").read_text())
    assert set(headline) == {*ARCHS, "lqr", "claims"}
    tracker = Tracker(TrackingSettings(f"sqlite:///{root}/mlflow.db"), create=False)
    (analysis,) = tracker.runs_of_kind("analysis")  # the outputs, logged in the store
    logged = {a.path for a in tracker.client.list_artifacts(analysis.info.run_id)}
    assert logged == names
    other = subprocess.run(
        [*command, "problem=van_der_pol"], cwd=tmp_path, env=env, capture_output=True, text=True
    )
    assert other.returncode == 2
    assert "problem: no finished trials of 'van_der_pol'" in other.stderr

    # the claims' thresholds are settings (tests/test_claims.py: what they decide), checked
    bad = subprocess.run(
        [*command[:-1], f"out_dir={tmp_path / 'bad'}", "claims.alpha=2"],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
    )
    assert bad.returncode == 2 and "claims.alpha: must lie in (0, 1)" in bad.stderr
    assert not (tmp_path / "bad").exists()


@pytest.mark.slow
def test_trials_from_edited_code_are_aggregated_only_when_allowed(tmp_path):
    """Trials from edited code are refused, exit 2 naming ``allow_edited_code``, nothing
    written; settings edits are not code edits; allowed, the claims report counts them."""
    tracker = Tracker(TrackingSettings(f"sqlite:///{tmp_path}/mlflow.db", "qrlab"))
    _fill(tracker)
    settings_only = {**CLEAN, DIRTY_TAG: "True", EDITED_TAG: "conf/experiment/x.yaml"}
    with tracker.start("u_qrnet-32-0", "u_qrnet-32-0", settings_only) as run:
        run.log_params({"arch": {"name": "u_qrnet"}, "problem": {"name": "burgers"}})
        run.log_params({"ntraj": 32, "seed": 0})
        run.log_metrics(_metrics("u_qrnet", 32, 0))
    table = results_table(tracker)
    assert set(table["code"]) == {"clean", "settings"}
    env = {**os.environ, "MLFLOW_DISABLE_TELEMETRY": "true"}
    command = [sys.executable, "-m", "src.analysis", f"tracking.uri=sqlite:///{tmp_path}/mlflow.db"]

    def analysis(out, *more):
        return subprocess.run(
            [*command, f"out_dir={out}", *more],
            cwd=tmp_path,
            env=env,
            capture_output=True,
            text=True,
        )

    done = analysis(tmp_path / "settings")
    assert done.returncode == 0, done.stderr[-2000:]
    claims = (tmp_path / "settings" / "claims.md").read_text()
    assert "Trials: 18 from commit c0ffeec0ffee, 1 with settings edited" in claims
    edited = {**CLEAN, DIRTY_TAG: "True", EDITED_TAG: "conf/a.yaml\nsrc/models/qrnet.py"}
    with tracker.start("u_qrnet-32-1", "u_qrnet-32-1", edited) as run:
        run.log_params({"arch": {"name": "u_qrnet"}, "problem": {"name": "burgers"}})
        run.log_params({"ntraj": 32, "seed": 1})
        run.log_metrics(_metrics("u_qrnet", 32, 1))
    refused = analysis(tmp_path / "refused")
    assert refused.returncode == 2
    assert refused.stderr.startswith("invalid settings: allow_edited_code: 1 of 19 trials")
    assert "u_qrnet-32-1 the first (c0ffeec0ffee with edits)" in refused.stderr
    assert not (tmp_path / "refused").exists()
    assert len(tracker.runs_of_kind("analysis")) == 1  # the first aggregation's only
    allowed = analysis(tmp_path / "allowed", "allow_edited_code=true")
    assert allowed.returncode == 0, allowed.stderr[-2000:]
    claims = (tmp_path / "allowed" / "claims.md").read_text()
    assert (
        "Trials: 19 from commit c0ffeec0ffee, 1 with settings edited (their params say how), "
        "1 from edited code." in claims
    )
    bad = analysis(tmp_path / "bad", "allow_edited_code=maybe")
    assert bad.returncode == 2 and "allow_edited_code" in bad.stderr


def test_fig1_shows_the_most_accurate_failing_plain_network():
    """The paper's Fig. 1: a V-NN or u-NN (no LQR term) that fails the Monte Carlo test, the
    most accurate such; without one, the least stable model of any kind."""
    rows = [
        ("u_qrnet", 0.0, 1e-4, 50.0),  # the least stable, but it has an LQR term
        ("v_nn", 0.0, 3e-2, 5.0),
        ("u_nn", 0.0, 1e-2, 2.0),  # the most accurate failing plain network
        ("u_nn", 1.0, 1e-3, 1e-6),  # more accurate, but stable
        ("lqr", 1.0, 0.5, 1e-7),
    ]
    table = pd.DataFrame(
        rows, columns=["arch", "mc_stable", "u_relative_mean_l2", "worst_final_norm"]
    )
    assert example_run(table).name == 2
    assert example_run(table[table["arch"] != "u_nn"]).name == 1
    assert example_run(table[~table["arch"].isin(["u_nn", "v_nn"])]).name == 0
    assert example_run(table.drop(columns="mc_stable")).name == 0


def test_the_closed_loop_figure_draws_the_optimal_trajectory_beside_it():
    t = np.linspace(0.0, 2.0, 7)
    x = np.outer(np.exp(-t), np.arange(1.0, 5.0))
    u = np.stack([np.sin(t)], axis=1)
    t_opt = np.linspace(0.0, 3.0, 5)
    x_opt, u_opt = np.outer(np.exp(-2 * t_opt), np.ones(4)), np.cos(t_opt)[:, None]
    nodes = np.cos(np.pi * np.arange(1, 5) / 5)
    fig = closed_loop_figure(t, x, u, nodes, optimal=(t_opt, x_opt, u_opt), norm=None)
    top, norms, controls, _ = fig.axes
    assert top.collections  # the heat map
    feedback, optimal = norms.lines
    np.testing.assert_allclose(feedback.get_ydata(), np.linalg.norm(x, axis=1))
    np.testing.assert_allclose(optimal.get_xdata(), t_opt)
    np.testing.assert_allclose(optimal.get_ydata(), 2.0 * np.exp(-2 * t_opt))
    assert norms.get_yscale() == "log" and norms.get_ylabel() == "‖x(t)‖"
    assert [line.get_label() for line in controls.lines] == ["u1, feedback", "u1, optimal"]
    np.testing.assert_allclose(controls.lines[1].get_ydata(), u_opt[:, 0])
    weighted = closed_loop_figure(t, x, u, optimal=(t_opt, x_opt, u_opt), norm=lambda s: s[:, 0])
    np.testing.assert_allclose(weighted.axes[1].lines[0].get_ydata(), x[:, 0])


def test_the_closed_loop_figure_draws_the_state_over_space_and_time():
    t = np.linspace(0.0, 2.0, 7)
    x = np.outer(np.exp(-t), np.arange(1.0, 5.0))  # 4 states
    u = np.stack([np.sin(t), np.cos(t)], axis=1)
    nodes = np.cos(np.pi * np.arange(1, 5) / 5)  # descending, as the Chebyshev nodes
    fig = closed_loop_figure(t, x, u, nodes, title="example")
    top, bottom, _ = fig.axes  # the heat map, the control, the colour bar
    mesh = top.collections[0].get_array()
    assert mesh.shape == (len(nodes) + 2, len(t))  # the two zero boundary values added
    np.testing.assert_allclose(mesh[[0, -1]], 0.0)
    np.testing.assert_allclose(mesh[1:-1], x[:, ::-1].T)  # rows sorted by increasing ξ
    assert len(bottom.lines) == 2 and top.get_title() == "example"
    lines = closed_loop_figure(t, x, u).axes[0].lines
    assert len(lines) == 4  # without nodes: one line per state
    assert [line.get_label() for line in lines] == ["x1", "x2", "x3", "x4"]
    named = closed_loop_figure(t, x, u, state_names=("q0", "q1", "ω1", "ω2")).axes[0].lines
    assert [line.get_label() for line in named] == ["q0", "q1", "ω1", "ω2"]
    np.testing.assert_array_equal(named[2].get_ydata(), x[:, 2])


def test_replaying_a_run_reproduces_its_worst_monte_carlo_trajectory(tmp_path):
    tracker = Tracker(TrackingSettings(f"sqlite:///{tmp_path}/mlflow.db"))
    spec = small_trial_spec("u_nn", seed=0, max_iter=20, test_ntraj=4, mc_count=5)
    outcome = run_trial(
        spec, tracker, TrialRuntime(tmp_path / "cache", tmp_path / "models", progress=False)
    )
    table = results_table(tracker)
    row = least_stable_run(table)
    assert row["run_id"] == outcome.run_id
    source = example_source(row, tracker, None, tmp_path / "kept", tmp_path / "work")
    example = replay(source)
    result = json.loads(
        Path(
            tracker.client.download_artifacts(outcome.run_id, "result.json", str(tmp_path))
        ).read_text()
    )
    final_norms = result["monte_carlo"]["final_norm"]
    assert example.index == int(np.argmax(final_norms))
    replayed = example.problem.norm(example.trajectory.x[-1])[0]
    assert replayed == pytest.approx(final_norms[example.index], rel=1e-8)
    np.testing.assert_allclose(example.trajectory.x[0], result["monte_carlo"]["x0"][example.index])
    # beside it the optimal open loop from the same IC: the Monte Carlo set's optimal cost
    optimal = example.optimal
    np.testing.assert_array_equal(optimal.x[0], example.trajectory.x[0])
    assert optimal.V[0] == pytest.approx(result["monte_carlo"]["V0"][example.index], rel=1e-6)
    assert example.problem.norm(optimal.x[-1])[0] < 1e-2 * example.problem.norm(optimal.x[:1])[0]
    assert replay(source, optimal=False).optimal is None
    # its record and the kept model replay it without the store
    kept = keep_model(source, tmp_path / "kept")
    assert [p.name for p in (tmp_path / "kept").iterdir()] == [kept.name]
    export_records(tracker, tmp_path / "records")
    again = example_source(row.drop("run_id"), None, tmp_path / "records", kept.parent, tmp_path)
    assert again.model == kept
    np.testing.assert_array_equal(replay(again).trajectory.x, example.trajectory.x)
    empty = tracker.client.create_run(tracker.experiment_id).info.run_id
    with pytest.raises(ValueError, match="no readable artifacts"):
        example_source(
            row.copy().set_axis(row.index).where(row.index != "run_id", empty),
            tracker,
            None,
            tmp_path / "kept",
            tmp_path,
        )
    with pytest.raises(ValueError, match="neither a record nor a run"):
        example_source(row.drop("run_id"), None, tmp_path / "none", tmp_path, tmp_path)


def test_an_architecture_keeps_its_style_in_every_figure(store):
    _, tracker = store
    table = results_table(tracker)
    everything = eigenvalue_figure(table).axes[0]
    only_u_qrnet = eigenvalue_figure(table[table["arch"] != "v_nn"]).axes[0]

    def style(ax, label):
        (points,) = [c for c in ax.collections if c.get_label() == label]
        return tuple(points.get_facecolor()[0]), points.get_paths()[0].vertices.tobytes()

    assert style(everything, "u-QRnet") == style(only_u_qrnet, "u-QRnet")
    assert style(everything, "u-QRnet") != style(everything, "V-NN")


def test_the_training_clock_is_cpu_then_wall_then_none():
    from src.analysis import architecture_summary, training_clock

    rows = pd.DataFrame(
        {
            "arch": ["u_qrnet", "lqr"],
            "ntraj": [8, 8],
            "train_seconds": [2.0, 0.0],
            "train_cpu_seconds": [1.5, np.nan],  # LQR is not trained: not asked for
            "u_relative_mean_l2": [0.1, 0.2],
            "locally_stable": [1.0, 1.0],
            "mc_stable": [1.0, 1.0],
            "mean_percent_extra_cost": [1.0, 8.0],
        }
    )
    assert training_clock(rows) == "train_cpu_seconds"
    assert training_clock(rows.assign(train_cpu_seconds=np.nan)) == "train_seconds"
    # a model reused from a trial stopped after training has no time at all: left out
    untimed = rows.iloc[[0]].assign(train_seconds=np.nan, train_cpu_seconds=np.nan)
    with_reused = pd.concat([rows, untimed], ignore_index=True)
    assert training_clock(with_reused) == "train_cpu_seconds"
    assert architecture_summary(with_reused)["median_train_seconds"].tolist()[-1] == 1.5
    reused = rows.drop(columns=["train_seconds", "train_cpu_seconds"])
    assert training_clock(reused) is None
    assert architecture_summary(reused)["median_train_seconds"].isna().all()
