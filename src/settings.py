"""Settings dataclasses built from plain mappings (the Hydra groups, turned into objects once)."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any, TypeVar

T = TypeVar("T")


def settings_from_dict(cls: type[T], params: Mapping[str, Any], what: str) -> T:
    """``cls(**params)`` for a dataclass ``cls``, refusing keys it does not have: a typo in a
    config would otherwise be dropped silently. ``what`` names the settings in the error."""
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = set(params) - names
    if unknown:
        raise ValueError(f"unknown {what} settings: {', '.join(sorted(unknown))}")
    return cls(**params)
