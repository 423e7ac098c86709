"""The top-level keys of each config of ``conf/`` as the settings dataclass that is their one
list (:func:`src.settings.top_level_settings`): :class:`RunConfig` (``config.yaml``),
:class:`DataConfig` (``data.yaml``), :class:`AnalysisConfig` (``analysis.yaml``); section 5's
is :class:`src.analysis.section5.inputs.MaxErrorConfig`. The groups are typed
``dict[str, Any]`` and checked by the objects they build.

Here, not in the commands' own modules: Hydra's joblib workers receive a command's module as
``__main__`` by value, without the names its annotations use.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

from src.analysis.claims import ClaimSettings
from src.settings import check_fields, require, require_workers


@dataclass(frozen=True)
class RunConfig:
    """The top-level keys of ``conf/config.yaml``: its groups (checked by the objects they
    build) and the job's own settings."""

    config_path: ClassVar[str] = ""
    problem: dict[str, Any]
    arch: dict[str, Any]
    solver: dict[str, Any]
    train: dict[str, Any]
    eval: dict[str, Any]
    tracking: dict[str, Any]
    paths: dict[str, Any]
    ntraj: int
    seed: int
    threads: int
    n_jobs: int
    progress: bool
    require_clean_tree: bool
    sampling: dict[str, Any] | None = None

    def __post_init__(self) -> None:
        check_fields(self)
        require(self.threads >= 1, self, "threads", "must be at least 1")
        require_workers(self)


@dataclass(frozen=True)
class DataConfig:
    """The top-level keys of ``conf/data.yaml``: the set's problem, solver and cache folder
    (groups, checked by what they build), which set, whether to solve it, and the manifest
    file."""

    config_path: ClassVar[str] = ""
    problem: dict[str, Any]
    solver: dict[str, Any]
    paths: dict[str, Any]
    split: str
    seed: int
    ntraj: int
    radius: float | None
    n_jobs: int
    progress: bool
    solve: bool
    manifest: str | None

    def __post_init__(self) -> None:
        check_fields(self)
        require_workers(self)


@dataclass(frozen=True)
class ExperimentDataConfig(DataConfig):
    """``conf/data.yaml`` with an experiment: ``eval`` names its test and Monte Carlo sets;
    ``train``, ``tracking`` and ``require_clean_tree`` are its sweep's, not read here."""

    eval: dict[str, Any] | None = None
    train: dict[str, Any] | None = None
    tracking: dict[str, Any] | None = None
    require_clean_tree: bool | None = None


@dataclass(frozen=True)
class AnalysisConfig:
    """The top-level keys of ``conf/analysis.yaml``: whose trials (``problem``, only its name
    is read), where they are (``tracking``, ``paths.records_dir``), where the results go, the
    claims check's thresholds, and whether trials of edited code may be aggregated."""

    config_path: ClassVar[str] = ""
    problem: dict[str, Any]
    tracking: dict[str, Any]
    paths: dict[str, Any]
    out_dir: str
    claims: ClaimSettings
    allow_edited_code: bool

    def __post_init__(self) -> None:
        check_fields(self)
