"""Study data, beside the code that reads it and out of it: the standard benchmark's runs, the
peers' hyperparameters, the transcribed published rows and the paper's printed figures, each
a YAML file here with its source."""

from __future__ import annotations

import copy
from functools import cache
from pathlib import Path
from typing import Any

import yaml

HERE = Path(__file__).parent


@cache
def _read(name: str) -> Any:
    return yaml.safe_load((HERE / f"{name}.yaml").read_text())


def load(name: str) -> Any:
    """The data of ``studies/<name>.yaml`` (a fresh copy: callers may change it)."""
    if not (HERE / f"{name}.yaml").exists():
        known = ", ".join(sorted(p.stem for p in HERE.glob("*.yaml")))
        raise ValueError(f"no study data {name!r}; there is {known}")
    return copy.deepcopy(_read(name))


def launchable() -> tuple[str, ...]:
    """The names of the study files that ``mbpge reproduce`` launches (they list ``forms``)."""
    return tuple(sorted(p.stem for p in HERE.glob("*.yaml") if "forms" in (_read(p.stem) or {})))
