"""The guard of the keys' rule "a result-changing change bumps the version".

A small fixed trial (Van der Pol, two architectures) is run from scratch and its metrics and
data compared with ``tests/data/golden_trial.json``. Trial and dataset keys hold settings,
not code, so a code change that changes results must bump ``TRIAL_VERSION`` (src/trial/spec.py)
or, for the data, ``FORMAT_VERSION`` (src/data/dataset.py): otherwise finished runs and cached
sets computed by the old code would be served as if current. This test fails when the
numbers change while the versions do not.

After a deliberate change: bump the version, then regenerate the file with
``QRLAB_UPDATE_GOLDEN=1 pytest tests/test_golden.py`` (refused while the versions and the
trial's settings are those of the file).
"""

import json
import os
from pathlib import Path

import numpy as np
import pytest

from src.data import dataset as data_format
from src.data.indirect import IndirectSettings
from src.evaluation import EvaluationSpec
from src.simulation.simulate import SimulationSettings
from src.tracking import Tracker, TrackingSettings
from src.training import TrainSettings
from src.trial import TRIAL_VERSION, TrialRuntime, TrialSpec, run_trial

GOLDEN = Path(__file__).resolve().parent / "data" / "golden_trial.json"
#: Agreement asked of a rerun on another machine: BLAS kernels differ by CPU (OpenBLAS picks
#: them at run time), and their rounding moves the solved data by about 1e-8 relative and,
#: through 30 L-BFGS iterations and a closed loop integrated to t = 150, the metrics by up to
#: 2e-5 (the worst final norm of an unstable model). A change of the code's results moves
#: them by far more. Quantities at round-off level agree to ``ATOL``.
RTOL_DATA = 1e-6
RTOL_METRICS = 1e-4
ATOL = 1e-12
PROBLEM = {"name": "van_der_pol", "mu": 2.0, "b": 1.5, "u_max": 1.0, "x_bounds": [3.0, 4.0]}
ARCHS = {
    "u_qrnet": {"name": "u_qrnet", "hidden_layers": 2, "neurons": 8},
    "qrnet": {"name": "qrnet", "hidden_layers": 2, "neurons": 8, "value_weight": 0.2},
}


def _spec(arch: str) -> TrialSpec:
    """Every setting written out, so that a changed default elsewhere does not move it."""
    return TrialSpec(
        problem=PROBLEM,
        arch=ARCHS[arch],
        ntraj=3,
        seed=1,
        train=TrainSettings(
            max_iter=30, ftol=2.220446049250313e-09, gtol=1e-12, history=10, dtype="float64"
        ),
        solver=IndirectSettings(tol=1e-5, horizon_initial=20.0, horizon_max=120.0),
        evaluation=EvaluationSpec(
            test_ntraj=4, test_seed=0, mc_count=4, mc_radius=1.2, mc_seed=0,
            simulation=SimulationSettings(
                t_final=150.0, f_tol=1e-5, divergence_norm=100.0, rtol=1e-8, atol=1e-10,
                loose_after=150.0, loose_rtol=1e-5, loose_atol=1e-7, max_steps=100_000,
            ),
        ),
    )  # fmt: skip


def _data_summary(cache_dir: Path) -> dict:
    """Per assembled set: points, and the sum of each array (what the trial read) with the
    sum of its absolute values (``|x|``), the scale a sum that cancels is compared at."""
    summary = {}
    for path in sorted(cache_dir.rglob("ntraj*.npz")):
        data = data_format.load_dataset(path)
        name = f"{path.parts[-3]}/{path.name}"
        summary[name] = {"n_points": data.n_points}
        for k, v in data.arrays().items():
            summary[name][k] = float(np.sum(v))
            summary[name][f"|{k}|"] = float(np.sum(np.abs(v)))
    return summary


def _close(a, b, rtol: float, scale: float = 0.0) -> bool:
    """Equal to ``rtol`` of the larger or of ``scale`` (a sum's absolute sum), or to ATOL."""
    tolerance = max(rtol * max(abs(a), abs(b), scale), ATOL)
    return a == b or (np.isnan(a) and np.isnan(b)) or abs(a - b) <= tolerance


def _changed(expected: dict, got: dict, rtol: float) -> list[str]:
    keys = sorted(set(expected) | set(got))
    return [
        f"{k}: {expected.get(k)} -> {got.get(k)}"
        for k in keys
        if k not in expected
        or k not in got
        or not _close(expected[k], got[k], rtol, expected.get(f"|{k}|", 0.0))
    ]


@pytest.fixture(scope="module")
def golden_run(tmp_path_factory):
    root = tmp_path_factory.mktemp("golden")
    tracker = Tracker(TrackingSettings(f"sqlite:///{root}/mlflow.db", "golden"))
    trials = {}
    for arch in ARCHS:
        outcome = run_trial(
            _spec(arch), tracker, TrialRuntime(root / "cache", root / "models", progress=False)
        )
        assert outcome.status == "finished", outcome.error
        trials[arch] = {
            "key": outcome.key,
            "metrics": {k: v for k, v in outcome.metrics.items() if "seconds" not in k},
        }
    return {
        "trial_version": TRIAL_VERSION,
        "data_format_version": data_format.FORMAT_VERSION,
        "trials": trials,
        "data": _data_summary(root / "cache"),
    }


def test_results_change_only_with_a_version_bump(golden_run):
    golden = json.loads(GOLDEN.read_text()) if GOLDEN.exists() else None
    stale = (
        golden is None
        or golden["trial_version"] != TRIAL_VERSION
        or golden["data_format_version"] != data_format.FORMAT_VERSION
        or {a: t["key"] for a, t in golden["trials"].items()}
        != {a: t["key"] for a, t in golden_run["trials"].items()}
    )
    if os.environ.get("QRLAB_UPDATE_GOLDEN"):
        if not stale:
            _compare(golden, golden_run)  # same versions and settings: only if unchanged
        GOLDEN.write_text(json.dumps(golden_run, indent=1, sort_keys=True) + "\n")
        return
    assert not stale, (
        f"{GOLDEN.name} is of other versions or settings than the code: regenerate it with "
        "QRLAB_UPDATE_GOLDEN=1 pytest tests/test_golden.py"
    )
    _compare(golden, golden_run)


def _compare(golden: dict, run: dict) -> None:
    data = [
        f"{name} {change}"
        for name in sorted(set(golden["data"]) | set(run["data"]))
        for change in _changed(golden["data"].get(name, {}), run["data"].get(name, {}), RTOL_DATA)
    ]
    assert not data, (
        "the data changed while FORMAT_VERSION (src/data/dataset.py) did not; bump it:\n  "
        + "\n  ".join(data)
    )
    metrics = [
        f"{arch} {change}"
        for arch in golden["trials"]
        for change in _changed(
            golden["trials"][arch]["metrics"], run["trials"][arch]["metrics"], RTOL_METRICS
        )
    ]
    assert not metrics, (
        "the golden trial's metrics changed while TRIAL_VERSION (src/trial/spec.py) did not; bump "
        "it:\n  " + "\n  ".join(metrics)
    )
