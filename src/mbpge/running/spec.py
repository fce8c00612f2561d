"""What a run is (:class:`RunSpec`) and what it resolves to before anything is written
(:func:`resolve_run` -> :class:`ResolvedRun`): the names, the config, the task, the folder."""

from __future__ import annotations

import dataclasses
import json
import logging
import os
from dataclasses import KW_ONLY, dataclass, field
from pathlib import Path
from typing import Any

import torch

from mbpge.algorithms import ALGO_VARIANTS, ALGORITHMS
from mbpge.algorithms.base import Algorithm
from mbpge.config import (
    ConfigError,
    as_int,
    config_from_dict,
    deep_update,
    positive_int,
    require,
    seed_value,
    step_count,
)
from mbpge.running.run_folder import is_utf8
from mbpge.tasks import Task, available_tasks, make_task
from mbpge.tasks.base import check_profile, is_task

log = logging.getLogger("mbpge")


@dataclass(frozen=True)
class RunSpec:
    """What one run is, from the CLI, the launchers, Ray and Python alike: an algorithm (or a
    named variant) on a task, its seed and real steps, config overrides, and where it trains,
    :func:`run_dir` ``(out, task, label, seed)``."""

    algo: str
    task: str
    _: KW_ONLY  # the rest by name: a positional seed / steps swap cannot happen
    seed: int
    steps: int
    out: str = "runs"
    label: str | None = None
    """The run's folder and curve name (None: ``algo``)."""
    overrides: dict[str, Any] = field(default_factory=dict)
    profile: str = "default"
    horizon: int | None = None
    """Episode length (None: the task's own, 200 for the paper's tasks)."""
    eval_every: int | None = None
    """Real steps between periodic evaluations (None: none)."""
    eval_episodes: int = 10
    device: str = "cpu"
    checkpoint_every: int = 10
    """Iterations between checkpoints (also after each evaluation and on SIGTERM/SIGINT)."""

    def __hash__(self) -> int:
        return hash((self.algo, self.task, self.seed, self.name))

    @property
    def name(self) -> str:
        """The run's label: ``label``, else ``algo``."""
        return self.label or self.algo

    @property
    def folder(self) -> Path:
        return run_dir(self.out, self.task, self.name, self.seed)


"""The most real steps a run takes: past it a count is a typo (a run of 10^12 steps would take
years here)."""


FOLDER_NAME = (
    "a UTF-8 name of at most 255 bytes without '/', '\\', NUL, control characters (a newline) "
    "or spaces at its ends, that is not '.' or '..'"
)
"""What :func:`is_folder_name` allows, in the words of its errors."""


def is_folder_name(name: Any) -> bool:
    """``name`` names one folder inside another (a label, a plan's runs folder)."""
    return (
        isinstance(name, str)
        and name not in ("", ".", "..")
        and not any(c in name for c in "/\\")
        and all(ord(c) >= 32 and ord(c) != 127 for c in name)
        and is_utf8(name)
        and len(name.encode()) <= 255
        and name == name.strip()  # a space at an end is invisible in every report
    )


def shown_name(name: Any) -> str:
    """``name`` quoted as a user typed it (``'a\\b'``, not ``'a\\\\b'``); a name with a
    control character as Python writes it (``'x\\ny'``), so that the error stays one line."""
    if isinstance(name, str) and name.isprintable():
        return f"'{name}'"
    if isinstance(name, str) and not is_utf8(name):  # the bytes as given: b'a\\xff/b'
        return repr(os.fsencode(name))
    return repr(name)


def check_label(label: str | None) -> None:
    """:class:`ConfigError` unless ``label`` names one folder inside ``OUT/<task>``."""
    if label is not None and not is_folder_name(label):
        raise ConfigError(
            f"--label {shown_name(label)} is not a folder name; allowed: {FOLDER_NAME} (it names "
            "OUT/<task>/<label>)"
        )


def run_dir(out: str | Path, task: str, algo: str, seed: int) -> Path:
    return Path(out) / task / algo / f"seed{seed}"


def build_task(name: str, profile: str = "default", horizon: int | None = None) -> Task:
    """:func:`make_task`, its refusals as :class:`ConfigError` (a user's input)."""
    try:
        known = is_task(name)
    except ValueError as e:  # module:id whose module does not import
        raise ConfigError(str(e)) from None
    if not known:
        raise ConfigError(
            f"unknown task {name!r}; allowed: {', '.join(available_tasks())}, a registered "
            "Gymnasium id with Box spaces (its reward and termination are then learned), or "
            "module:id to import the module that registers it"
        )
    try:
        return make_task(name, horizon=horizon, profile=profile)
    except (ValueError, TypeError) as e:
        raise ConfigError(str(e)) from None


