"""The Hydra configs of ``conf/``: what the CLIs share to check them (their top-level keys are
in :mod:`src.schema`), and composing them from Python.

The rule every CLI follows (:mod:`src.cli`): a setting that describes nothing runnable is
refused before any work, with one message that names it and exit status 2, and nothing is
recorded. The settings dataclasses check their own fields (:mod:`src.settings`, which also
refuses unknown keys); here are the checks of a whole config (folders, worker counts, whether
the problem and architecture build, every job of a sweep).
"""

from __future__ import annotations

import copy
import functools
import itertools
import json
import os
import sys
from collections.abc import Callable, Iterable, Iterator, Mapping
from pathlib import Path
from typing import Any

from hydra.experimental.callback import Callback
from omegaconf import DictConfig, ListConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from src.cli import EXIT_INVALID
from src.files import check_folder
from src.provenance import code_version
from src.settings import SettingsError, check_known, check_value, setting_error

#: The configs' folder (``conf/`` of the checkout).
CONF_DIR = Path(__file__).resolve().parents[1] / "conf"

# ${process_id:} in the output folders' names (conf/*.yaml): commands started in the same
# second get folders of their own
OmegaConf.register_new_resolver("process_id", os.getpid, use_cache=True, replace=True)

#: Config groups the commands compose themselves, not chosen on the command line.
INTERNAL_GROUPS = ("hydra", "solver_defaults")


def user_groups() -> str:
    """The config groups a user chooses from, one ``group: option, …`` line each (``--help``:
    ``${qrlab_groups:}`` in conf/hydra/help/qrlab.yaml)."""
    lines = []
    for folder in sorted(p for p in CONF_DIR.rglob("*") if p.is_dir()):
        group = folder.relative_to(CONF_DIR).as_posix()
        options = sorted(f.stem for f in folder.glob("*.yaml"))
        if options and group.split("/")[0] not in INTERNAL_GROUPS:
            lines.append(f"  {group}: {', '.join(options)}")
    return "\n".join(lines)


OmegaConf.register_new_resolver("qrlab_groups", user_groups, replace=True)


def config_dict(cfg: DictConfig) -> dict[str, Any]:
    """``cfg`` without Hydra's own node as plain, resolved Python values; a bad interpolation
    is a :class:`~src.settings.SettingsError`."""
    plain = {}
    try:
        for key in cfg:
            if key == "hydra":  # resolved by Hydra for its jobs, not ours to read
                continue
            node = cfg[key]
            container = isinstance(node, DictConfig | ListConfig)
            plain[key] = OmegaConf.to_container(node, resolve=True) if container else node
    except OmegaConfBaseException as exc:
        raise SettingsError(f"{exc}".splitlines()[0]) from exc
    return plain


def check_scalar(params: Mapping[str, Any], name: str, kind: Any) -> Any:
    """``params[name]`` checked against the annotation ``kind`` (see
    :func:`src.settings.check_value`)."""
    return check_value(params.get(name), kind, name)


#: The ``paths`` group (``conf/paths/default.yaml``): the folders the commands share.
PATHS = ("cache_dir", "models_dir", "records_dir", "log_dir", "sweep_dir")


def check_paths(params: Mapping[str, Any], used: Mapping[str, bool]) -> dict[str, Path | None]:
    """The folders of the ``paths`` group a command uses (``used``: name → whether it writes
    there), each checked by :func:`check_folder` under its full name (``paths.cache_dir``);
    ``records_dir`` may be ``None`` (no records)."""
    paths = params["paths"]
    check_known(paths, PATHS, "paths")
    folders: dict[str, Path | None] = {}
    # every command's Hydra folder goes under log_dir (a run) or sweep_dir (a multirun)
    for name, writable in {**used, "log_dir": True, "sweep_dir": True}.items():
        value = paths[name]
        optional = name == "records_dir" and value is None
        folders[name] = None if optional else check_folder(f"paths.{name}", value, writable)
    return folders


def check_buildable(problem: Mapping[str, Any], arch: Mapping[str, Any]) -> None:
    """Build the problem and an untrained controller of the architecture from their settings
    (``{"name": …, **parameters}``), so that a bad parameter is refused before any work."""
    _check_buildable(json.dumps(problem, sort_keys=True), json.dumps(arch, sort_keys=True))


@functools.cache
def _check_buildable(problem_json: str, arch_json: str) -> None:
    # kept per process (a sweep's jobs share problems and architectures); here, not in the
    # CLI's own module, which Hydra's joblib workers receive as __main__ by value
    import numpy as np

    from src.models import make_controller

    problem, lqr = _problem_and_lqr(problem_json)
    params = json.loads(arch_json)
    name = params.pop("name")
    controller = make_controller(name, problem, lqr, **params)
    x = problem.sample_initial_conditions(np.random.default_rng(0), 4)
    with np.errstate(all="ignore"):
        finite = np.isfinite(controller.control(x)).all()
    if not finite:  # a parameter beyond what the model computes in (u_max = 1e308)
        raise setting_error(
            "problem",
            f"an untrained {name} gives non-finite controls at the problem's own initial "
            f"conditions: a parameter out of range? (its settings: {problem_json})",
        )


