"""``python -m src.trial.register --store URI [problem ...]``: the release's controllers in an
MLflow model registry.

For every shipped trial of the problems (a record with its model file,
:mod:`src.trial.shipped`), a logged model in the experiment ``qrlab-release`` and a version of
the registered model ``<problem>-<arch>-n<N>-s<S>``, tagged with the model file's sha256 and
the record's commit, so that ``mlflow.pyfunc.load_model("models:/satellite-u_qrnet-n32-s0/1")``
loads it from the store. A rerun registers only the files not registered yet (by sha256).
The input example is the problem's shipped Monte Carlo set's first initial conditions where
the release ships one, else ``x_f``.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from src.trial.shipped import EXPERIMENTS, MONTE_CARLO_FILE, load_shipped, shipped_monte_carlo

if TYPE_CHECKING:
    from src.tracking import Tracker

#: The experiment that holds the release's logged models.
RELEASE_EXPERIMENT = "qrlab-release"
#: The version tag holding the model file's sha256.
SHA_TAG = "qrlab.model_sha256"


def registered_name(problem: str, arch: str, ntraj: int, seed: int) -> str:
    """``<problem>-<arch>-n<N>-s<S>``: a trial's registered model."""
    return f"{problem}-{arch}-n{ntraj}-s{seed}"


def register_release(tracker: Tracker, problems: list[str], root: Path = EXPERIMENTS) -> list[str]:
    """Register every shipped trial of ``problems`` not registered yet in ``tracker``'s store
    (a :class:`~src.tracking.Tracker` of :data:`RELEASE_EXPERIMENT`); the names registered."""
    from src.tracking.controller_model import register_controller
    from src.tracking.records import read_record

    client, done = tracker.client, []
    for problem in problems:
        models = Path(root) / problem / "models"
        example = None
        if (models / MONTE_CARLO_FILE).exists():
            example = np.asarray(shipped_monte_carlo(models).x0[:3])
        for path in sorted((Path(root) / problem / "trials").glob("*.json")):
            record = read_record(path)
            model = record.get("model")
            if model is None or not (models / model["file"]).exists():
                continue
            arch, params = record["params"]["arch"]["name"], record["params"]
            name = registered_name(problem, arch, params["ntraj"], params["seed"])
            versions = client.search_model_versions(f"name = '{name}'")
            if any(v.tags.get(SHA_TAG) == model["sha256"] for v in versions):
                continue
            shipped = load_shipped(problem, arch, params["ntraj"], params["seed"], root)
            x = example if example is not None else shipped.problem.x_f[None, :]
            headline = {"arch": arch, "problem": problem, "model_key": record["model"]["key"]}
            headline |= {"ntraj": str(params["ntraj"]), "seed": str(params["seed"])}
            tags = {SHA_TAG: model["sha256"], "qrlab.record": path.name}
            tags["qrlab.commit"] = str(record.get("code", {}).get("commit", ""))
            register_controller(
                client, tracker.experiment_id, shipped.controller, x, headline, name, tags=tags
            )
            done.append(name)
    return done


def main(argv: list[str] | None = None) -> None:
    os.environ.setdefault("MLFLOW_DISABLE_TELEMETRY", "true")
    parser = argparse.ArgumentParser(
        prog="python -m src.trial.register",
        description="Register the release's shipped controllers in an MLflow model registry.",
    )
    parser.add_argument("problems", nargs="*", default=["burgers", "van_der_pol", "satellite"])
    parser.add_argument("--store", required=True, help="tracking URI, e.g. sqlite:///mlflow.db")
    parser.add_argument("--root", default=str(EXPERIMENTS), help="the release's experiments/")
    args = parser.parse_args(argv)
    from src.cli import exit_invalid, quiet_libraries
    from src.tracking import Tracker, TrackingSettings

    quiet_libraries()
    unknown = [p for p in args.problems if not (Path(args.root) / p / "trials").is_dir()]
    if unknown:
        exit_invalid(ValueError(f"problems: no records of {', '.join(unknown)} in {args.root}"))
    try:
        tracker = Tracker(TrackingSettings(args.store, RELEASE_EXPERIMENT))
    except ValueError as exc:
        exit_invalid(exc)
    names = register_release(tracker, args.problems, Path(args.root))
    print(f"{len(names)} controllers registered in {args.store} (experiment {RELEASE_EXPERIMENT})")


if __name__ == "__main__":
    main()
