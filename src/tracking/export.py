"""``python -m src.tracking.export --store URI --out DIR``: a trial record
(:mod:`src.tracking.records`) for every finished run of an MLflow store that has none."""

from __future__ import annotations

import argparse
import os


def main(argv: list[str] | None = None) -> None:
    os.environ.setdefault("MLFLOW_DISABLE_TELEMETRY", "true")
    parser = argparse.ArgumentParser(
        prog="python -m src.tracking.export",
        description="Write a trial record for every finished run of an MLflow store.",
    )
    parser.add_argument("--store", required=True, help="tracking URI, e.g. sqlite:///mlflow.db")
    parser.add_argument("--experiment", default="qrlab")
    parser.add_argument("--out", required=True, help="the records folder")
    args = parser.parse_args(argv)
    from src.cli import exit_invalid
    from src.files import check_folder
    from src.tracking.location import TrackingSettings
    from src.tracking.records import export_records
    from src.tracking.store import Tracker

    try:
        out = check_folder("--out", args.out)
        tracker = Tracker(TrackingSettings(args.store, args.experiment), create=False)
    except ValueError as exc:  # the store missing or unreadable: nothing written
        exit_invalid(exc)
    written = export_records(tracker, out)
    print(f"{len(written)} records written to {args.out}")


if __name__ == "__main__":
    main()
