"""The shell every qrlab command shares: ``python -m src.run``, ``src.data``, ``src.analysis``
and ``src.analysis.section5``.

:func:`command` makes a command of a function of its config (``conf/<name>.yaml``): Hydra's
main over it; the process set up once (:func:`~src.runtime.reuse_freed_memory`); a setting
that describes nothing runnable, raised as a :class:`~src.settings.SettingsError` by the
command or as any ``ValueError``/``TypeError`` by its ``check``, refused in one line with
exit status 2 and nothing recorded; and Hydra's own composition errors (an unknown config
group option, a malformed override) refused the same way (:func:`hydra_cli`). SIGTERM ends
every command as an interrupt (its runs ``KILLED``, exit status 143), and a sweep's worker
ends once its launcher is gone (:mod:`src.lifetime`).
"""

from __future__ import annotations

import functools
import os
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

#: Exit status of a command whose settings describe nothing runnable.
EXIT_INVALID = 2
#: The folder holding qrlab's Hydra plugins (``hydra_plugins.qrlab_*``).
PLUGINS_DIR = Path(__file__).resolve().parent / "plugins"


def exit_invalid(exc: Exception) -> None:
    """Report a refused setting in one line (standard error) and exit with status 2."""
    print(f"invalid settings: {exc}", file=sys.stderr)
    sys.exit(EXIT_INVALID)


def quiet_libraries() -> None:
    """MLflow's INFO lines (creating tables, validating the input example) kept out of the
    commands' output, here and in the workers they start (which read the environment);
    ``MLFLOW_LOGGING_LEVEL=INFO`` brings them back, ``hydra.verbose=true`` qrlab's DEBUG."""
    import logging

    os.environ.setdefault("MLFLOW_LOGGING_LEVEL", "WARNING")
    logging.getLogger("mlflow").setLevel(os.environ["MLFLOW_LOGGING_LEVEL"].upper())


def add_plugins() -> None:
    """Put ``src/plugins`` on ``sys.path``, where Hydra's plugin scan finds qrlab's plugins in
    the ``hydra_plugins`` namespace (an editable install's import hook is invisible to the
    scan, so the folder itself must be on the path)."""
    folder = str(PLUGINS_DIR)
    if folder not in sys.path:
        sys.path.append(folder)


def hydra_cli(main: Callable[[], Any]) -> None:
    """Run the ``@hydra.main`` function ``main`` so that a config Hydra cannot compose (an
    unknown config group option, a malformed override) exits with status 2 and Hydra's
    message, like every other invalid setting, rather than Hydra's status 1.

    Hydra's ``HYDRA_FULL_ERROR`` makes it re-raise composition errors instead of exiting;
    the jobs themselves never raise (they report through their outcomes).
    """
    from hydra.errors import (
        ConfigCompositionException,
        MissingConfigException,
        OverrideParseException,
    )

    from src.lifetime import EXIT_TERMINATED, Terminated, mark_launcher, terminate_as_interrupt

    os.environ["HYDRA_FULL_ERROR"] = "1"
    add_plugins()
    quiet_libraries()
    keyless = [a for a in sys.argv[1:] if a.startswith("=")]
    if keyless:  # Hydra takes "=3" for a config group with no name, and fails with a traceback
        print(f"invalid settings: {keyless[0]!r}: an override is key=value", file=sys.stderr)
        sys.exit(EXIT_INVALID)
    terminate_as_interrupt()
    mark_launcher()
    try:
        main()
    except Terminated as exc:
        print(f"stopped: {exc}", file=sys.stderr)
        sys.exit(EXIT_TERMINATED)
    except (ConfigCompositionException, MissingConfigException, OverrideParseException) as exc:
        message = str(exc).strip()
        if exc.__cause__ is not None:
            message += f"\n{exc.__cause__}"
        print(f"invalid settings: {message}", file=sys.stderr)
        sys.exit(EXIT_INVALID)


def command(
    config_name: str, check: Callable[[Any], Any] | None = None
) -> Callable[[Callable[..., Any]], Callable[[], None]]:
    """The command running ``job`` on ``conf/<config_name>.yaml``: ``job(cfg)``, or
    ``job(cfg, check(cfg))`` with a ``check`` whose ``ValueError``/``TypeError`` refuses the
    settings before any work. Call the result under ``if __name__ == "__main__"``."""
    import hydra

    from src.config import CONF_DIR
    from src.lifetime import EXIT_TERMINATED, in_worker, terminate_as_interrupt, watch_launcher
    from src.runtime import reuse_freed_memory
    from src.settings import SettingsError

    def decorate(job: Callable[..., Any]) -> Callable[[], None]:
        @hydra.main(config_path=str(CONF_DIR), config_name=config_name, version_base="1.3")
        def main(cfg: Any) -> Any:
            terminate_as_interrupt()  # in a sweep's worker too
            watch_launcher()
            try:
                return _job(cfg)
            except KeyboardInterrupt:
                if in_worker():  # unwound (its run KILLED): a stopped worker takes no more jobs
                    os._exit(EXIT_TERMINATED)
                raise

        def _job(cfg: Any) -> Any:
            try:
                checked = None if check is None else check(cfg)
            except (ValueError, TypeError) as exc:  # nothing done, nothing written
                exit_invalid(exc)
            reuse_freed_memory()
            try:
                return job(cfg) if check is None else job(cfg, checked)
            except SettingsError as exc:
                exit_invalid(exc)

        return functools.wraps(job)(functools.partial(hydra_cli, main))

    return decorate
