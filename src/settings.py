"""Settings dataclasses built from plain mappings (the Hydra groups, turned into objects once).

Every settings dataclass checks itself when it is built, types included
(:func:`check_fields` from its ``__post_init__``), so a bad value is refused before any work
whichever way the object was made — from a config (:func:`settings_from_dict`) or in Python.
Errors are :class:`SettingsError`, whose message starts with the setting's name as a user
writes it on the command line (``train.max_iter``, ``eval.simulation.rtol``): each class
names its config group in ``config_path``.

A config file's own top-level keys are a settings dataclass too (``config_path = ""``: its
settings are named bare, ``ntraj``), built by :func:`top_level_settings`: its fields are the
one list of the keys the file may hold, the groups typed ``dict[str, Any]`` and checked by
their own classes where they are read.
"""

from __future__ import annotations

import dataclasses
import functools
import inspect
import math
import types
import typing
from collections.abc import Iterable, Mapping
from typing import Any, TypeVar

T = TypeVar("T")


class SettingsError(ValueError):
    """A setting that describes nothing runnable; the message names the setting."""


def setting_error(setting: str, message: str) -> SettingsError:
    """``SettingsError("<setting>: <message>")``."""
    return SettingsError(f"{setting}: {message}")


def _describe(value: Any) -> str:
    return f"{value!r} ({type(value).__name__})"


def check_value(value: Any, kind: Any, setting: str) -> Any:
    """``value`` checked against the annotation ``kind`` (``int``, ``float``, ``bool``,
    ``str``, ``X | None``, ``tuple[float, ...]``, ``list[str]``); returns it with integers
    given for a ``float`` made floats, so that ``1`` and ``1.0`` hash alike."""
    origin = typing.get_origin(kind)
    if origin in (typing.Union, types.UnionType):
        options = typing.get_args(kind)
        if value is None and type(None) in options:
            return None
        (inner,) = [k for k in options if k is not type(None)]
        return check_value(value, inner, setting)
    if origin in (tuple, list):
        if not isinstance(value, list | tuple):
            raise setting_error(setting, f"must be a list, got {_describe(value)}")
        (inner, *_) = typing.get_args(kind)
        items = [check_value(v, inner, f"{setting}[{i}]") for i, v in enumerate(value)]
        return origin(items)
    if origin is dict or kind is dict:
        if not isinstance(value, Mapping):
            raise setting_error(setting, f"must be a group of settings, got {_describe(value)}")
        return dict(value)
    if dataclasses.is_dataclass(kind) and isinstance(value, Mapping):
        return settings_from_dict(kind, value, setting)
    if kind is bool:
        if not isinstance(value, bool):
            raise setting_error(setting, f"must be true or false, got {_describe(value)}")
        return value
    if kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise setting_error(setting, f"must be an integer, got {_describe(value)}")
        return value
    if kind is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise setting_error(setting, f"must be a number, got {_describe(value)}")
        if not math.isfinite(value):  # no setting takes inf as "no limit"
            raise setting_error(setting, f"must be a finite number, got {value}")
        return float(value)
    if kind is str:
        if not isinstance(value, str):
            raise setting_error(setting, f"must be a string, got {_describe(value)}")
        return value
    return value  # nested settings check themselves


@functools.cache
def _field_types(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def setting_name(obj: Any, name: str) -> str:
    """The setting ``name`` of the settings object ``obj`` as a user writes it:
    ``<config_path>.<name>``, or ``name`` alone for a config's top level."""
    prefix = getattr(obj, "config_path", type(obj).__name__)
    return f"{prefix}.{name}" if prefix else name


def check_fields(obj: Any) -> None:
    """Check every field of the (possibly frozen) dataclass ``obj`` against its annotation,
    storing the normalised value; the setting is named by :func:`setting_name`."""
    hints = _field_types(type(obj))
    for f in dataclasses.fields(obj):
        value = check_value(getattr(obj, f.name), hints[f.name], setting_name(obj, f.name))
        object.__setattr__(obj, f.name, value)


def require(condition: bool, obj: Any, name: str, message: str) -> None:
    """Raise a :class:`SettingsError` naming ``obj``'s setting ``name`` unless ``condition``."""
    if not condition:
        raise setting_error(setting_name(obj, name), f"{message}, got {getattr(obj, name)!r}")


def require_workers(obj: Any, name: str = "n_jobs") -> None:
    """A worker count: a positive integer, or ``-1`` for every core."""
    n = getattr(obj, name)
    require(n >= 1 or n == -1, obj, name, "must be a positive integer or -1 (every core)")


def check_known(params: Mapping[str, Any], known: Iterable[str], what: str) -> None:
    """Refuse keys of ``params`` not in ``known``, naming them and the known ones (a typo in a
    config, or ``+foo=1``, would otherwise be dropped silently)."""
    known = sorted(known)
    unknown = set(params) - set(known)
    if unknown:
        raise SettingsError(
            f"unknown {what} settings: {', '.join(sorted(map(str, unknown)))} "
            f"(known: {', '.join(known)})"
        )


def settings_from_dict(cls: type[T], params: Mapping[str, Any], what: str | None = None) -> T:
    """``cls(**params)`` for a settings dataclass ``cls``, refusing keys it does not have (a
    typo in a config would otherwise be dropped silently). ``what`` names the settings in
    the error (default: the class's ``config_path``)."""
    what = what or getattr(cls, "config_path", cls.__name__)
    if not isinstance(params, Mapping):
        raise setting_error(what, f"must be a group of settings, got {_describe(params)}")
    check_known(params, [f.name for f in dataclasses.fields(cls)], what)
    return cls(**params)


def top_level_settings(cls: type[T], params: Mapping[str, Any]) -> T:
    """A config's top level as the settings dataclass ``cls`` (``config_path = ""``): no key
    that is not one of its fields, every field given and checked by type."""
    missing = [f.name for f in dataclasses.fields(cls) if f.name not in params and _required(f)]
    if missing:
        raise SettingsError(f"missing top-level settings: {', '.join(missing)}")
    return settings_from_dict(cls, params, "top-level")


def _required(f: dataclasses.Field) -> bool:
    return f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING


def constructor_parameters(cls: type, exclude: tuple[str, ...] = ()) -> dict[str, Any]:
    """Name → annotation of the parameters of ``cls``'s constructor and of the constructors it
    passes its ``**kwargs`` on to (every ``__init__`` of its method resolution order), less
    ``exclude`` (what the caller supplies itself)."""
    found: dict[str, Any] = {}
    for klass in cls.__mro__:
        init = klass.__dict__.get("__init__")
        if init is None or klass is object:
            continue
        try:
            hints = typing.get_type_hints(init)
        except Exception:  # a library's constructor: its parameters are not settings
            continue
        for name, parameter in inspect.signature(init).parameters.items():
            variadic = parameter.kind in (parameter.VAR_POSITIONAL, parameter.VAR_KEYWORD)
            if name == "self" or name in exclude or variadic:
                continue
            found.setdefault(name, hints.get(name, Any))
    return found


def check_parameters(
    cls: type, params: Mapping[str, Any], what: str, exclude: tuple[str, ...] = ()
) -> dict[str, Any]:
    """``params`` for ``cls``'s constructor checked by name and type (see
    :func:`constructor_parameters`), normalised by :func:`check_value`; errors name
    ``<what>.<parameter>``."""
    known = constructor_parameters(cls, exclude)
    check_known(params, known, what)
    return {k: check_value(v, known[k], f"{what}.{k}") for k, v in params.items()}
