"""Run folders: ``config.yaml``, ``progress.csv`` (one row per iteration), ``summary.json``.

A run folder is ``OUT/<task>/<algo>/seed<seed>``; every launcher writes the same files.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import os
import signal
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch
import yaml

from mbpge.algorithms import ALGORITHMS
from mbpge.algorithms.base import Algorithm, deep_update
from mbpge.checkpoint import atomic_torch_save
from mbpge.config import ConfigError, config_from_dict
from mbpge.experiments.provenance import provenance
from mbpge.hardware import resolve_bf16
from mbpge.tasks import available_tasks, make_task
from mbpge.tasks.base import PROFILES, is_task

# CLI names -> (registered algorithm, config overrides that define the variant)
ALGO_VARIANTS: dict[str, tuple[str, dict[str, Any]]] = {
    "ppo": ("ppo", {}),
    "trpo": ("trpo", {}),
    "mbpge": ("mbpge", {}),
    "mbpge-det": ("mbpge", {"deterministic_model": True}),
    "mbmpo": ("mbmpo", {}),
}


def run_dir(out: str | Path, task: str, algo: str, seed: int) -> Path:
    return Path(out) / task / algo / f"seed{seed}"


def resolve_config(
    algo: str,
    overrides: dict[str, Any] | None = None,
    task: str | None = None,
    device: str | None = None,
    profile: str = "default",
):
    """The algorithm class and its fully resolved config (the profile's defaults with the
    paper's per-task settings, the variant, user overrides), validated before any work starts.
    With ``device``, values that depend on the hardware (``model.bf16 = 'auto'``) are resolved
    for it, as a run does."""
    if algo not in ALGO_VARIANTS:
        raise ConfigError(f"unknown algo {algo!r}; allowed: {', '.join(ALGO_VARIANTS)}")
    if profile not in PROFILES:
        raise ConfigError(f"unknown profile {profile!r}; allowed: {', '.join(PROFILES)}")
    if task is not None and not is_task(task):
        raise ConfigError(
            f"unknown task {task!r}; allowed: {', '.join(available_tasks())}, or a registered "
            "Gymnasium id with Box spaces (its reward and termination are then learned)"
        )
    name, variant = ALGO_VARIANTS[algo]
    cls = ALGORITHMS[name]
    values = dataclasses.asdict(cls.default_config(task, profile))
    values = deep_update(values, variant)
    values = deep_update(values, overrides or {})
    config = config_from_dict(cls.config_cls, values)
    cls.validate_config(config)
    if device is not None and hasattr(config, "model"):
        config.model.bf16 = resolve_bf16(config.model.bf16, device)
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


class RunInterrupted(Exception):
    """Training stopped by SIGTERM/SIGINT after a checkpoint was written; resume with --resume."""

    def __init__(self, folder: Path, signum: int) -> None:
        super().__init__(
            f"run {folder} interrupted by signal {signum}; checkpoint saved, continue with --resume"
        )
        self.folder, self.signum = folder, signum


def save_checkpoint(agent: Algorithm, folder: Path) -> Path:
    """``checkpoints/latest.pt`` written atomically; the one it replaces is kept as
    ``previous.pt`` until the new one is complete on disk."""
    ckpt_dir = folder / "checkpoints"
    latest, previous = ckpt_dir / "latest.pt", ckpt_dir / "previous.pt"
    tmp = ckpt_dir / "latest.pt.new"
    atomic_torch_save(agent.state_dict(), tmp)  # complete before anything is replaced
    if latest.exists():
        os.replace(latest, previous)
    os.replace(tmp, latest)
    return latest


def _truncate_progress(path: Path, iteration: int) -> float:
    """Drop rows written after the checkpoint (they are recomputed); returns the last wall_s."""
    if not path.exists():
        return 0.0
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows:
        return 0.0
    keep = [r for r in rows if float(r["iteration"]) <= iteration]
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(keep)
    return float(keep[-1]["wall_s"]) if keep else 0.0


def _stored_meta(folder: Path, meta: dict[str, Any]) -> tuple[dict[str, Any], Any, Any]:
    """(settings, steps, provenance) of the run recorded in ``folder/config.yaml``, its
    settings comparable with ``meta`` (folders from before profiles lack two keys)."""
    stored = yaml.safe_load((folder / "config.yaml").read_text())
    steps = stored.pop("steps", None)
    prov = stored.pop("provenance", None)
    stored.setdefault("profile", "default")
    stored.setdefault("obs_dim", meta["obs_dim"])
    return stored, steps, prov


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
    resume: bool = False,
    checkpoint_every: int = 10,
    tensorboard: bool = True,
    label: str | None = None,
    on_iteration: Callable[[dict[str, float]], None] | None = None,
    profile: str = "default",
) -> Path:
    """Train one run into its folder and return the folder. Everything is validated first;
    a finished run (``summary.json`` present) is skipped. Checkpoints every
    ``checkpoint_every`` iterations and on SIGTERM/SIGINT (then :class:`RunInterrupted`).
    ``label`` names the run's folder (default: ``algo``); ``on_iteration(stats)`` is called after
    every iteration (the Ray launcher reports from it). ``profile`` picks the defaults and the
    task variant ('default' or 'paper')."""
    if not isinstance(steps, int) or steps < 1:
        raise ConfigError(f"steps must be a positive integer, got {steps!r}")
    if not isinstance(seed, int) or seed < 0:
        raise ConfigError(f"seed must be a non-negative integer, got {seed!r}")
    if not isinstance(checkpoint_every, int) or checkpoint_every < 1:
        raise ConfigError(f"checkpoint_every must be an integer >= 1, got {checkpoint_every!r}")
    if device not in ("cpu", "cuda") or (device == "cuda" and not torch.cuda.is_available()):
        raise ConfigError(
            f"device {device!r} is not available here; allowed: cpu"
            + (", cuda" if torch.cuda.is_available() else "")
        )
    # also checks the task and profile names
    cls, config = resolve_config(algo, overrides, task, device, profile)
    task_obj = make_task(task, profile=profile)
    label = label or algo
    folder = run_dir(out, task, label, seed)
    meta = {
        "algo": algo,
        "label": label,
        "task": task,
        "profile": profile,
        "obs_dim": task_obj.obs_dim,
        "seed": seed,
        "device": device,
        "horizon": task_obj.horizon,
        "config": dataclasses.asdict(config),
    }
    meta = json.loads(json.dumps(meta))  # plain YAML types (tuples become lists)
    if (folder / "summary.json").exists():
        # finished run: nothing to do, if it is the run that was asked for
        stored, stored_steps, _ = _stored_meta(folder, meta)
        if stored != meta or stored_steps != steps:
            raise ConfigError(
                f"{folder} holds a finished run with other settings "
                f"(steps {stored_steps} vs {steps}, or its config.yaml differs); "
                "choose another --out or --label (nothing was overwritten)"
            )
        return folder
    latest = folder / "checkpoints" / "latest.pt"
    progress_csv = folder / "progress.csv"
    resumed_from = None
    if resume:
        if not latest.exists():
            raise ConfigError(f"--resume: no checkpoint at {latest}")
        stored, _, resumed_from = _stored_meta(folder, meta)  # may resume on another machine
        if stored != meta:
            raise ConfigError(
                f"--resume: the resolved config differs from {folder}/config.yaml; "
                "resume with the same --algo/--task/--profile/--seed/--set as the original "
                "(model.bf16 "
                "'auto' resolves per machine: --set model.bf16=true or false to match it)"
            )
        agent: Algorithm = cls.load(latest, device=device)  # CheckpointError if unreadable
        wall0 = _truncate_progress(progress_csv, agent.iteration)
    else:
        if progress_csv.exists() or latest.exists():
            raise ConfigError(
                f"{folder} holds an unfinished run; pass --resume to continue it "
                "or choose another --out (nothing was overwritten)"
            )
        folder.mkdir(parents=True, exist_ok=True)
        agent = cls(task_obj, config, seed=seed, device=device, profile=profile)
        wall0 = 0.0
    prov = provenance(device)
    if resume and resumed_from is not None:
        prov["resumed_from"] = resumed_from  # the code that made the first part of the run
    record = {**meta, "steps": steps, "provenance": prov}
    (folder / "config.yaml").write_text(yaml.safe_dump(record, sort_keys=False))
    writer = ProgressWriter(progress_csv)
    tb = None
    if tensorboard:
        from torch.utils.tensorboard import SummaryWriter

        tb = SummaryWriter(log_dir=str(folder / "tensorboard"))
    stop: list[int] = []

    def on_signal(signum, frame):  # finish the iteration, checkpoint, then stop
        stop.append(signum)

    # handlers can only be set from the main thread (Ray runs function trainables in a thread;
    # there Ray's own stop mechanism applies and checkpoints stay periodic)
    in_main = threading.current_thread() is threading.main_thread()
    sigs = (signal.SIGTERM, signal.SIGINT) if in_main else ()
    old = {sig: signal.signal(sig, on_signal) for sig in sigs}
    t0 = time.perf_counter()

    def log(a: Algorithm, stats: dict[str, float]) -> bool:
        row = {"wall_s": wall0 + time.perf_counter() - t0, **stats}
        writer.write(row)
        if tb is not None:
            for k, v in row.items():
                if isinstance(v, int | float) and math.isfinite(v):
                    tb.add_scalar(k, v, global_step=int(stats["real_steps"]))
        if stop or a.iteration % checkpoint_every == 0:
            save_checkpoint(a, folder)
        if on_iteration is not None:
            on_iteration(stats)
        return not stop

    try:
        agent.learn(steps, callback=log, progress=progress)
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)
        if tb is not None:
            tb.close()
    if stop:
        raise RunInterrupted(folder, stop[0])
    wall = wall0 + time.perf_counter() - t0
    save_checkpoint(agent, folder)
    ev = agent.evaluate(eval_episodes)
    last = agent.history[-1] if agent.history else {}
    summary = {
        "algo": algo,
        "task": task,
        "profile": profile,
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
        "provenance": prov,
    }
    (folder / "summary.json").write_text(json.dumps(summary, indent=2))
    return folder
