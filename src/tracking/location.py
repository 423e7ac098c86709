"""Where runs go: the ``tracking`` settings (an MLflow tracking URI, the experiment, the
artifact root) and the check of an SQLite store before any work."""

from __future__ import annotations

import contextlib
import sqlite3
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar
from urllib.parse import urlparse

from src.settings import check_fields, setting_error, settings_from_dict

#: URI schemes MLflow has tracking stores for.
_SCHEMES = ("sqlite", "file", "http", "https", "postgresql", "mysql", "mssql", "databricks")


def tracking_from_config(cfg: Any) -> TrackingSettings:
    """The Hydra ``tracking`` group of ``cfg``, relative paths taken from where the command
    was run."""
    from hydra.utils import to_absolute_path
    from omegaconf import OmegaConf

    params = OmegaConf.to_container(cfg.tracking, resolve=True)
    return TrackingSettings.from_dict(params, to_absolute_path("."))


@dataclass(frozen=True)
class TrackingSettings:
    """Where runs go: ``uri`` (e.g. ``sqlite:///mlflow.db``), the experiment name, and the
    artifact root of a new experiment (``None``: MLflow's default)."""

    config_path: ClassVar[str] = "tracking"

    uri: str
    experiment: str = "qrlab"
    artifact_location: str | None = None

    def __post_init__(self) -> None:
        check_fields(self)
        scheme = urlparse(self.uri).scheme
        if scheme and scheme not in _SCHEMES and "+" not in scheme:
            raise setting_error(
                "tracking.uri",
                f"no MLflow tracking store for scheme {scheme!r} in {self.uri!r} "
                f"(known: {', '.join(_SCHEMES)})",
            )
        if not self.experiment.strip():
            raise setting_error("tracking.experiment", "must be a non-empty name")

    @property
    def sqlite_path(self) -> Path | None:
        """The database file of a ``sqlite:///`` store, else ``None``."""
        prefix = "sqlite:///"
        return Path(self.uri[len(prefix) :]) if self.uri.startswith(prefix) else None

    @classmethod
    def from_dict(cls, params: Mapping[str, Any], base_dir: str | Path) -> TrackingSettings:
        """From a config mapping (the Hydra ``tracking`` group), a relative SQLite file and
        artifact folder taken relative to ``base_dir`` (where the command was run)."""
        settings = settings_from_dict(cls, params, "tracking")
        uri, artifacts = settings.uri, settings.artifact_location
        prefix = "sqlite:///"
        if uri.startswith(prefix) and not uri[len(prefix) :].startswith("/"):
            uri = prefix + str(Path(base_dir, uri[len(prefix) :]).resolve())
        if artifacts and "://" not in artifacts:
            artifacts = Path(base_dir, artifacts).resolve().as_uri()
        return cls(uri, settings.experiment, artifacts)


def check_store(settings: TrackingSettings, create: bool = True) -> None:
    """Refuse an SQLite store that exists but is empty or unreadable, or (``create`` off) one
    that does not exist; a message naming ``tracking.uri`` says which and what to do. Other
    stores are checked when first used."""
    path = settings.sqlite_path
    if path is None:
        return
    if not path.exists():
        if not create:
            raise setting_error("tracking.uri", f"no MLflow store at {path}")
        if path.parent.exists() and not path.parent.is_dir():
            raise setting_error("tracking.uri", f"{path.parent} is a file, not a folder")
        return
    if not path.is_file():
        raise setting_error("tracking.uri", f"{path} is not a file")
    if path.stat().st_size == 0:
        raise setting_error(
            "tracking.uri",
            f"the MLflow store {path} exists but is empty (0 bytes): refusing to start a new "
            "store over it (restore it, or delete it to start afresh)",
        )
    try:
        with contextlib.closing(
            sqlite3.connect(f"{path.resolve().as_uri()}?mode=ro", uri=True)
        ) as db:
            (verdict,) = db.execute("PRAGMA quick_check").fetchone()
            tables = {row[0] for row in db.execute("SELECT name FROM sqlite_master")}
    except sqlite3.Error as exc:
        verdict, tables = str(exc), set()
    if verdict != "ok" or "experiments" not in tables:
        reason = verdict if verdict != "ok" else "it holds no MLflow tables"
        raise setting_error(
            "tracking.uri",
            f"the MLflow store {path} is unreadable ({reason}): refusing to use it "
            "(restore it, or delete it to start afresh)",
        )
