"""Config values: the rules that check them and building config dataclasses from plain dicts
(YAML files, checkpoints, ``--set`` overrides). Every invalid value is a :class:`ConfigError`
that names the field and what is allowed, raised before any work starts."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

from mbpge.errors import ConfigError

__all__ = [
    "ConfigError",
    "check_config",
    "config_from_dict",
    "positive",
    "positive_int",
    "boolean",
    "non_negative",
    "open_unit_interval",
    "unit_interval",
]


def check_config(config: Any, rules: dict[str, tuple[Callable[[Any], bool], str]]) -> None:
    """Raise :class:`ConfigError` for the first field of ``config`` that breaks its rule."""
    for name, (ok, allowed) in rules.items():
        value = getattr(config, name)
        if not ok(value):
            raise ConfigError(
                f"{type(config).__name__}.{name} = {value!r} is invalid; allowed: {allowed}"
            )


def positive_int(x: Any) -> bool:
    return isinstance(x, int) and not isinstance(x, bool) and x >= 1


def positive(x: Any) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool) and x > 0


def non_negative(x: Any) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool) and x >= 0


def open_unit_interval(x: Any) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool) and 0.0 < x < 1.0


def boolean(x: Any) -> bool:
    return isinstance(x, bool)


def unit_interval(x: Any) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool) and 0.0 <= x <= 1.0


def config_from_dict(cls: type, values: dict[str, Any]) -> Any:
    """Build config dataclass ``cls`` from a dict, rejecting unknown keys by name."""
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(values) - set(fields))
    if unknown:
        raise ConfigError(
            f"unknown {cls.__name__} keys {unknown}; allowed keys: {', '.join(sorted(fields))}"
        )
    defaults = cls()
    kwargs = {}
    for k, v in values.items():
        default = getattr(defaults, k)
        if dataclasses.is_dataclass(default) and isinstance(v, dict):
            v = config_from_dict(type(default), v)
        elif isinstance(default, tuple) and isinstance(v, list):
            v = tuple(v)
        elif isinstance(v, list) and k in ("hidden", "first_hidden"):
            v = tuple(v)
        kwargs[k] = v
    return cls(**kwargs)
