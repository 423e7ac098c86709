"""Adaptive training: rounds of train → probe → solve → retrain, cached and resumable.

Round 0 trains a new model on the first ``initial`` trajectories of the fixed training set;
round ``r`` asks the sampler for ``per_round`` new trajectories, consulting the model of round
``r - 1``, and trains that model on, warm started, on the grown set. The input and output
scaling stays the one fitted to round 0's data, so a warm start continues the same function.

Layout under the cache root (beside the fixed sets)::

    <problem>/adaptive/seed<seed>-<digest>/
        key.json                     what the digest hashes (:attr:`AdaptiveStore.key`)
        trajectories/000017.npz      the rounds' new trajectories, by index in the set
        n0016.probe.json             what the sampler saw choosing trajectories 12-15
        n0016.safetensors, .json     the model trained on the first 16 and that round's log

The key names the sampler, the trial's seed, the solver, and the models consulted (the
architecture and training settings), but not the budget: a budget of 32 goes on from the
rounds a budget of 16 made. Every file is written atomically and verified when read (a
damaged one is reported and made again); the folder's lock keeps two processes from
running the same rounds; a rerun resumes after the last round on disk and gives the same bits.
"""

from __future__ import annotations

import json
import logging
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from src.control.lqr import LQR
from src.data.cache import DatasetCache, assemble
from src.data.dataset import CorruptCacheFile, Dataset, DatasetSpec, save_json
from src.data.generate import SolvedTrajectory
from src.data.solver import SolverSettings
from src.data.trajectory_store import TrajectoryStore, discard, folder_lock
from src.keys import digest
from src.models import Controller, Scaling, make_controller
from src.models.io import CorruptModelFile, load_controller_with_extra, save_controller
from src.problems import problem_identity
from src.problems.base import OptimalControlProblem
from src.sampling.base import RoundState, Sampler
from src.training import TrainSettings, train

log = logging.getLogger(__name__)

#: Bump when what the rounds compute changes: old folders then miss.
FORMAT_VERSION = 1
#: What a round's model file keeps of its training: what tells one training from another.
FINGERPRINT = ("iterations", "evaluations", "initial_loss", "final_loss", "stop_reason")


@dataclass
class AdaptiveResult:
    """The final set (all rounds' trajectories), the final model, each round's log, the
    training summed over the rounds (:meth:`training`), whether every round was read back,
    and the solve time of round 0's trajectories (the fixed set's, as its cache recorded)."""

    dataset: Dataset
    controller: Controller
    rounds: list[dict[str, Any]]
    loss_history: list[float]
    reused: bool
    initial_bvp_seconds: float

    def training(self) -> dict[str, Any]:
        """The rounds' training as one: times, iterations and evaluations summed, the first
        round's initial loss, the last one's final loss and stop; the BVPs' seconds (round 0's
        and every round's, the failed solves included) and failures, and the probes' CPU
        seconds: what the whole adaptive run cost."""
        first, last = self.rounds[0]["training"], self.rounds[-1]["training"]
        total = {
            k: sum(r["training"][k] for r in self.rounds)
            for k in ("seconds", "cpu_seconds", "iterations", "evaluations")
        }
        probe = [r.get("probe", {}) for r in self.rounds]
        return {
            **total,
            "initial_loss": first["initial_loss"],
            "final_loss": last["final_loss"],
            "stop_reason": last["stop_reason"],
            "converged": last["converged"],
            "n_points": self.dataset.n_points,
            "rounds": len(self.rounds),
            "bvp_seconds": self.initial_bvp_seconds
            + float(sum(p.get("bvp_seconds", 0.0) for p in probe)),
            "bvp_failures": int(sum(p.get("bvp_failures", 0) for p in probe)),
            "probe_cpu_seconds": float(sum(p.get("probe_cpu_seconds", 0.0) for p in probe)),
            "loss_history": self.loss_history,
        }


