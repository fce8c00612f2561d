"""Training one run into its folder (``OUT/<task>/<label>/seed<seed>``, :class:`RunFolder`).

:func:`train_run` reads top to bottom: check every input (nothing written yet), take the
folder's lock, start or resume the agent, record what runs, train with the loggers watching,
summarise. Every launcher (CLI, local pool, Ray) calls it, so all write the same files.
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import json
import logging
import math
import signal
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import torch

from mbpge.algorithms import ALGORITHMS
from mbpge.algorithms.base import Algorithm, deep_update
from mbpge.algorithms.mbpge import PLUS_FM_SETTINGS, PLUS_SETTINGS
from mbpge.callbacks import CSVLogger, ProgressBar, TensorBoardLogger
from mbpge.config import ConfigError, config_from_dict
from mbpge.experiments.provenance import provenance
from mbpge.experiments.run_folder import RunFolder, check_writable
from mbpge.tasks import Task, available_tasks, make_task
from mbpge.tasks.base import check_profile, is_task

log = logging.getLogger("mbpge")

# CLI names -> (registered algorithm, config overrides that define the variant)
ALGO_VARIANTS: dict[str, tuple[str, dict[str, Any]]] = {
    "ppo": ("ppo", {}),
    "trpo": ("trpo", {}),
    "mbpge": ("mbpge", {}),
    "mbpge-det": ("mbpge", {"deterministic_model": True}),
    "mbpge-plus": ("mbpge", PLUS_SETTINGS),  # beyond the paper: its switches, in one place
    "mbpge-plus-fm4-cap14": ("mbpge", PLUS_FM_SETTINGS),  # beyond the paper: plus, 4x imagined
    "mbmpo": ("mbmpo", {}),
}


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


def resolve_config(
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
    name, variant = ALGO_VARIANTS[algo]
    cls = ALGORITHMS[name]
    values = dataclasses.asdict(cls.default_config(task, profile))
    values = deep_update(deep_update(values, variant), overrides or {})
    config = config_from_dict(cls.config_cls, values)
    return cls, cls.resolve_config(config, task_obj, device)


def plain(x: Any) -> Any:
    """Plain YAML/JSON types (tuples become lists), as a record is read back."""
    return json.loads(json.dumps(x))


@dataclasses.dataclass
class RunPlan:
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


def plan_run(
    algo: str,
    task: str,
    steps: int,
    seed: int,
    overrides: dict[str, Any] | None,
    device: str,
    label: str | None,
    profile: str,
    checkpoint_every: int = 10,
    eval_episodes: int = 10,
    horizon: int | None = None,
    eval_every: int | None = None,
) -> RunPlan:
    """Every input of a run checked and resolved (nothing written): ``horizon`` steps an
    episode (None: the task's own), a periodic evaluation every ``eval_every`` real steps
    (None: none). (11 parameters: the CLI's options of one run, each checked here once.)"""
    for name, value, low in (("steps", steps, 1), ("seed", seed, 0)):
        if not isinstance(value, int) or isinstance(value, bool) or value < low:
            raise ConfigError(f"{name} must be an integer >= {low}, got {value!r}")
    counts = [("checkpoint_every", checkpoint_every), ("eval_episodes", eval_episodes)]
    if eval_every is not None:
        counts.append(("eval_every", eval_every))
    for name, value in counts:
        if not isinstance(value, int) or isinstance(value, bool) or value < 1:
            raise ConfigError(f"{name} must be an integer >= 1, got {value!r}")
    if device not in ("cpu", "cuda") or (device == "cuda" and not torch.cuda.is_available()):
        raise ConfigError(
            f"device {device!r} is not available here; allowed: cpu"
            + (", cuda" if torch.cuda.is_available() else "")
        )
    cls, config = resolve_config(algo, overrides, task, device, profile, horizon)  # all names
    task_obj = build_task(task, profile, horizon)
    record = {
        "algo": algo,
        "label": label or algo,
        "task": task,
        "profile": profile,
        "obs_dim": task_obj.obs_dim,
        "seed": seed,
        "device": device,
        "horizon": task_obj.horizon,
        "config": dataclasses.asdict(config),
    }
    if eval_every is not None:  # runs without it keep the record they always had
        record["eval_every"] = eval_every
        record["eval_episodes"] = eval_episodes
    return RunPlan(
        cls, config, task_obj, steps, checkpoint_every, eval_episodes, plain(record), eval_every
    )


class RunInterrupted(Exception):
    """Training stopped by SIGTERM/SIGINT after a checkpoint was written; resume with --resume."""

    def __init__(self, folder: Path, signum: int) -> None:
        super().__init__(
            f"run {folder} interrupted by signal {signum}; checkpoint saved, continue with --resume"
        )
        self.folder, self.signum = folder, signum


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
    horizon: int | None = None,
    eval_every: int | None = None,
) -> Path:
    """Train one run into its folder and return the folder. Everything is checked before
    anything is written; one process at a time writes a folder; a finished run (its
    ``summary.json`` present) that is the run asked for is skipped. Checkpoints every
    ``checkpoint_every`` iterations and on SIGTERM/SIGINT (then :class:`RunInterrupted`).
    ``label`` names the run's folder (default: ``algo``); ``on_iteration(stats)`` is called after
    every iteration (the Ray launcher reports from it). ``profile`` picks the defaults and the
    task variant ('default' or 'paper'); ``horizon`` the episode length (None: the task's own);
    ``eval_every`` adds a periodic evaluation (``evaluations.csv``: ``eval_episodes`` episodes
    of the mean action on a separate env, its steps not counted) every that many real steps.
    (17 parameters: every option of a run, keywords with defaults, as the launchers pass them.)"""
    plan = plan_run(
        algo,
        task,
        steps,
        seed,
        overrides,
        device,
        label,
        profile,
        checkpoint_every,
        eval_episodes,
        horizon,
        eval_every,
    )
    folder = RunFolder(run_dir(out, task, plan.record["label"], seed))
    check_writable(folder.path)
    if resume and not folder.started:
        raise ConfigError(
            f"--resume: {folder.path} holds no run (no config.yaml, progress.csv or checkpoint); "
            "start it without --resume"
        )
    with folder.lock():
        if folder.finished:
            stored = folder.read_record()
            if not (resume and extends(plan, stored)):
                check_finished(plan, folder.path, stored)
                return folder.path
            # a longer run is the finished one continued: learn() is cumulative and the final
            # checkpoint precedes the evaluation, which leaves training randomness untouched
            folder.set_summary_aside(stored["steps"])
        agent, run_log, resumed_from = open_run(plan, folder, resume)
        prov = provenance(device)
        if resumed_from is not None:
            prov["resumed_from"] = resumed_from  # the code that made the first part of the run
        folder.write_record({**plan.record, "steps": steps, "provenance": prov})
        folder.remove_stale_temps()
        stopped = train(agent, plan, folder, run_log, progress, tensorboard, on_iteration)
        if stopped is not None:
            raise RunInterrupted(folder.path, stopped)
        finish(agent, plan, folder, run_log, prov)
    return folder.path


def extends(plan: RunPlan, stored: dict[str, Any]) -> bool:
    """The finished run recorded in ``stored`` is this plan's run, asked for more real steps."""
    steps = stored.get("steps")
    return plan.same_run(stored) and isinstance(steps, int) and steps < plan.steps


def check_finished(plan: RunPlan, path: Path, stored: dict[str, Any]) -> None:
    if not plan.same_run(stored) or stored.get("steps") != plan.steps:
        raise ConfigError(
            f"{path} holds a finished run with other settings (steps "
            f"{stored.get('steps')} vs {plan.steps}, or its config.yaml differs); choose another "
            "--out or --label, or pass --resume with the same settings and more --steps to "
            "extend it (nothing was overwritten)"
        )


@dataclasses.dataclass
class RunLog:
    """What a run logs besides the agent's history, saved in its checkpoints so that a resumed
    run rebuilds its files whole: wall seconds after each iteration (evaluations excluded) and
    the periodic evaluations' rows."""

    wall_s: list[float] = dataclasses.field(default_factory=list)
    evaluations: list[dict[str, float]] = dataclasses.field(default_factory=list)

    def state(self) -> dict[str, Any]:
        return {"wall_s": list(self.wall_s), "evaluations": [dict(e) for e in self.evaluations]}


def open_run(plan: RunPlan, folder: RunFolder, resume: bool) -> tuple[Algorithm, RunLog, Any]:
    """(agent, its :class:`RunLog` so far, provenance of the run's first part).
    A new run, or the one in ``folder`` continued from its newest readable checkpoint (from
    iteration 0 when it was stopped before its first checkpoint: runs are deterministic)."""
    if not resume:
        if folder.started:
            raise ConfigError(
                f"{folder.path} holds an unfinished run; pass --resume to continue it "
                "or choose another --out (nothing was overwritten)"
            )
        return plan.new_agent(), RunLog(), None
    record = folder.read_record()
    if not plan.same_run(record):
        raise ConfigError(
            f"--resume: the resolved config differs from {folder.record_path}; resume with the "
            "same --algo/--task/--profile/--seed/--set as the original (model.bf16 'auto' "
            "resolves per machine: --set model.bf16=true or false to match it)"
        )
    state = folder.load_checkpoint()
    if state is None:
        log.warning("warning: %s has no checkpoint; starting it from iteration 0", folder.path)
        return plan.new_agent(), RunLog(), record.get("provenance")
    agent = plan.cls.from_state(state, plan.record["device"], plan.task, str(folder.latest))
    run = state.get("run") or {}
    walls = run.get("wall_s") or logged_walls(folder, agent.history)
    evaluations = [dict(e) for e in run.get("evaluations") or []]
    return agent, RunLog([float(w) for w in walls], evaluations), record.get("provenance")


def logged_walls(folder: RunFolder, history: list[dict[str, float]]) -> list[float]:
    """``wall_s`` of each iteration of ``history`` as ``progress.csv`` logged it (NaN where it
    did not): checkpoints from before the run's wall times were saved in them."""
    logged: dict[float, float] = {}
    with contextlib.suppress(OSError, csv.Error):
        with open(folder.progress_path, newline="") as f:
            for row in csv.DictReader(f):
                with contextlib.suppress(KeyError, TypeError, ValueError):
                    logged[float(row["iteration"])] = float(row["wall_s"])
    return [logged.get(float(h["iteration"]), math.nan) for h in history]


@contextlib.contextmanager
def stop_on_signals() -> Iterator[list[int]]:
    """Collects SIGTERM/SIGINT instead of dying on them, so that the iteration in progress
    ends and is checkpointed. Handlers can only be set from the main thread (Ray runs function
    trainables in a thread; there Ray's own stop mechanism applies and checkpoints stay
    periodic)."""
    stop: list[int] = []
    in_main = threading.current_thread() is threading.main_thread()
    sigs = (signal.SIGTERM, signal.SIGINT) if in_main else ()
    old = {sig: signal.signal(sig, lambda signum, frame: stop.append(signum)) for sig in sigs}
    try:
        yield stop
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)


