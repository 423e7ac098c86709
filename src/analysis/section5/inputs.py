"""What section 5's analysis reads (:mod:`src.analysis.section5.__main__`): its settings
(``conf/max_error.yaml``), the experiment's trial records, each record's model file, and the
rows an earlier run made with the same settings (a rerun resumes)."""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import pandas as pd

from src.keys import digest
from src.models import ARCHITECTURES
from src.models.io import MODEL_SUFFIX
from src.settings import check_fields, require, setting_error, settings_from_dict
from src.tracking import Tracker
from src.tracking.records import readable_records


@dataclass(frozen=True)
class SearchSettings:
    """The worst-case error search (``search``, :mod:`src.analysis.section5.worst_case`):
    ``budget`` open-loop solves per search and per sampling (0: no search), from each of
    ``seeds``, on the sphere of ``radius`` (None: the records' Monte Carlo radius); the models
    searched are those of sizes ``sizes``, seed ``model_seed`` and architectures ``archs``
    (None: every one)."""

    config_path: ClassVar[str] = "search"
    budget: int
    seeds: list[int]
    sizes: list[int]
    model_seed: int
    archs: list[str] | None
    radius: float | None

    def __post_init__(self) -> None:
        check_fields(self)
        require(self.budget >= 0, self, "budget", "must be a non-negative integer")
        unknown = sorted(set(self.archs or ()) - set(ARCHITECTURES))
        if unknown:
            raise setting_error(
                "search.archs",
                f"unknown architectures {unknown}; available: {', '.join(sorted(ARCHITECTURES))}",
            )
        require(self.radius is None or self.radius > 0, self, "radius", "must be positive or null")
        if self.budget and not self.seeds:
            raise setting_error("search.seeds", "a search needs at least one seed")

    def method(self) -> dict[str, Any]:
        """The settings that decide a searched model's rows (the others choose the models)."""
        return {"budget": self.budget, "seeds": self.seeds, "radius": self.radius}

    def searches(self, record: Mapping[str, Any]) -> bool:
        """Whether the model of ``record`` is one to search."""
        p = record["params"]
        return (
            bool(self.budget)
            and p["ntraj"] in self.sizes
            and p["seed"] == self.model_seed
            and (self.archs is None or p["arch"]["name"] in self.archs)
        )


@dataclass(frozen=True)
class Section5Settings:
    """What the analysis judges with: the balls ``B_r`` of the lemma (``radii``, sorted, in
    the problem's norm), ``θ`` of the ultimate bound error condition, the seed whose models
    get δ_N-against-N figures (None: none) and the search."""

    config_path: ClassVar[str] = ""
    radii: list[float]
    theta: float
    curve_seed: int | None
    search: SearchSettings

    def __post_init__(self) -> None:
        check_fields(self)
        positive = bool(self.radii) and all(r > 0 for r in self.radii)
        require(positive, self, "radii", "must be a non-empty list of positive radii")
        object.__setattr__(self, "radii", sorted(set(self.radii)))
        require(0.0 < self.theta < 1.0, self, "theta", "must lie in (0, 1)")
        seed_ok = self.curve_seed is None or self.curve_seed >= 0
        require(seed_ok, self, "curve_seed", "must be a non-negative integer or null")


@dataclass(frozen=True)
class MaxErrorConfig(Section5Settings):
    """The top-level keys of ``conf/max_error.yaml``: the analysis's settings, whose records
    (``problem``, only its name; ``paths``) and where the results go; then what an experiment
    brings from its sweep beside them, not read here (the records name the problem's
    parameters, the solver and the test set)."""

    problem: dict[str, Any]
    tracking: dict[str, Any]
    paths: dict[str, Any]
    out_dir: str
    eval: dict[str, Any] | None = None
    train: dict[str, Any] | None = None
    progress: bool | None = None
    n_jobs: int | None = None
    threads: int | None = None
    require_clean_tree: bool | None = None


def check_settings(params: Mapping[str, Any]) -> Section5Settings:
    """The analysis's own settings (``radii``, ``theta``, ``curve_seed``, ``search``) checked
    by type and value; a refused one is a :class:`~src.settings.SettingsError` naming it."""
    return settings_from_dict(Section5Settings, params, "top-level")


def trained_records(records_dir: Path, problem: str) -> list[dict[str, Any]]:
    """The records of ``problem``'s trained models; they must share one test set (one
    experiment), whose solver and evaluation settings the analysis then reads from them."""
    records = [
        r
        for r in readable_records(records_dir)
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
