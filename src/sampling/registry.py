"""The samplers by name.

Adding one: write ``src/sampling/<name>.py`` with a :class:`~src.sampling.base.Sampler`
subclass (its settings as fields, its ``new_trajectories``), add a line to ``SAMPLERS``, and a
``conf/sampling/<name>.yaml`` with its settings; a sweep picks it with ``sampling=<name>``.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from src.sampling.base import Sampler
from src.sampling.failures import Failures
from src.sampling.uniform import Uniform
from src.settings import setting_error, settings_from_dict

SAMPLERS: dict[str, type[Sampler]] = {
    "uniform": Uniform,
    "failures": Failures,
}


def sampler_from_config(params: Mapping[str, Any] | None) -> Sampler | None:
    """The sampler of the ``sampling`` group (``{"name": …, **settings}``), or ``None`` (the
    fixed protocol's sampling) where the group is unset."""
    if params is None:
        return None
    if not isinstance(params, Mapping) or "name" not in params:
        raise setting_error("sampling", f"must be a group of settings with a name, got {params!r}")
    params = dict(params)
    name = params.pop("name")
    if name not in SAMPLERS:
        raise setting_error(
            "sampling.name", f"unknown sampler {name!r}; available: {', '.join(SAMPLERS)}"
        )
    return settings_from_dict(SAMPLERS[name], params)