def save_checkpoint(agent: Algorithm, folder: RunFolder, run_log: RunLog) -> Path:
    """The agent's state with the run's :class:`RunLog` (so ``progress.csv`` and
    ``evaluations.csv`` can be rebuilt whole from it)."""
    return folder.save_checkpoint({**agent.state_dict(), "run": run_log.state()})


def evaluation_due(agent: Algorithm, plan: RunPlan, run_log: RunLog) -> bool:
    """A periodic evaluation is due once the real steps pass the next multiple of
    ``eval_every`` (one evaluation where an iteration passes several)."""
    if plan.eval_every is None:
        return False
    last = run_log.evaluations[-1]["real_steps"] if run_log.evaluations else 0
    return agent.real_steps // plan.eval_every > int(last) // plan.eval_every


def periodic_evaluation(agent: Algorithm, plan: RunPlan) -> dict[str, float]:
    """One row of ``evaluations.csv``: ``eval_episodes`` episodes of the mean action on a
    separate env (:meth:`Algorithm.evaluate`; training randomness untouched)."""
    t0 = time.perf_counter()
    ev = agent.evaluate(plan.eval_episodes)
    return {
        "iteration": agent.iteration,
        "real_steps": agent.real_steps,
        "eval_return_mean": ev["return_mean"],
        "eval_return_std": ev["return_std"],
        "eval_length_mean": ev["length_mean"],
        "time_eval_s": time.perf_counter() - t0,
    }


