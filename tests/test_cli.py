"""Bad input to the CLIs (src.run, src.data, src.analysis, src.analysis.section5,
src.tracking.export), as a user types it: each case must exit with status 2, name the setting
in its message, print no traceback, and leave nothing behind — no MLflow store or run, no data
set, no records, not even Hydra's folder. Real subprocesses, several at once."""

import os
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from src.tracking import Tracker, TrackingSettings

ROOT = Path(__file__).resolve().parents[1]
#: Seconds a case may take: refusing a setting takes a few (imports); work would take more.
TIMEOUT = 120
#: Small settings every src.run / src.data case starts from (nothing heavy would run anyway).
BASE = {
    "src.run": ["problem=van_der_pol", "ntraj=3", "eval.test_ntraj=4", "eval.mc_count=4"],
    "src.data": ["problem=van_der_pol", "ntraj=2"],
    "src.analysis": [],
    "src.tracking.export": ["--out", "trials"],
    "src.analysis.section5": [],
}
#: (CLI, overrides, what the message must name, the store the case starts with).
CASES = [
    ("src.run", ["seed=1.5"], "seed", None),
    ("src.run", ["ntraj=8.5"], "ntraj", None),
    ("src.run", ["ntraj=[1,2]"], "ntraj", None),
    ("src.run", ["seed=null"], "seed", None),
    ("src.run", ["eval.mc_count=2.5"], "eval.mc_count", None),
    ("src.run", ["eval.mc_radius=abc"], "eval.mc_radius", None),
    ("src.run", ["train.max_iter=1.5"], "train.max_iter", None),
    ("src.run", ["+foo=1"], "foo", None),
    ("src.run", ["eval.simulation.max_steps=0"], "eval.simulation.max_steps", None),
    ("src.run", ["eval.simulation.rtol=-1"], "eval.simulation.rtol", None),
    ("src.run", ["solver.steady_tol=-1"], "solver.steady_tol", None),
    ("src.run", ["solver.cut_tol=-1"], "solver.cut_tol", None),
    ("src.run", ["solver.warm_start_rtol=-1"], "solver.warm_start_rtol", None),
    ("src.run", ["solver.intervals=3"], "solver.intervals", None),
    ("src.run", ["problem.mu=abc"], "problem.mu", None),
    ("src.run", ["problem.u_max=0"], "problem.u_max", None),
    ("src.run", ["problem=burgers", "problem.n_states=1"], "problem.n_states", None),
    ("src.run", ["arch.neurons=0"], "neurons", None),
    ("src.run", ["arch.neurons=8.5"], "arch.neurons", None),
    ("src.run", ["arch=resnet"], "arch", None),
    ("src.run", ["threads=0"], "threads", None),
    ("src.run", ["n_jobs=0"], "n_jobs", None),
    ("src.run", ["progress=maybe"], "progress", None),
    ("src.run", ["paths.cache_dir=a_file"], "paths.cache_dir", None),
    ("src.run", ["paths.models_dir=a_file/models"], "paths.models_dir", None),
    ("src.run", ["paths.records_dir=a_file"], "paths.records_dir", None),
    ("src.run", ["tracking.uri=foo://bar"], "tracking.uri", None),
    ("src.run", [], "tracking.uri", "empty"),
    ("src.run", [], "tracking.uri", "truncated"),
    ("src.run", ["problem.u_max=inf"], "problem.u_max", None),
    ("src.run", ["problem.u_max=1e308"], "problem", None),
    ("src.run", ["problem.mu=inf"], "problem.mu", None),
    ("src.run", ["problem.b=0"], "problem", None),
    ("src.run", ["eval.mc_radius=inf"], "eval.mc_radius", None),
    ("src.run", ["train.ftol=inf"], "train.ftol", None),
    ("src.run", ["train.device=tpu"], "train.device", None),
    ("src.run", ["train.device=cuda"], "train.device", None),
    ("src.run", ["seed=18446744073709551616"], "seed", None),
    ("src.run", ["paths.models_dir=/sys/qrlab"], "paths.models_dir", None),
    ("src.run", ["paths.records_dir=/proc/qrlab"], "paths.records_dir", None),
    ("src.run", ["paths.log_dir=a_file"], "paths.log_dir", None),
    ("src.run", ["tracking.uri=a_file"], "tracking.uri", None),
    ("src.run", ["tracking.uri=sqlite:mlflow.db"], "tracking.uri", None),
    ("src.run", ["tracking.uri=http://127.0.0.1:9"], "tracking.uri", None),
    ("src.run", ["tracking.artifact_location=a_file"], "tracking.artifact_location", None),
    ("src.run", ["=3"], "'=3'", None),
    ("src.run", ["-m", "seed=0,1.5"], "seed", None),
    ("src.run", ["-m", "seed=0,1", "paths.sweep_dir=a_file"], "paths.sweep_dir", None),
    ("src.run", ["-m", "seed=0,1", "hydra.launcher.n_jobs=0"], "hydra.launcher.n_jobs", None),
    ("src.run", ["-m", "arch=lqr,u_qrnet", "arch.neurons=8,0"], "neurons", None),
    ("src.run", ["-m", "arch=lqr,u_qrnet"], "tracking.uri", "empty"),
    ("src.data", ["split=../../escape"], "split", None),
    ("src.data", ["ntraj=8.5"], "ntraj", None),
    ("src.data", ["seed=1.5"], "seed", None),
    ("src.data", ["radius=abc"], "radius", None),
    ("src.data", ["radius=-1"], "radius", None),
    ("src.data", ["radius=inf"], "radius", None),
    ("src.data", ["+foo=1"], "foo", None),
    ("src.data", ["solver.steady_tol=-1"], "solver.steady_tol", None),
    ("src.data", ["solver.method=shooting"], "solver.method", None),
    ("src.data", ["problem=satellite", "solver=direct"], "solver.method", None),
    ("src.run", ["problem=satellite", "solver=direct"], "solver.method", None),
    ("src.data", ["paths.cache_dir=a_file"], "paths.cache_dir", None),
    ("src.data", ["n_jobs=1.5"], "n_jobs", None),
    ("src.data", ["-m", "seed=0,1.5"], "seed", None),
    ("src.data", ["experiment=paper_van_der_pol", "seed=3"], "seed", None),
    ("src.data", ["experiment=paper_van_der_pol", "eval.mc_count=1.5"], "eval.mc_count", None),
    ("src.data", ["experiment=paper_van_der_pol", "paths.log_dir=a", "+paths.foo=1"], "foo", None),
    ("src.run", ["-m", "experiment=paper_van_der_pol", "train.max_iter=0"], "max_iter", None),
    ("src.analysis", [], "tracking.uri", None),
    ("src.analysis", ["tracking.experiment=qrlabb"], "tracking.experiment", "valid"),
    ("src.analysis", ["tracking.uri=foo://bar"], "tracking.uri", None),
    ("src.analysis", ["out_dir=a_file"], "out_dir", "valid"),
    ("src.analysis", ["out_dir=/sys/qrlab"], "out_dir", "valid"),
    ("src.analysis", ["+foo=1"], "foo", "valid"),
    ("src.analysis", ["problem=pendulum"], "problem", "valid"),
    ("src.analysis", ["paths.records_dir=a_file"], "paths.records_dir", "valid"),
    ("src.analysis", ["paths.records_dir=bad_records"], "paths.records_dir", "valid"),
    ("src.analysis.section5", ["out_dir=/sys/qrlab"], "out_dir", None),
    ("src.analysis.section5", ["theta=1.5"], "theta", None),
    ("src.analysis.section5", ["paths.records_dir=bad_records"], "paths.records_dir", None),
    (
        "src.tracking.export",
        ["--store", "sqlite:///mlflow.db", "--out", "/proc/qrlab"],
        "--out",
        "valid",
    ),
    ("src.tracking.export", ["--store", "sqlite:///mlflow.db"], "tracking.uri", None),
    ("src.tracking.export", ["--store", "sqlite:///mlflow.db"], "tracking.uri", "empty"),
    (
        "src.tracking.export",
        ["--store", "sqlite:///mlflow.db", "--out", "a_file"],
        "--out",
        "valid",
    ),
]


