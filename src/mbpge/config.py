"""Config values: the rules that check them and building config dataclasses from plain dicts
(YAML files, checkpoints, ``--set`` overrides). Every invalid value is a :class:`ConfigError`
that names the field and what is allowed, raised before any work starts."""

from __future__ import annotations

import dataclasses
import math
import numbers
import sys
from collections.abc import Callable
from typing import Any

import numpy as np

from mbpge.errors import ConfigError

__all__ = [
    "ConfigError",
    "check_config",
    "check_sections",
    "config_from_dict",
    "layer_sizes",
    "non_negative_int",
    "one_of",
    "optional",
    "positive",
    "positive_int",
    "boolean",
    "non_negative",
    "number",
    "open_unit_interval",
    "require",
    "rules_of",
    "seed_value",
    "setting",
    "unit_interval",
]


Rule = tuple[Callable[[Any], bool], str]
"""``(ok, allowed)``: ``ok(value)`` holds for a valid value; ``allowed`` says in words which are."""


def says(allowed: str) -> Callable[[Callable[[Any], bool]], Callable[[Any], bool]]:
    """Give a rule's predicate its own words: ``ok.allowed`` (what :func:`setting` and
    :func:`require` print where a value breaks it)."""

    def attach(ok: Callable[[Any], bool]) -> Callable[[Any], bool]:
        ok.allowed = allowed  # type: ignore[attr-defined]
        return ok

    return attach


def setting(default: Any, ok: Callable[[Any], bool], allowed: str | None = None) -> Any:
    """A config dataclass field declared with its rule beside it (read by :func:`rules_of`);
    the rule's own words say what is allowed unless ``allowed`` says more."""
    return dataclasses.field(default=default, metadata={"rule": (ok, allowed or ok.allowed)})


def rules_of(config: Any) -> dict[str, Rule]:
    """The rules of a config dataclass's fields (its bases' included), in field order."""
    return {f.name: f.metadata["rule"] for f in dataclasses.fields(config) if "rule" in f.metadata}


def check_config(config: Any, rules: dict[str, Rule] | None = None) -> None:
    """Raise :class:`ConfigError` for the first field of ``config`` that breaks its rule (the
    rules declared with its fields unless ``rules`` are given)."""
    for name, (ok, allowed) in (rules_of(config) if rules is None else rules).items():
        value = python_value(getattr(config, name))
        if value is not getattr(config, name):  # a NumPy value kept as the Python one it holds
            setattr(config, name, value)
        if not ok(value):
            raise ConfigError(
                f"{type(config).__name__}.{name} = {shown(value)} is invalid; allowed: {allowed}"
            )


def require(value: Any, ok: Callable[[Any], bool], name: str, allowed: str | None = None) -> Any:
    """``value`` if ``ok(value)``, else a :class:`ConfigError` naming ``name`` and what is
    allowed (for single arguments such as a seed or a step count)."""
    if not ok(value):
        raise ConfigError(f"{name} = {shown(value)} is invalid; allowed: {allowed or ok.allowed}")
    return value


def shown(value: Any) -> str:
    """``repr(value)`` for an error message, on one line and at most 80 characters (a 401-digit
    number is shown by its first digits and its length)."""
    text = one_line_text(repr(value))
    if isinstance(value, int) and len(text) > 80:
        return f"{text[:12]}... ({len(text)} digits)"
    return text if len(text) <= 80 else text[:77] + "..."


def check_flag(value: Any, name: str) -> None:
    """A TypeError unless ``value`` is a boolean (``"no"`` or ``0`` would be read as one)."""
    if not isinstance(value, bool | np.bool_):
        raise TypeError(f"{name} must be True or False, got {value!r}")


def real_array(x: Any, name: str) -> np.ndarray:
    """``x`` (a NumPy array, a CPU tensor, a number or a nested list of them) as a NumPy array
    of real numbers (booleans and integers too), else one TypeError naming what is accepted:
    None, text and objects are no numbers, and a complex value would lose its imaginary
    part."""
    accepted = f"{name} must be a torch tensor, a NumPy array or a nested list of numbers"
    try:
        if hasattr(x, "detach") and hasattr(x, "cpu"):  # a torch tensor: its values, on the CPU
            x = x.detach().cpu()
            if x.is_floating_point() and x.dtype.itemsize < 4:  # bf16, fp16: NumPy lacks bf16
                x = x.float()
        array = np.asarray(x)
    except (TypeError, ValueError, RuntimeError, NotImplementedError) as e:  # ragged, meta
        raise TypeError(f"{accepted}, got {type(x).__name__} ({one_line_text(e)})") from None
    if array.dtype.kind not in "biuf":
        raise TypeError(f"{accepted}, got {type(x).__name__} of {array.dtype} ({shown(x)})")
    return array


