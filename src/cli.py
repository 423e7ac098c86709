"""The shell every qrlab command shares: ``python -m src.run``, ``src.data``, ``src.analysis``
and ``src.analysis.section5``.

:func:`command` makes a command of a function of its config (``conf/<name>.yaml``): Hydra's
main over it; the process set up once (:func:`~src.runtime.reuse_freed_memory`); a setting
that describes nothing runnable, raised as a :class:`~src.settings.SettingsError` by the
command or as any ``ValueError``/``TypeError`` by its ``check``, refused in one line with
exit status 2 and nothing recorded; and Hydra's own composition errors (an unknown config
group option, a malformed override) refused the same way (:func:`hydra_cli`).
"""

from __future__ import annotations

import functools
import os
import sys
from collections.abc import Callable
from typing import Any

#: Exit status of a command whose settings describe nothing runnable.
EXIT_INVALID = 2


def exit_invalid(exc: Exception) -> None:
    """Report a refused setting in one line (standard error) and exit with status 2."""
    print(f"invalid settings: {exc}", file=sys.stderr)
    sys.exit(EXIT_INVALID)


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

    os.environ["HYDRA_FULL_ERROR"] = "1"
    try:
        main()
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
    from src.runtime import reuse_freed_memory
    from src.settings import SettingsError

    def decorate(job: Callable[..., Any]) -> Callable[[], None]:
        @hydra.main(config_path=str(CONF_DIR), config_name=config_name, version_base="1.3")
        def main(cfg: Any) -> Any:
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
