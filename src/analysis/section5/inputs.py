"""What section 5's analysis reads (:mod:`src.analysis.section5.__main__`): its settings
(``conf/max_error.yaml``), the experiment's trial records, each record's model file, and the
rows an earlier run made with the same settings (a rerun resumes)."""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import pandas as pd

from src.keys import digest
from src.models import ARCHITECTURES
from src.models.io import MODEL_SUFFIX
from src.settings import check_known, check_value, setting_error
from src.tracking import Tracker
from src.tracking.records import read_records

#: The settings of ``conf/max_error.yaml``.
SETTINGS = ("problem", "tracking", "paths", "radii", "theta", "curve_seed", "search", "out_dir")
SEARCH_SETTINGS = ("budget", "seeds", "sizes", "model_seed", "archs", "radius")
#: The search settings that decide a searched model's rows (the rest choose the models).
SEARCH_METHOD = ("budget", "seeds", "radius")
#: The sweep's settings an experiment brings beside its problem and records folder, not read
#: here: the records name the problem's parameters, the solver and the test set.
EXPERIMENT_SETTINGS = ("eval", "train", "progress", "n_jobs", "threads", "require_clean_tree")


def check_settings(params: Mapping[str, Any]) -> dict[str, Any]:
    """The analysis's own settings checked by type and value, the radii sorted; a refused
    one is a :class:`~src.settings.SettingsError` naming it."""
    radii = check_value(params["radii"], list[float], "radii")
    if not radii or any(r <= 0 for r in radii):
        raise setting_error("radii", f"must be a non-empty list of positive radii, got {radii}")
    theta = check_value(params["theta"], float, "theta")
    if not 0.0 < theta < 1.0:
        raise setting_error("theta", f"must lie in (0, 1), got {theta}")
    seed = check_value(params["curve_seed"], int | None, "curve_seed")
    if seed is not None and seed < 0:
        raise setting_error("curve_seed", f"must be a non-negative integer or null, got {seed}")
    search = params["search"]
    if not isinstance(search, Mapping):
        raise setting_error("search", f"must be a mapping, got {search!r}")
    check_known(search, SEARCH_SETTINGS, "search")
    budget = check_value(search["budget"], int, "search.budget")
    if budget < 0:
        raise setting_error("search.budget", f"must be a non-negative integer, got {budget}")
    seeds = check_value(search["seeds"], list[int], "search.seeds")
    sizes = check_value(search["sizes"], list[int], "search.sizes")
    model_seed = check_value(search["model_seed"], int, "search.model_seed")
    archs = check_value(search["archs"], list[str] | None, "search.archs")
    unknown = sorted(set(archs or ()) - set(ARCHITECTURES))
    if unknown:
        raise setting_error(
            "search.archs",
            f"unknown architectures {unknown}; available: {', '.join(sorted(ARCHITECTURES))}",
        )
    search_radius = check_value(search["radius"], float | None, "search.radius")
    if search_radius is not None and search_radius <= 0:
        raise setting_error("search.radius", f"must be positive or null, got {search_radius}")
    if budget and not seeds:
        raise setting_error("search.seeds", "a search needs at least one seed")
    return {
        "radii": sorted(set(radii)),
        "theta": theta,
        "curve_seed": seed,
        "search": {
            "budget": budget,
            "seeds": seeds,
            "sizes": sizes,
            "model_seed": model_seed,
            "archs": archs,
            "radius": search_radius,
        },
    }


def trained_records(records_dir: Path, problem: str) -> list[dict[str, Any]]:
    """The records of ``problem``'s trained models; they must share one test set (one
    experiment), whose solver and evaluation settings the analysis then reads from them."""
    records = [
        r
        for r in read_records(records_dir)
        if r["params"]["problem"]["name"] == problem and r["params"]["arch"]["name"] != "lqr"
    ]
    if not records:
        raise setting_error("paths.records_dir", f"no trained models of {problem!r} there")
    test_sets = {json.dumps(test_set_of(r), sort_keys=True) for r in records}
    if len(test_sets) > 1:
        raise setting_error(
            "paths.records_dir",
            f"its {problem} records use {len(test_sets)} different test sets (problem, solver "
            "or eval.test_seed/test_ntraj): analyse one experiment's records at a time",
        )
    return records


def test_set_of(record: Mapping[str, Any]) -> dict[str, Any]:
    p = record["params"]
    return {
        "problem": p["problem"],
        "solver": p["solver"],
        "seed": p["eval"]["test_seed"],
        "ntraj": p["eval"]["test_ntraj"],
    }


def model_file(
    record: Mapping[str, Any], models_dir: Path, tracker: Tracker | None, work: Path
) -> Path | None:
    """The trained model of ``record``: ``<models_dir>/<name>-<model key>.safetensors`` (the model
    key is the digest of the trial's params less its evaluation), else its run's artifact."""
    identity = {k: v for k, v in record["params"].items() if k != "eval"}
    path = models_dir / f"{record['name']}-{digest(identity)}{MODEL_SUFFIX}"
    if path.exists():
        return path
    run_id = record.get("run_id")
    if tracker is None or not run_id:
        return None
    try:
        folder = tracker.client.download_artifacts(run_id, "model", str(work / record["key"]))
    except Exception:  # the store's errors vary by backend; all mean "not there"
        return None
    files = list(Path(folder).glob(f"*{MODEL_SUFFIX}"))
    return files[0] if len(files) == 1 else None


def earlier_rows(path: Path, settings_key: str) -> dict[str, list[dict[str, Any]]]:
    """The rows of an earlier table (``prediction.csv``, ``search.csv``) made with the same
    settings, by trial key."""
    if not path.exists():
        return {}
    table = pd.read_csv(path)
    if "settings" not in table or "key" not in table:
        return {}
    rows: dict[str, list[dict[str, Any]]] = {}
    for _, row in table[table["settings"] == settings_key].iterrows():
        rows.setdefault(row["key"], []).append(row.to_dict())
    return rows


def rows_of(by_key: Mapping[str, list[dict[str, Any]]], keys: list[str]) -> pd.DataFrame:
    """The rows of ``by_key`` in the order of ``keys``."""
    return pd.DataFrame([row for key in keys for row in by_key.get(key, [])])