def one_line_text(x: Any) -> str:
    """``str(x)`` on one line (an array's repr spans several), runs of spaces kept single."""
    return " ".join(str(x).split())


def python_value(x: Any) -> Any:
    """A NumPy scalar as the Python number or bool it holds, a NumPy array or a list holding
    NumPy scalars as a tuple of them (layer sizes); anything else as it is. Configs accept
    NumPy values where they accept Python ones, and record plain YAML."""
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray) or (
        isinstance(x, list | tuple) and any(isinstance(v, np.generic) for v in x)
    ):
        return tuple(v.item() if isinstance(v, np.generic) else v for v in list(x))
    return x


def as_int(x: Any) -> Any:
    """A NumPy integer as the Python int it holds; anything else as it is (for the rules to
    judge): arguments accept NumPy integers where they accept ints."""
    return int(x) if isinstance(x, numbers.Integral) and not isinstance(x, bool) else x


MAX_COUNT = 2**31 - 1
"""The largest size or count a setting or argument takes (layer sizes, members, trajectories,
epochs, episodes, the steps of an episode): tensor shapes and indices stay int32-safe below it.
Real-step totals have their own bound, :data:`MAX_STEPS`."""


@says(f"an integer from 1 to {MAX_COUNT} (2**31 - 1)")
def positive_int(x: Any) -> bool:
    """A size or a count: an integer from 1 to :data:`MAX_COUNT` (not a bool)."""
    return isinstance(x, int) and not isinstance(x, bool) and 1 <= x <= MAX_COUNT


MAX_STEPS = 10**12
"""The most real steps one run takes (``--steps``, a study's or a plan's ``steps``)."""


@says(f"an integer from 1 to {MAX_STEPS:.0e}")
def step_count(x: Any) -> bool:
    """A run's real-step total: an integer from 1 to :data:`MAX_STEPS`."""
    return isinstance(x, int) and not isinstance(x, bool) and 1 <= x <= MAX_STEPS


@says("an integer >= 0")
def non_negative_int(x: Any) -> bool:
    return isinstance(x, int) and not isinstance(x, bool) and x >= 0


MAX_SEED = 2**32 - 1
"""The largest seed: NumPy's legacy seeding (the SB3 peers') and every generator here take it."""


@says(f"an integer from 0 to {MAX_SEED} (2**32 - 1)")
def seed_value(x: Any) -> bool:
    """A seed every generator of a run accepts (ours and the peers')."""
    return non_negative_int(x) and x <= MAX_SEED


@says(f"a non-empty list of integers from 1 to {MAX_COUNT} (2**31 - 1)")
def layer_sizes(x: Any) -> bool:
    """A non-empty list (or tuple) of sizes (:func:`positive_int`): hidden layer sizes."""
    return isinstance(x, tuple | list) and len(x) >= 1 and all(positive_int(h) for h in x)


def optional(ok: Callable[[Any], bool]) -> Callable[[Any], bool]:
    """``ok``, or None."""
    return says(f"{ok.allowed}, or null")(lambda x: x is None or ok(x))


def one_of(*values: Any) -> Callable[[Any], bool]:
    """Exactly one of ``values`` (booleans compared by identity, so 1 is not True)."""
    words = " or ".join("true" if v is True else "false" if v is False else repr(v) for v in values)
    return says(words)(lambda x: any(
        x is v if isinstance(v, bool) else (x == v and not isinstance(x, bool)) for v in values
    ))  # fmt: skip


@says("a finite number")
def number(x: Any) -> bool:
    """A finite int or float (not a bool): NaN and inf are no setting's value."""
    if isinstance(x, bool) or not isinstance(x, int | float):
        return False
    if isinstance(x, int):  # an int past float's range is no number a setting can hold
        return abs(x) <= sys.float_info.max
    return math.isfinite(x)


@says("a number > 0")
def positive(x: Any) -> bool:
    return number(x) and x > 0


@says("a number >= 0")
def non_negative(x: Any) -> bool:
    return number(x) and x >= 0


@says("a number in (0, 1)")
def open_unit_interval(x: Any) -> bool:
    return number(x) and 0.0 < x < 1.0


