"""The sweep's check before launch: seconds per job, each job composed by Hydra against the
shared composition of its config-group choices (``src.config._job_configs``), side by side.

Builds the protocol's job list (``--archs`` × ``--sizes`` × ``--seeds`` of Burgers, as the dvc
sweep writes it), then times ``src.run.check_config`` on every job's config made both ways:
Hydra's composition of each job (on the first ``--sample`` jobs, it is the slow one) and the
shared one (on all of them). A temporary SQLite store stands for the sweep's.

    python benchmarks/prelaunch.py [--sample 40]
"""

from __future__ import annotations

# first: pins the numeric libraries' instruction sets before they load (src/runtime.py)
import src  # noqa: F401

# isort: split

import argparse
import os
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MLFLOW_DISABLE_TELEMETRY", "true")

from hydra import compose, initialize_config_dir

from src import config
from src.run import check_config

ARCHS = "v_nn,qrnet,sqrnet,lambda_nn,lambda_qrnet,u_nn,u_qrnet"
CONF = str(Path(__file__).resolve().parents[1] / "conf")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--archs", default=ARCHS)
    parser.add_argument("--sizes", default="128,64,32,16,8")
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--sample", type=int, default=40, help="jobs composed one by one")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        store = f"tracking.uri=sqlite:///{tmp}/mlflow.db"
        jobs = [
            [f"ntraj={n}", f"arch={a}", f"seed={s}", "train.max_iter=2000", store]
            for n in args.sizes.split(",")
            for a in args.archs.split(",")
            for s in range(args.seeds)
        ]
        with initialize_config_dir(config_dir=CONF, version_base="1.3"):
            master = compose("config", overrides=[store], return_hydra_config=True)
            check_config(master)  # the store's tables, once, outside the timing
            start = time.perf_counter()
            for job in jobs[: args.sample]:
                check_config(config._job_config(master, job))
            one_by_one = (time.perf_counter() - start) / args.sample
            start = time.perf_counter()
            for _, make in config._job_configs(master, jobs):
                check_config(make())
            shared = (time.perf_counter() - start) / len(jobs)
    print(f"{len(jobs)} jobs; seconds per job:")
    print(f"  {'Hydra composing each job (' + str(args.sample) + ' jobs)':48} {one_by_one:8.3f}")
    print(f"  {'one composition per group choices (all)':48} {shared:8.3f}")
    print(
        f"  ratio {one_by_one / shared:.1f}×; the check of the {len(jobs)} jobs: "
        f"{one_by_one * len(jobs):.0f} s → {shared * len(jobs):.0f} s"
    )


if __name__ == "__main__":
    main()
