"""Run folders: ``config.yaml``, ``progress.csv`` (one row per iteration), ``summary.json``.

A run folder is ``OUT/<task>/<algo>/seed<seed>``; every launcher writes the same files.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import time
from pathlib import Path
from typing import Any

import yaml

from mbpge.algorithms import ALGORITHMS
from mbpge.algorithms.base import Algorithm, ConfigError, config_from_dict
from mbpge.tasks import available_tasks, make_task

# CLI names -> (registered algorithm, config overrides that define the variant)
ALGO_VARIANTS: dict[str, tuple[str, dict[str, Any]]] = {
    "ppo": ("ppo", {}),
    "trpo": ("trpo", {}),
    "mbpge": ("mbpge", {}),
    "mbpge-det": ("mbpge", {"deterministic_model": True}),
}


def run_dir(out: str | Path, task: str, algo: str, seed: int) -> Path:
    return Path(out) / task / algo / f"seed{seed}"


def _deep_update(base: dict, override: dict) -> dict:
    out = dict(base)
    for k, v in override.items():
        out[k] = (
            _deep_update(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
        )
    return out


def resolve_config(algo: str, overrides: dict[str, Any] | None = None, task: str | None = None):
    """The algorithm class and its fully resolved config (defaults, variant, paper per-task
    settings, user overrides), validated before any work starts."""
    if algo not in ALGO_VARIANTS:
        raise ConfigError(f"unknown algo {algo!r}; allowed: {', '.join(ALGO_VARIANTS)}")
    name, variant = ALGO_VARIANTS[algo]
    cls = ALGORITHMS[name]
    values = dataclasses.asdict(cls.config_cls())
    if name == "mbpge" and task == "Walker2d":
        values["alpha"] = 0.8  # Table 1
    values = _deep_update(values, variant)
    values = _deep_update(values, overrides or {})
    config = config_from_dict(cls.config_cls, values)
    cls.validate_config(config)
    return cls, config


def to_float(v: Any) -> Any:
    return float(v) if isinstance(v, int | float) and not isinstance(v, bool) else v


class ProgressWriter:
    """Appends one CSV row per iteration, flushing each so a crash loses nothing written."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.fields: list[str] | None = None
        if path.exists() and path.stat().st_size > 0:
            with open(path, newline="") as f:
                self.fields = next(csv.reader(f))

    def write(self, row: dict[str, Any]) -> None:
        new = self.fields is None
        if new:
            self.fields = list(row)
        with open(self.path, "a", newline="") as f:
            w = csv.DictWriter(f, fieldnames=self.fields, extrasaction="ignore", restval="")
            if new:
                w.writeheader()
            w.writerow({k: to_float(v) for k, v in row.items()})


def train_run(
    algo: str,
    task: str,
    steps: int,
    seed: int,
    out: str | Path,
    overrides: dict[str, Any] | None = None,
    device: str = "cpu",
    progress: bool = True,
    eval_episodes: int = 10,
) -> Path:
    """Train one run into its folder; returns the folder. Validates everything first."""
    if task not in available_tasks():
        raise ConfigError(f"unknown task {task!r}; allowed: {', '.join(available_tasks())}")
    if not isinstance(steps, int) or steps < 1:
        raise ConfigError(f"steps must be a positive integer, got {steps!r}")
    if not isinstance(seed, int) or seed < 0:
        raise ConfigError(f"seed must be a non-negative integer, got {seed!r}")
    cls, config = resolve_config(algo, overrides, task)
    folder = run_dir(out, task, algo, seed)
    if (folder / "summary.json").exists():
        return folder  # finished run: nothing to do
    folder.mkdir(parents=True, exist_ok=True)
    agent: Algorithm = cls(make_task(task), config, seed=seed, device=device)
    meta = {
        "algo": algo,
        "task": task,
        "seed": seed,
        "steps": steps,
        "device": device,
        "horizon": agent.task.horizon,
        "config": dataclasses.asdict(config),
    }
    (folder / "config.yaml").write_text(yaml.safe_dump(meta, sort_keys=False))
    (folder / "progress.csv").unlink(missing_ok=True)
    writer = ProgressWriter(folder / "progress.csv")
    t0 = time.perf_counter()

    def log(a: Algorithm, stats: dict[str, float]) -> None:
        writer.write({"wall_s": time.perf_counter() - t0, **stats})

    agent.learn(steps, callback=log, progress=progress)
    wall = time.perf_counter() - t0
    ev = agent.evaluate(eval_episodes)
    last = agent.history[-1] if agent.history else {}
    summary = {
        "algo": algo,
        "task": task,
        "seed": seed,
        "real_steps": agent.real_steps,
        "total_steps": agent.total_steps,
        "iterations": agent.iteration,
        "wall_s": wall,
        "s_per_10k_real_steps": wall / max(agent.real_steps, 1) * 1e4,
        "final_train_return": last.get("return_real_mean", math.nan),
        "eval_return_mean": ev["return_mean"],
        "eval_return_std": ev["return_std"],
        "upscale": agent.total_steps / max(agent.real_steps, 1),
    }
    agent.save(folder / "checkpoints" / "final.pt")
    (folder / "summary.json").write_text(json.dumps(summary, indent=2))
    return folder