@functools.cache
def _problem_and_lqr(problem_json: str) -> tuple[Any, Any]:
    from src.control import solve_lqr
    from src.problems import problem_from_config

    problem = problem_from_config(json.loads(problem_json))
    try:
        return problem, solve_lqr(problem)
    except ValueError as exc:  # parameters that describe an ill-posed problem
        raise setting_error("problem", f"{exc}; its settings: {problem_json}") from exc


def check_clean_tree(params: Mapping[str, Any], name: str = "require_clean_tree") -> None:
    """With ``params[name]`` true, refuse a checkout whose tree has uncommitted changes (or
    that is no git checkout): a protocol's records come from committed code only."""
    if not check_scalar(params, name, bool):
        return
    code = code_version()
    if code["commit"] is None:
        raise setting_error(name, "the code is not in a git checkout, so its commit is unknown")
    if code["dirty"] is None:
        at = code["commit"][:12]
        raise setting_error(name, f"git status failed in the checkout at {at}: state unknown")
    if code["dirty"]:
        raise setting_error(
            name,
            f"the checkout at {code['commit'][:12]} has uncommitted changes "
            f"({', '.join(code['edited'][:3])}); "
            f"commit them, or set {name}=false for a development run (its records say dirty)",
        )


class CheckJobs(Callback):
    """A command's check before any work, by the function ``check`` names (dotted path; it
    raises ``ValueError`` or ``TypeError`` on a refused setting): a run's config before Hydra
    makes the run's folder; a multirun's every job's config, composed as the launcher will
    compose it, before any job starts. One invalid job stops the multirun with status 2, each
    refusal on standard error. Only for the sweepers that expand the sweep up front
    (:data:`EXPANDING_SWEEPERS`: Hydra's basic one, qrlab's resuming one); under another the
    jobs check themselves as they start."""

    def __init__(self, check: str) -> None:
        self.check = check
        #: What ``check`` returned for each job, in launch order (empty under another
        #: sweeper).
        self.checked: list[Any] = []

    def on_run_start(self, config: DictConfig, **kwargs: Any) -> None:
        """A single run's check, before Hydra makes the run's folder: a refused invocation
        leaves nothing behind."""
        from hydra.utils import get_method

        try:
            get_method(self.check)(config)
        except (ValueError, TypeError) as exc:
            print(f"invalid settings: {exc}", file=sys.stderr)
            sys.exit(EXIT_INVALID)

    def on_multirun_start(self, config: DictConfig, **kwargs: Any) -> None:
        check_launcher(config)
        try:
            self._check_every_job(config)
        except Exception as exc:  # Hydra would warn and launch the jobs unchecked
            print(f"the pre-launch check failed: {type(exc).__name__}: {exc}", file=sys.stderr)
            sys.exit(1)

    def _check_every_job(self, config: DictConfig) -> None:
        from hydra.utils import get_method

        check = get_method(self.check)
        errors = []
        self.checked = []
        for overrides, job_config in job_configs(config, sweep_jobs(config)):
            try:
                self.checked.append(check(job_config()))
            except (ValueError, TypeError, *_composition_errors()) as exc:
                errors.append(f"{' '.join(overrides) or '(defaults)'}: {exc}")
        for error in errors:
            print(f"invalid settings: {error}", file=sys.stderr)
        if errors:
            sys.exit(EXIT_INVALID)


def check_launcher(config: DictConfig) -> None:
    """Refuse (exit status 2) a launcher setting that would fail once the sweep has begun: the
    joblib launcher's worker count must be a non-zero integer (-1: every core)."""
    launcher = config.hydra.launcher
    if str(launcher.get("_target_", "")).endswith("JoblibLauncher"):
        n_jobs = launcher.get("n_jobs")
        if isinstance(n_jobs, bool) or not isinstance(n_jobs, int) or n_jobs == 0:
            message = f"must be a non-zero integer (-1: every core), got {n_jobs!r}"
            print(f"invalid settings: hydra.launcher.n_jobs: {message}", file=sys.stderr)
            sys.exit(EXIT_INVALID)


def _composition_errors() -> tuple[type[Exception], ...]:
    """Hydra's errors for a job it cannot compose (a key the job's config lacks)."""
    from hydra.errors import ConfigCompositionException, MissingConfigException

    return ConfigCompositionException, MissingConfigException


#: The sweepers that expand a sweep up front, as Hydra's basic one does (qrlab's resuming
#: sweeper is one).
EXPANDING_SWEEPERS = ("BasicSweeper", "ResumingSweeper")