class AdaptiveStore:
    """The rounds of one adaptive set on disk under ``root`` (see the module)."""

    def __init__(self, root: str | Path, problem: OptimalControlProblem, key: dict[str, Any]):
        self.problem = problem
        self.key = json.loads(json.dumps(key))  # as key.json reads back
        self.directory = Path(root) / problem.name / "adaptive" / f"seed{key['seed']}-{digest(key)}"
        self.trajectories = TrajectoryStore(self.directory / "trajectories", problem)

    def model_path(self, size: int) -> Path:
        return self.directory / f"n{size:04d}.safetensors"

    def write_key(self) -> None:
        path = self.directory / "key.json"
        try:
            if json.loads(path.read_text()) == self.key:
                return
        except (OSError, ValueError):
            pass
        save_json(path, self.key)

    def load_round(self, size: int, arch: str) -> tuple[Controller, dict[str, Any]] | None:
        """The model trained on the first ``size`` and its round's log, or ``None`` where
        either is missing or damaged (reported and deleted)."""
        path, log_path = self.model_path(size), self.model_path(size).with_suffix(".json")
        if not path.exists() or not log_path.exists():
            return None
        try:
            controller, extra = load_controller_with_extra(path, self.problem, arch)
            record = json.loads(log_path.read_text())
            if extra.get("key") != self.key or extra.get("size") != size:
                raise CorruptCacheFile(f"{path}: the model of another set or round")
            if {k: record["training"][k] for k in FINGERPRINT} != extra["training"]:
                raise CorruptCacheFile(f"{log_path}: the log of another training")
        except (CorruptModelFile, CorruptCacheFile, ValueError, KeyError, TypeError) as exc:
            log.warning("round of %d trajectories unreadable, trained again: %s", size, exc)
            discard(path)
            discard(log_path)
            return None
        record["loss_history"] = extra["arrays"]["loss_history"].tolist()
        return controller, record

    def save_probe(self, size: int, probe: dict[str, Any]) -> None:
        """What the sampler saw choosing the trajectories that make the set ``size``, kept
        apart from the round's model: a round killed while training keeps it."""
        save_json(self.directory / f"n{size:04d}.probe.json", probe)

    def load_probe(self, size: int) -> dict[str, Any]:
        """:meth:`save_probe`'s record, ``{}`` where it is missing or unreadable (reported)."""
        path = self.directory / f"n{size:04d}.probe.json"
        try:
            return json.loads(path.read_text())
        except FileNotFoundError:
            return {}
        except (OSError, ValueError) as exc:
            log.warning("%s unreadable, its round's probe costs are not counted: %s", path, exc)
            return {}

    def save_round(self, controller: Controller, size: int, record: dict[str, Any]) -> None:
        """The round's model (its training's fingerprint and loss history in it) and log."""
        history = np.asarray(record.pop("loss_history"), dtype=np.float64)
        fingerprint = {k: record["training"][k] for k in FINGERPRINT}
        extra = {"key": self.key, "size": size, "training": fingerprint}
        path = self.model_path(size)
        save_json(path.with_suffix(".json"), record)
        save_controller(controller, path, extra, {"loss_history": history})
        record["loss_history"] = history.tolist()