@says("true or false")
def boolean(x: Any) -> bool:
    return isinstance(x, bool)


@says("a number in [0, 1]")
def unit_interval(x: Any) -> bool:
    return number(x) and 0.0 <= x <= 1.0


def deep_update(base: dict, override: dict) -> dict:
    """``base`` with ``override`` laid over it, nested dicts merged key by key."""
    out = dict(base)
    for k, v in override.items():
        out[k] = (
            deep_update(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
        )
    return out


def flat(values: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested overrides as dotted keys: ``{"ppo": {"lr": 1}}`` -> ``{"ppo.lr": 1}`` (an empty
    section stays a key of its own); :func:`nested` is its inverse."""
    out: dict[str, Any] = {}
    for k, v in values.items():
        key = f"{prefix}{k}"
        out.update(flat(v, key + ".") if isinstance(v, dict) and v else {key: v})
    return out


def nested(dotted: dict[str, Any]) -> dict[str, Any]:
    """``{"ppo.lr": 1e-4}`` -> ``{"ppo": {"lr": 1e-4}}``: dotted keys (a plan's ``set``, a
    tuning space's values, a study's overrides per method) as the nested overrides a run
    takes."""
    out: dict = {}
    for key, value in dotted.items():
        *parents, last = key.split(".")
        node = out
        for part in parents:
            node = node.setdefault(part, {})
        node[last] = value
    return out


def check_sections(config: Any) -> None:
    """Raise :class:`ConfigError` where a nested config (e.g. ``MBPGEConfig.ppo``) is not of
    its config class, at any depth: ``MBPGEConfig(ppo={...})`` fails here, not deep inside a
    run."""
    defaults = type(config)()
    for f in dataclasses.fields(config):
        default, value = getattr(defaults, f.name), getattr(config, f.name)
        if dataclasses.is_dataclass(default):
            if type(value) is not type(default):
                raise ConfigError(
                    f"{type(config).__name__}.{f.name} must be a {type(default).__name__}, got "
                    f"{type(value).__name__} {value!r} (from a dict: mbpge.config.config_from_dict)"
                )
            check_sections(value)


REMOVED: dict[str, dict[str, Any]] = {
    "MBPGEConfig": {"value_targets": "all", "epochs_by_real": False, "on_diverge": "drop"},
}
"""Switches screened and removed, per config class: key -> the value that is Algorithm 2. A
record or checkpoint that holds the key at that value still loads (the run is Algorithm 2
there); any other value is refused, pointing to docs/switches.md (which commit runs it)."""


def drop_removed(cls: type, values: dict[str, Any]) -> dict[str, Any]:
    """``values`` without the :data:`REMOVED` keys of ``cls`` that hold their default."""
    removed = REMOVED.get(cls.__name__, {})
    out = {}
    for k, v in values.items():
        if k in removed:
            if v != removed[k]:
                raise ConfigError(
                    f"{cls.__name__}.{k} = {v!r} was a screened switch that is removed; "
                    "docs/switches.md names the commit whose code runs it"
                )
            continue
        out[k] = v
    return out


def config_from_dict(cls: type, values: dict[str, Any]) -> Any:
    """Build config dataclass ``cls`` from a dict, rejecting unknown keys by name and a plain
    value given for a nested section."""
    if not isinstance(values, dict):
        raise ConfigError(
            f"{cls.__name__} is built from a mapping of its keys, got {type(values).__name__} "
            f"{values!r}"
        )
    fields = {f.name: f for f in dataclasses.fields(cls)}
    values = drop_removed(cls, values)
    unknown = sorted(set(values) - set(fields))
    if unknown:
        raise ConfigError(
            f"unknown {cls.__name__} keys {unknown}; allowed keys: {', '.join(sorted(fields))}"
        )
    defaults = cls()
    kwargs = {}
    for k, v in values.items():
        default = getattr(defaults, k)
        if dataclasses.is_dataclass(default):
            if not isinstance(v, dict):
                raise ConfigError(
                    f"{cls.__name__}.{k} is a section ({type(default).__name__}); give its "
                    f"keys (e.g. {k}.KEY=VALUE), not the value {v!r}"
                )
            v = config_from_dict(type(default), v)
        elif isinstance(v, list) and "tuple" in str(fields[k].type):
            v = tuple(v)  # a field declared a tuple (YAML and JSON give lists)
        kwargs[k] = v
    return cls(**kwargs)