def _prepare(folder: Path, store: str | None) -> bytes | None:
    """A folder with a plain file ``a_file`` and the store of the case; the store's bytes."""
    folder.mkdir()
    (folder / "a_file").write_text("not a folder")
    (folder / "bad_records").mkdir()
    (folder / "bad_records" / "garbage.json").write_text("not a record")
    db = folder / "mlflow.db"
    if store == "empty":
        db.touch()
    elif store in ("valid", "truncated"):
        Tracker(TrackingSettings(f"sqlite:///{db}", "qrlab"))
        if store == "truncated":
            db.write_bytes(db.read_bytes()[:8192])
    return db.read_bytes() if db.exists() else None


def _run(cli: str, overrides: list[str], cwd: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "MLFLOW_DISABLE_TELEMETRY": "true", "PYTHONPATH": str(ROOT)}
    flags = [o for o in overrides if o == "-m"]
    rest = [o for o in overrides if o != "-m"]
    # an experiment names its own sets: src.data refuses ntraj beside it
    experiment = any(o.startswith("experiment=") for o in rest)
    base = [] if experiment and cli == "src.data" else BASE[cli]
    command = [sys.executable, "-m", cli, *flags, *base, "paths.cache_dir=cache", *rest]
    if cli not in ("src.run", "src.data"):
        command.remove("paths.cache_dir=cache")
    return subprocess.run(
        command, cwd=cwd, env=env, capture_output=True, text=True, timeout=TIMEOUT
    )


