"""A sweeper that launches only the jobs still to be done.

A rerun of a sweep (to resume it, or after adding a seed) sends the launcher only the trials
that have not finished: on a cluster a finished trial costs no job and no place in the queue.
The sweep is expanded as Hydra's basic sweeper expands it (:func:`src.config.sweep_jobs`);
each job's config is composed in the launching process and given to the function ``done``
names, which returns the job's outcome where the job was done before (``None``: launch it).
That outcome is written as ``done-<i>/<outcome_file>`` in the sweep folder (``i``: the job's
place in the expansion), beside the overrides that name it, so that a sweep's summary and
progress count every job; the launched jobs are numbered from 0 in their own folders, as
Hydra numbers them. Built on Hydra's public plugin API (:class:`hydra.plugins.sweeper.Sweeper`).
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from hydra.core.plugins import Plugins
from hydra.core.utils import JobReturn
from hydra.plugins.sweeper import Sweeper
from hydra.types import HydraContext, TaskFunction
from hydra.utils import get_method
from omegaconf import DictConfig, OmegaConf

from src.config import job_configs, sweep_jobs
from src.files import atomic_write, strict_json

log = logging.getLogger(__name__)

#: The folder of job ``i`` of the expansion that was done before, in the sweep folder.
DONE_FOLDER = "done-{index}"


class ResumingSweeper(Sweeper):
    """``done``: the dotted path of a function of a job's composed config returning its
    outcome (a JSON-able mapping) if it was done before, else ``None``; ``outcome_file``: the
    name of the jobs' outcome files; ``max_batch_size`` (``None``: one batch) and ``params``
    (the config's sweep, before the command line's) as Hydra's basic sweeper's."""

    def __init__(
        self,
        done: str,
        outcome_file: str,
        max_batch_size: int | None = None,
        params: dict[str, str] | None = None,
    ) -> None:
        del params  # Hydra passes the config's sweep; sweep_jobs reads it from the config
        self.done, self.outcome_file = done, outcome_file
        self.max_batch_size = max_batch_size
        self.config: DictConfig | None = None
        self.launcher: Any = None

    def setup(
        self, *, hydra_context: HydraContext, task_function: TaskFunction, config: DictConfig
    ) -> None:
        self.config = config
        self.launcher = Plugins.instance().instantiate_launcher(
            hydra_context=hydra_context, task_function=task_function, config=config
        )

    def sweep(self, arguments: list[str]) -> list[Sequence[JobReturn]]:
        """Launch the jobs of the sweep (``arguments``: the command line's overrides, which
        the config's ``hydra.overrides.task`` holds) not done before, in batches."""
        assert self.config is not None
        sweep_dir = Path(self.config.hydra.sweep.dir)
        sweep_dir.mkdir(parents=True, exist_ok=True)
        OmegaConf.save(self.config, sweep_dir / "multirun.yaml")
        jobs = sweep_jobs(self.config)
        done = get_method(self.done)
        todo = []
        for index, (overrides, job_config) in enumerate(job_configs(self.config, jobs)):
            outcome = done(job_config())
            if outcome is None:
                todo.append(overrides)
            else:
                self._write_done(sweep_dir / DONE_FOLDER.format(index=index), overrides, outcome)
        if len(todo) < len(jobs):
            skipped = len(jobs) - len(todo)
            log.info("%d of %d jobs done before, %d launched", skipped, len(jobs), len(todo))
        size = self.max_batch_size or max(len(todo), 1)
        returns: list[Sequence[JobReturn]] = []
        for start in range(0, len(todo), size):
            results = self.launcher.launch(todo[start : start + size], initial_job_idx=start)
            for result in results:
                _ = result.return_value  # a job that raised raises here, as under Hydra's sweeper
            returns.append(results)
        return returns

    def _write_done(self, folder: Path, overrides: list[str], outcome: Any) -> None:
        listed = OmegaConf.to_yaml(list(overrides)).encode()
        atomic_write(folder / "overrides.yaml", lambda f: f.write(listed))
        text = strict_json(outcome).encode()
        atomic_write(folder / self.outcome_file, lambda f: f.write(text))