def adaptive_training(
    sampler: Sampler,
    problem: OptimalControlProblem,
    lqr: LQR,
    arch: dict[str, Any],
    seed: int,
    ntraj: int,
    train_settings: TrainSettings,
    solver: SolverSettings,
    cache_dir: str | Path,
    model_settings: dict[str, Any],
    n_jobs: int = 1,
    progress: bool = False,
) -> AdaptiveResult:
    """The rounds of ``sampler`` up to ``ntraj`` trajectories for the model ``arch``
    (``{"name": …, **hyperparameters}``, weights drawn from ``seed``), trained with
    ``train_settings`` on the caller's threads; rounds on disk under ``cache_dir`` are
    reused. ``model_settings``: what else the consulted models depend on (the trial's model
    identity less its budget), part of the set's key."""
    sizes = sampler.sizes(ntraj)
    key = {
        "format_version": FORMAT_VERSION,
        "problem": problem_identity(problem.config()),
        "split": "adaptive",
        "seed": int(seed),
        "solver": solver.to_dict(),
        "sampling": sampler.identity(),
        "models": model_settings,
    }
    store = AdaptiveStore(cache_dir, problem, key)
    base = DatasetCache(cache_dir, DatasetSpec(problem, "train", seed, solver))
    base.get(sampler.initial, n_jobs=n_jobs, progress=progress)
    solved: list[SolvedTrajectory | None] = [
        base.trajectories.load(i) for i in range(sampler.initial)
    ]
    if any(s is None for s in solved):
        raise RuntimeError(f"{base.directory}: the first {sampler.initial} trajectories missing")
    hyper = {k: v for k, v in arch.items() if k != "name"}
    rounds: list[dict[str, Any]] = []
    history: list[float] = []
    controller: Controller | None = None
    reused = True
    with folder_lock(store.directory):
        store.write_key()
        for r, size in enumerate(sizes):
            probe: dict[str, Any] = {}
            if r > 0:
                new = [store.trajectories.load(i) for i in range(sizes[r - 1], size)]
                if any(s is None for s in new):
                    state = RoundState(
                        r, sizes[r - 1], problem, lqr, controller, np.stack([s.x0 for s in solved]),
                        seed, solver, Path(cache_dir), n_jobs,
                    )  # fmt: skip
                    new = _solve_round(sampler, state, store, size)
                probe = store.load_probe(size)
                solved.extend(new)
            loaded = store.load_round(size, arch["name"])
            if loaded is not None:
                controller, record = loaded
            else:
                reused = False
                dataset = assemble(problem, solved[:size])
                if controller is None:
                    scaling = Scaling.from_data(dataset.x, dataset.lam, dataset.u, dataset.V)
                    controller = make_controller(
                        arch["name"], problem, lqr, scaling, seed=seed, **hyper
                    )
                record = {"round": r, "size": size, "n_points": dataset.n_points, "probe": probe}
                record.update(_train_round(controller, dataset, train_settings, progress))
                store.save_round(controller, size, record)
            history.extend(record.pop("loss_history"))
            rounds.append(record)
            _log_round(sampler.name, len(sizes) - 1, record)
    dataset = assemble(problem, solved)
    dataset.metadata.update({"key": store.key, "ntraj": ntraj})
    initial_seconds = float(sum(s.seconds for s in solved[: sampler.initial]))
    return AdaptiveResult(dataset, controller, rounds, history, reused, initial_seconds)


def _solve_round(
    sampler: Sampler, state: RoundState, store: AdaptiveStore, size: int
) -> list[SolvedTrajectory]:
    """The round's new trajectories as ``sampler`` chooses them, kept in ``store`` with the
    probe that chose them."""
    chosen = sampler.new_trajectories(state)
    for s in chosen.solved:
        store.trajectories.save(s)
    store.save_probe(size, chosen.probe)
    return chosen.solved


def _train_round(
    controller: Controller, dataset: Dataset, settings: TrainSettings, progress: bool
) -> dict[str, Any]:
    """Train ``controller`` on the round's data (warm: from its current weights): the training
    summary, loss history and seconds of the round's record."""
    start = time.perf_counter()
    result = asdict(train(controller, dataset, settings, None, progress))
    return {
        "training": {k: v for k, v in result.items() if k != "loss_history"},
        "loss_history": result["loss_history"],
        "seconds": time.perf_counter() - start,
    }


def _log_round(sampler: str, last: int, record: dict[str, Any]) -> None:
    seen = record["probe"]
    failed = ""
    if "probes_failed" in seen:
        failed = f", {seen['probes_failed']}/{seen['probes']} probes failed"
    log.info(
        "%s round %d/%d: %d trajectories, %d iterations%s",
        sampler, record["round"], last, record["size"], record["training"]["iterations"], failed,
    )  # fmt: skip