def sweep_jobs(config: DictConfig) -> list[list[str]]:
    """The override lists of a multirun's jobs, as Hydra's basic sweeper expands them (its
    ``hydra.sweeper.params`` and the command line); an empty list for another sweeper."""
    from hydra.core.override_parser.overrides_parser import OverridesParser

    if not str(config.hydra.sweeper.get("_target_", "")).endswith(EXPANDING_SWEEPERS):
        return []
    # the sweep of the config (an experiment's hydra.sweeper.params) first, then the command
    # line's, which replaces a list of the same key: the basic sweeper's own order
    params = config.hydra.sweeper.get("params")
    params = OmegaConf.to_container(params, resolve=False) if params else {}
    overrides = [f"{key}={value}" for key, value in params.items()]
    overrides += OmegaConf.to_container(config.hydra.overrides.task, resolve=False)
    parsed = OverridesParser.create().parse_overrides(overrides)
    # the basic sweeper's expansion, by Hydra's public override API: a key given again keeps
    # its first place and takes the last values; the jobs are the product, the last key
    # varying fastest
    choices: dict[str, list[str]] = {}
    for override in parsed:
        key = override.get_key_element()
        if override.is_sweep_override():
            if not override.is_discrete_sweep():
                raise SettingsError(
                    f"{key}: the basic sweeper sweeps choices and ranges, not intervals"
                )
            choices[key] = [f"{key}={value}" for value in override.sweep_string_iterator()]
        else:
            choices[key] = [f"{key}={override.get_value_element_as_str()}"]
    return [list(job) for job in itertools.product(*choices.values())]


def _job_config(config: DictConfig, overrides: list[str]) -> DictConfig:
    """The config of the multirun job with ``overrides``, composed as the launcher will."""
    from hydra.core.global_hydra import GlobalHydra

    return GlobalHydra.instance().config_loader().load_sweep_config(config, overrides)


_ABSENT = object()


def job_configs(
    config: DictConfig, jobs: list[list[str]]
) -> Iterator[tuple[list[str], Callable[[], DictConfig]]]:
    """Each job's overrides and a function composing its config as :func:`_job_config` does.

    Hydra composes a job from its config-group choices, then sets each value override on the
    result; so jobs that differ only in the values of keys the composition has (a sweep over
    ``ntraj`` and ``seed``) share one composition of their choices, and each gets a copy with
    its values set. Anything else (a group choice, ``+``/``~``/``++``, a package, a key not in
    the config, a ``hydra.`` key) goes through Hydra's own composition.
    """
    from hydra.core.global_hydra import GlobalHydra
    from hydra.core.override_parser.overrides_parser import OverridesParser

    loader = GlobalHydra.instance().config_loader()
    groups = set(_group_names(loader))
    parser = OverridesParser.create()
    composed: dict[tuple[str, ...], DictConfig] = {}

    def is_value(override: Any) -> bool:
        key = override.key_or_group
        return (
            not (override.is_add() or override.is_delete() or override.is_force_add())
            and override.package is None
            and key not in groups
            and not key.startswith("hydra.")
        )

    def compose(overrides: list[str]) -> DictConfig:
        parsed = parser.parse_overrides(overrides)
        choices = tuple(o.input_line for o in parsed if not is_value(o))
        if choices not in composed:
            composed[choices] = _job_config(config, list(choices))
        job = copy.deepcopy(composed[choices])
        for override in (o for o in parsed if is_value(o)):
            key = override.key_or_group
            if OmegaConf.select(job, key, default=_ABSENT) is _ABSENT:
                return _job_config(config, overrides)  # Hydra's own error for a missing key
            OmegaConf.update(job, key, override.value(), merge=True)
        return job

    for overrides in jobs:
        yield overrides, functools.partial(compose, overrides)


def _group_names(loader: Any, parent: str = "") -> Iterator[str]:
    """Every config group Hydra knows (``arch``, ``hydra/launcher``, …)."""
    for name in loader.list_groups(parent):
        group = f"{parent}/{name}" if parent else name
        yield group
        yield from _group_names(loader, group)


@functools.cache
def _composed(config_name: str, overrides: tuple[str, ...], conf_dir: str) -> DictConfig:
    from hydra import compose, initialize_config_dir

    with initialize_config_dir(config_dir=conf_dir, version_base="1.3"):
        return compose(config_name, overrides=list(overrides))


def compose_config(
    config_name: str = "config", overrides: Iterable[str] = (), conf_dir: Path = CONF_DIR
) -> DictConfig:
    """The config ``conf/<config_name>.yaml`` composed with ``overrides``, as the CLI would
    (outside a running Hydra app: notebooks, tests, benchmarks). A copy; compositions are
    kept per process."""
    composed = _composed(config_name, tuple(overrides), str(Path(conf_dir).resolve()))
    return OmegaConf.create(OmegaConf.to_container(composed))


def solver_settings(
    problem: str, method: str = "indirect", conf_dir: Path = CONF_DIR, **overrides: Any
):
    """The solver settings the CLIs use for ``problem`` (``conf/solver/<method>.yaml`` and the
    problem's own values in ``conf/solver_defaults/<method>/<problem>.yaml``), with
    ``overrides`` on top."""
    from src.data.solver import solver_settings_from_dict

    cfg = compose_config("data", [f"problem={problem}", f"solver={method}"], conf_dir)
    return solver_settings_from_dict({**config_dict(cfg)["solver"], **overrides})