def train(
    agent: Algorithm,
    plan: RunPlan,
    folder: RunFolder,
    run_log: RunLog,
    progress: bool,
    tensorboard: bool,
    on_iteration: Callable[[dict[str, float]], None] | None,
) -> int | None:
    """``agent.learn`` to ``plan.steps`` with the run's loggers, which start from the history
    the agent carries; returns the signal that stopped it, if one did."""
    walls = run_log.wall_s
    rows = [{"wall_s": w, **h} for w, h in zip(walls, agent.history, strict=True)]
    loggers: list[Any] = [CSVLogger(folder.progress_path, rows)]
    if tensorboard:
        loggers.append(TensorBoardLogger(folder.tensorboard_path, rows))
    evals = CSVLogger(folder.evaluations_path, run_log.evaluations) if plan.eval_every else None
    bar = ProgressBar(plan.steps, agent.real_steps) if progress else None
    wall0 = next((w for w in reversed(walls) if math.isfinite(w)), 0.0)
    t0, eval_s = time.perf_counter(), 0.0
    with stop_on_signals() as stop:

        def after_iteration(a: Algorithm, stats: dict[str, float]) -> bool:
            nonlocal eval_s
            walls.append(wall0 + time.perf_counter() - t0 - eval_s)  # training time only
            for logger in loggers:
                logger.write({"wall_s": walls[-1], **stats})
            if evals is not None and evaluation_due(a, plan, run_log):
                run_log.evaluations.append(periodic_evaluation(a, plan))
                evals.write(run_log.evaluations[-1])
                eval_s += run_log.evaluations[-1]["time_eval_s"]
            if bar is not None:
                bar(a, stats)
            if stop or a.iteration % plan.checkpoint_every == 0:
                save_checkpoint(a, folder, run_log)
            if on_iteration is not None:
                on_iteration(stats)
            return not stop

        try:
            agent.learn(plan.steps, callback=after_iteration)
        finally:
            for closer in (*loggers, bar):
                if hasattr(closer, "close"):
                    closer.close()
    return stop[0] if stop else None


def finish(agent: Algorithm, plan: RunPlan, folder: RunFolder, run_log: RunLog, prov: dict) -> None:
    """The last checkpoint, an evaluation, and ``summary.json`` (which marks the run done)."""
    walls = run_log.wall_s
    save_checkpoint(agent, folder, run_log)
    ev = agent.evaluate(plan.eval_episodes)
    last = agent.history[-1] if agent.history else {}
    wall = walls[-1] if walls else 0.0
    r = plan.record
    summary = {
        "algo": r["algo"],
        "task": r["task"],
        "profile": r["profile"],
        "seed": r["seed"],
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
    folder.write_summary(summary)