def run_config(
    algo: str,
    overrides: dict[str, Any] | None = None,
    task: str | None = None,
    device: str | None = None,
    profile: str = "default",
    horizon: int | None = None,
):
    """The algorithm class and the config a run of ``algo`` on ``task`` (``horizon`` steps an
    episode; None: the task's own) records: the
    profile's defaults with the paper's per-task settings, the variant, the user's overrides,
    then :meth:`Algorithm.resolve_config` (validation; the learned heads ``task`` needs and
    the model's layer sizes; with ``device``, ``model.bf16='auto'`` for that hardware)."""
    if algo not in ALGO_VARIANTS:
        raise ConfigError(f"unknown algo {algo!r}; allowed: {', '.join(ALGO_VARIANTS)}")
    check_profile(profile)
    task_obj = build_task(task, profile, horizon) if task is not None else None
    return task_config(algo, overrides, task, task_obj, device, profile)


def task_config(algo: str, overrides, task: str | None, task_obj: Task | None, device, profile):
    """:func:`run_config` for the task named ``task`` already built (``task_obj``; None and
    None for no task)."""
    name, variant = ALGO_VARIANTS[algo]
    cls = ALGORITHMS[name]
    horizon_of = task_obj.horizon if task_obj is not None else None
    values = dataclasses.asdict(cls.default_config(task, profile, horizon_of))
    values = deep_update(deep_update(values, variant), overrides or {})
    config = config_from_dict(cls.config_cls, values)
    return cls, cls.resolve_config(config, task_obj, device)


def plain(x: Any) -> Any:
    """Plain YAML/JSON types (tuples become lists), as a record is read back."""
    return json.loads(json.dumps(x))


@dataclasses.dataclass
class ResolvedRun:
    """Everything a run is, checked and resolved before anything is written."""

    cls: type[Algorithm]
    config: Any
    task: Task
    steps: int
    checkpoint_every: int
    eval_episodes: int
    record: dict[str, Any]
    """``config.yaml`` less ``steps`` and ``provenance``."""
    eval_every: int | None = None
    """Real steps between periodic evaluations (``evaluations.csv``); None: none."""

    @property
    def seed(self) -> int:
        return self.record["seed"]

    def new_agent(self) -> Algorithm:
        r = self.record
        return self.cls(self.task, self.config, r["seed"], r["device"], r["profile"])

    def same_run(self, stored: dict[str, Any]) -> bool:
        """Whether ``stored`` (a ``config.yaml``) records this run, its config compared as
        resolved (records from before a value was resolved still match)."""
        stored = {k: v for k, v in stored.items() if k not in ("steps", "provenance")}
        stored.setdefault("profile", "default")  # records from before profiles
        stored.setdefault("obs_dim", self.record["obs_dim"])
        try:
            config = config_from_dict(self.cls.config_cls, stored["config"])
            resolved = self.cls.resolve_config(config, self.task, self.record["device"])
        except ConfigError:
            return False
        return {**stored, "config": plain(dataclasses.asdict(resolved))} == self.record


def resolve_run(spec: RunSpec) -> ResolvedRun:
    """Every input of the run ``spec`` checked and resolved (nothing written)."""
    if not isinstance(spec, RunSpec):
        raise TypeError(f"resolve_run takes a RunSpec, got {type(spec).__name__}")
    check_label(spec.label)
    steps, seed = as_int(spec.steps), as_int(spec.seed)
    if not step_count(steps):
        raise ConfigError(f"steps must be {step_count.allowed}, got {steps!r}")
    require(seed, seed_value, "seed")
    if spec.eval_every is not None and isinstance(spec.eval_every, int) and spec.eval_every > steps:
        raise ConfigError(f"eval_every = {spec.eval_every} is past steps = {steps}: the run would "
                          "never evaluate; allowed: eval_every <= steps")  # fmt: skip
    for name, value in (("checkpoint_every", spec.checkpoint_every),
                        ("eval_episodes", spec.eval_episodes)):  # fmt: skip
        require(value, positive_int, name)
    if spec.eval_every is not None:  # real steps: a run's bound
        require(spec.eval_every, step_count, "eval_every")
    device = spec.device
    if device not in ("cpu", "cuda") or (device == "cuda" and not torch.cuda.is_available()):
        raise ConfigError(
            f"device {device!r} is not available here; allowed: cpu"
            + (", cuda" if torch.cuda.is_available() else "")
        )
    if spec.algo not in ALGO_VARIANTS:
        raise ConfigError(f"unknown algo {spec.algo!r}; allowed: {', '.join(ALGO_VARIANTS)}")
    check_profile(spec.profile)
    task_obj = build_task(spec.task, spec.profile, spec.horizon)  # once per run
    cls, config = task_config(spec.algo, spec.overrides, spec.task, task_obj, device, spec.profile)
    record = {
        "algo": spec.algo,
        "label": spec.name,
        "task": spec.task,
        "profile": spec.profile,
        "obs_dim": task_obj.obs_dim,
        "seed": seed,
        "device": device,
        "horizon": task_obj.horizon,
        "config": dataclasses.asdict(config),
    }
    if spec.eval_every is not None:  # runs without it keep the record they always had
        record["eval_every"] = spec.eval_every
        record["eval_episodes"] = spec.eval_episodes
    return ResolvedRun(
        cls, config, task_obj, steps, spec.checkpoint_every, spec.eval_episodes, plain(record),
        spec.eval_every,
    )  # fmt: skip
