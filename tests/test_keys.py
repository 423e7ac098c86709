"""Keys change exactly when what they name would change: a problem's solver defaults are in
the dataset and trial keys, another method's settings are not (real configs, composed from a
copy of conf/ with one value edited)."""

import json
import shutil
from pathlib import Path

import yaml

from src.config import CONF_DIR, compose_config, solver_settings
from src.data.dataset import DatasetSpec
from src.problems import make_problem, problem_identity
from src.run import spec_from_config

OVERRIDES = ["problem=van_der_pol", "ntraj=3", "eval.test_ntraj=4", "eval.mc_count=4"]


def _edited_conf(tmp_path: Path, relative: str, key: str, value) -> Path:
    """A copy of conf/ whose file ``relative`` has ``key: value``."""
    conf = tmp_path / "conf"
    shutil.copytree(CONF_DIR, conf)
    path = conf / relative
    content = yaml.safe_load(path.read_text())
    path.write_text(yaml.safe_dump({**content, key: value}))
    return conf


def _keys(conf: Path, method: str = "indirect") -> tuple[str, str, str]:
    """(dataset key of the training set, trial key, model key) of the small trial."""
    settings = solver_settings("van_der_pol", method, conf_dir=conf)
    dataset = DatasetSpec(make_problem("van_der_pol"), "train", 0, settings).digest
    spec = spec_from_config(compose_config("config", [*OVERRIDES, f"solver={method}"], conf))
    return dataset, spec.key(), spec.model_key()


def test_a_problems_solver_default_is_in_the_dataset_and_trial_keys(tmp_path):
    base = _keys(CONF_DIR)
    assert solver_settings("van_der_pol").tol == 1e-5  # the problem's own value, resolved
    edited = _keys(_edited_conf(tmp_path, "solver_defaults/indirect/van_der_pol.yaml", "tol", 2e-5))
    assert all(a != b for a, b in zip(base, edited, strict=True))


def test_another_methods_settings_are_in_no_key(tmp_path):
    conf = _edited_conf(tmp_path, "solver/direct.yaml", "horizon", 80.0)
    assert _keys(conf) == _keys(CONF_DIR)  # indirect data, trial and model: unchanged
    assert _keys(conf, "direct") != _keys(CONF_DIR, "direct")  # the direct ones change
    assert "intervals" not in solver_settings("van_der_pol").to_dict()
    # the problem's own direct default (conf/solver_defaults/direct/) wins over the base's
    edited = _edited_conf(tmp_path / "b", "solver/direct.yaml", "intervals", 80)
    assert _keys(edited, "direct") == _keys(CONF_DIR, "direct")


def test_training_precision_and_tolerances_are_in_the_keys():
    """``train.dtype`` names another model (model and trial keys change); the simulator's
    tolerances another evaluation of the same model (the trial key changes, not the model's)."""

    def keys(*extra: str) -> tuple[str, str]:
        spec = spec_from_config(compose_config("config", [*OVERRIDES, *extra]))
        return spec.key(), spec.model_key()

    base = keys()
    other = {"float32": "float64", "float64": "float32"}[compose_config("config").train.dtype]
    precision = keys(f"train.dtype={other}")
    assert precision[0] != base[0] and precision[1] != base[1]
    for override in ("eval.simulation.rtol=1e-6", "eval.simulation.loose_after=150"):
        changed = keys(override)
        assert changed[0] != base[0] and changed[1] == base[1], override


def test_the_committed_protocol_records_keep_their_keys():
    """Burgers records made before ``source_amplitude`` was a parameter (three of the
    protocol's capped run, kept in ``tests/data/legacy_records`` from commit ``17b064d``) are
    the trials their experiment composes today, at the records' iteration cap: an added
    parameter at the value the problem had before it existed leaves every key as it was."""
    records = Path(__file__).parent / "data" / "legacy_records"
    for arch in ("v_nn", "u_qrnet", "lambda_jac_qrnet"):
        path = next(records.glob(f"{arch}-burgers-n8-s1-*.json"))
        cap = json.loads(path.read_text())["params"]["train"]["max_iter"]
        overrides = ["experiment=paper_burgers", f"arch={arch}", "ntraj=8", "seed=1"]
        overrides.append(f"train.max_iter={cap}")
        spec = spec_from_config(compose_config("config", overrides))
        assert spec.problem["source_amplitude"] == 25.0  # conf/problem/burgers.yaml has it
        assert path.stem.endswith(spec.key())


def test_an_added_parameter_is_in_the_keys_only_away_from_its_former_value():
    def dataset_key(**params):
        return DatasetSpec(
            make_problem("burgers", **params), "train", 0, solver_settings("burgers")
        ).digest

    before = "b9b69939a2826965"  # the training sets' key before source_amplitude existed
    assert dataset_key() == dataset_key(source_amplitude=25.0) == before
    assert dataset_key(source_amplitude=30.0) != before
    assert problem_identity(make_problem("burgers").config()) == {
        "name": "burgers",
        "n_states": 64,
        "nu": 0.02,
        "beta": 0.1,
        "n_modes": 10,
    }