@pytest.mark.slow
def test_bad_input_exits_2_naming_the_setting_and_leaves_nothing(tmp_path):
    folders = [tmp_path / f"case{i:02d}" for i in range(len(CASES))]
    stores = [_prepare(f, case[3]) for f, case in zip(folders, CASES, strict=True)]
    with ThreadPoolExecutor(max_workers=4) as pool:
        done = list(
            pool.map(lambda fc: _run(fc[1][0], fc[1][1], fc[0]), zip(folders, CASES, strict=True))
        )
    problems = []
    for folder, (cli, overrides, setting, _), before, result in zip(
        folders, CASES, stores, done, strict=True
    ):
        text = result.stdout + result.stderr
        what = f"{cli} {' '.join(overrides)}"
        if result.returncode != 2:
            problems.append(f"{what}: exit {result.returncode}\n{text[-1500:]}")
        elif setting not in result.stderr:
            problems.append(f"{what}: {setting!r} not named in\n{result.stderr[-800:]}")
        elif "Traceback" in text:
            problems.append(f"{what}: traceback\n{text[-1500:]}")
        db = folder / "mlflow.db"
        if (db.read_bytes() if db.exists() else None) != before:
            problems.append(f"{what}: the store was created or changed")
        if (folder / "cache").exists() or (folder / "data").exists():
            problems.append(f"{what}: data written")
        if (folder / "trials").exists():
            problems.append(f"{what}: records written")
        if list(folder.glob("multirun/*/*/*/0")):
            problems.append(f"{what}: a sweep job started")
        if (folder / "outputs").exists() or (folder / "multirun").exists():
            problems.append(f"{what}: Hydra's folder made for a refused invocation")
    assert not problems, "\n\n".join(problems)


@pytest.mark.parametrize(
    ("config_name", "schema"),
    [
        ("config", "src.schema:RunConfig"),
        ("data", "src.schema:DataConfig"),
        ("analysis", "src.schema:AnalysisConfig"),
        ("max_error", "src.analysis.section5.inputs:MaxErrorConfig"),
    ],
)
def test_each_config_s_top_level_is_its_settings_dataclass(config_name, schema):
    """The dataclass is the one list of a config's top-level keys: the composed config holds
    exactly its required fields, a key more or less is refused by name, a group that is not a
    group and a scalar of the wrong type too."""
    import dataclasses
    import importlib

    from src.config import compose_config, config_dict
    from src.settings import SettingsError, top_level_settings

    module, name = schema.split(":")
    cls = getattr(importlib.import_module(module), name)
    params = config_dict(compose_config(config_name, []))
    required = {f.name for f in dataclasses.fields(cls) if f.default is dataclasses.MISSING}
    assert set(params) == required
    top_level_settings(cls, params)
    with pytest.raises(SettingsError, match=r"^unknown top-level settings: foo \(known: "):
        top_level_settings(cls, {**params, "foo": 1})
    with pytest.raises(SettingsError, match=r"^missing top-level settings: paths$"):
        top_level_settings(cls, {k: v for k, v in params.items() if k != "paths"})
    with pytest.raises(SettingsError, match=r"^paths: must be a group of settings, got 3"):
        top_level_settings(cls, {**params, "paths": 3})
    scalar = next(k for k, v in params.items() if isinstance(v, bool | int | float | str))
    with pytest.raises(SettingsError, match=rf"^{scalar}: must be"):
        top_level_settings(cls, {**params, scalar: [1]})
