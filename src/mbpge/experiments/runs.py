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
from mbpge.callbacks import (
    CSVLogger,
    ImaginationWatch,
    ProgressBar,
    TensorBoardLogger,
    imagination_summary,
)
from mbpge.checkpoint import CheckpointError
from mbpge.config import ConfigError, as_int, config_from_dict
from mbpge.experiments.provenance import provenance
from mbpge.experiments.run_folder import RunFolder, check_writable
from mbpge.tasks import Task, available_tasks, make_task
from mbpge.tasks.base import check_profile, is_task

log = logging.getLogger("mbpge")

ALGO_VARIANTS: dict[str, tuple[str, dict[str, Any]]] = {
    **{name: (name, {}) for name in ("ppo", "trpo", "mbpge")},
    **{v: (name, values) for name, cls in ALGORITHMS.items() for v, values in cls.variants.items()},
    "mbmpo": ("mbmpo", {}),
}
"""CLI names -> (registered algorithm, the config values that define the variant): each
algorithm and its named variants, declared beside it (``MBPGE.variants``)."""


def check_label(label: str | None) -> None:
    """:class:`ConfigError` unless ``label`` names one folder inside ``OUT/<task>``."""
    if label is None:
        return
    if (
        not isinstance(label, str)
        or label in ("", ".", "..")
        or any(c in label for c in "/\\\0")
        or len(label.encode()) > 255
    ):
        raise ConfigError(
            f"--label {label!r} is not a folder name; allowed: a name of at most 255 bytes "
            "without '/', '\\' or NUL that is not '.' or '..' (it names OUT/<task>/<label>)"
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
    check_label(label)
    steps, seed = as_int(steps), as_int(seed)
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
    ``checkpoint_every`` iterations, after each periodic evaluation, and on SIGTERM/SIGINT
    (then :class:`RunInterrupted`).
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
    return train_plan(plan, out, progress, resume, tensorboard, on_iteration)


def train_plan(
    plan: RunPlan,
    out: str | Path,
    progress: bool = True,
    resume: bool = False,
    tensorboard: bool = True,
    on_iteration: Callable[[dict[str, float]], None] | None = None,
) -> Path:
    """:func:`train_run` of a checked :class:`RunPlan` into ``OUT/<task>/<label>/seed<seed>``."""
    steps, device = plan.steps, plan.record["device"]
    folder = RunFolder(run_dir(out, plan.record["task"], plan.record["label"], plan.seed))
    check_writable(folder.path)
    if resume and not folder.started:
        raise ConfigError(
            f"--resume: {folder.path} holds no run (no config.yaml, progress.csv or checkpoint); "
            "start it without --resume"
        )
    with folder.lock():
        # every read and check comes first: a refusal leaves the folder as it was
        stored = read_record(plan, folder, resume) if folder.started else None
        extending = None
        if folder.finished:
            if not (resume and extends(plan, stored)):
                check_finished(plan, folder.path, stored)
                if resume:
                    rebuild_logs(plan, folder)
                log.warning(
                    "note: %s is finished (%s real steps); nothing to do",
                    folder.path,
                    f"{stored['steps']:,}",
                )
                return folder.path
            # a longer run is the finished one continued: learn() is cumulative and the final
            # checkpoint precedes the evaluation, which leaves training randomness untouched
            extending = stored["steps"]
            folder.check_summary_aside(extending)
        agent, run_log, resumed_from = open_run(plan, folder, resume, stored)
        if extending is not None:
            folder.set_summary_aside(extending)  # the first write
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


def read_record(plan: RunPlan, folder: RunFolder, resume: bool) -> dict[str, Any] | None:
    """The folder's ``config.yaml``; with ``resume``, one that is missing or damaged is rebuilt
    from a checkpoint of this very run (with a warning), else None is returned for a folder
    whose run never wrote one."""
    try:
        return folder.read_record()
    except ConfigError as e:
        if not resume or not folder.checkpoint_files():
            if not folder.record_path.exists() and not folder.finished:
                return None  # stopped before its record (e.g. a progress.csv alone)
            raise ConfigError(f"{e}; --resume rebuilds it from the run's checkpoint") from None
        loaded = load_agent(plan, folder)  # refuses a checkpoint of another run
        if loaded is None:
            raise
        steps = plan.steps
        if folder.finished:
            done = folder.read_summary().get("real_steps")
            steps = min(plan.steps, done) if isinstance(done, int) and done < plan.steps else steps
        log.warning("warning: %s; rebuilt from %s", e, loaded[2])
        record = {**plan.record, "steps": steps}
        folder.write_record(record)  # the run's own record: what the checkpoint holds
        return record


def extends(plan: RunPlan, stored: dict[str, Any]) -> bool:
    """The finished run recorded in ``stored`` is this plan's run, asked for more real steps."""
    steps = stored.get("steps")
    return plan.same_run(stored) and isinstance(steps, int) and steps < plan.steps


def check_finished(plan: RunPlan, path: Path, stored: dict[str, Any]) -> None:
    if not plan.same_run(stored) or stored.get("steps") != plan.steps:
        raise ConfigError(
            f"{path} holds a finished run with other settings (steps "
            f"{stored.get('steps')} vs {plan.steps}, or its config.yaml differs"
            f"{differences_note(plan, stored)}); choose another --out or --label, or pass "
            "--resume with the same settings and more --steps to extend it (nothing was "
            "overwritten)"
        )


def differences(a: Any, b: Any, prefix: str = "") -> list[str]:
    """Dotted keys where two plain records differ, with both values (``a`` first)."""
    if isinstance(a, dict) and isinstance(b, dict):
        out = []
        for k in sorted(set(a) | set(b), key=str):
            out += differences(a.get(k), b.get(k), f"{prefix}{k}.")
        return out
    return [] if a == b else [f"{prefix.rstrip('.')}: {a!r} vs {b!r}"]


def differences_note(plan: RunPlan, stored: dict[str, Any]) -> str:
    """``: key: stored vs asked, ...`` for the first differing keys of a record (compared as
    resolved), or nothing."""
    mine = {k: v for k, v in stored.items() if k not in ("steps", "provenance", "label")}
    asked = {k: v for k, v in plan.record.items() if k != "label"}
    with contextlib.suppress(ConfigError, KeyError, TypeError):
        config = config_from_dict(plan.cls.config_cls, mine["config"])
        resolved = plan.cls.resolve_config(config, plan.task, plan.record["device"])
        mine["config"] = plain(dataclasses.asdict(resolved))
    diff = differences(mine, asked)
    return f": {'; '.join(diff[:4])}" if diff else ""


@dataclasses.dataclass
class RunLog:
    """What a run logs besides the agent's history, saved in its checkpoints so that a resumed
    run rebuilds its files whole: wall seconds after each iteration (evaluations excluded) and
    the periodic evaluations' rows."""

    wall_s: list[float] = dataclasses.field(default_factory=list)
    evaluations: list[dict[str, float]] = dataclasses.field(default_factory=list)

    def state(self) -> dict[str, Any]:
        return {"wall_s": list(self.wall_s), "evaluations": [dict(e) for e in self.evaluations]}


def open_run(
    plan: RunPlan, folder: RunFolder, resume: bool, stored: dict[str, Any] | None
) -> tuple[Algorithm, RunLog, Any]:
    """(agent, its :class:`RunLog` so far, provenance of the run's first part). A new run, or
    the one in ``folder`` (its record ``stored``) continued from its newest usable checkpoint
    (from iteration 0 when it was stopped before its first checkpoint: runs are
    deterministic)."""
    if not resume:
        if folder.started:
            raise ConfigError(
                f"{folder.path} holds an unfinished run; pass --resume to continue it "
                "or choose another --out (nothing was overwritten)"
            )
        return plan.new_agent(), RunLog(), None
    if stored is not None and not plan.same_run(stored):
        raise ConfigError(
            f"--resume: the resolved config differs from {folder.record_path}"
            f"{differences_note(plan, stored)}; resume with the same --algo/--task/--horizon/"
            "--profile/--seed/--set as the original (model.bf16 'auto' resolves per machine: "
            "--set model.bf16=true or false to match it)"
        )
    prov = (stored or {}).get("provenance")
    loaded = load_agent(plan, folder)
    if loaded is None:
        log.warning("warning: %s has no checkpoint; starting it from iteration 0", folder.path)
        return plan.new_agent(), RunLog(), prov
    agent, run_log, _ = loaded
    return agent, run_log, prov


def load_agent(plan: RunPlan, folder: RunFolder) -> tuple[Algorithm, RunLog, Path] | None:
    """The agent and run log of the folder's newest usable checkpoint (``latest.pt``, else
    ``previous.pt`` with a warning) and its path; None without checkpoint files. A checkpoint
    that cannot be read or does not hold a consistent agent is passed over; one of another
    run (its algorithm, task, horizon, seed or config) is refused: a :class:`ConfigError`."""

    def use(state: dict[str, Any], path: Path) -> tuple[Algorithm, RunLog]:
        check_own_checkpoint(plan, state, path)  # another run's: refused, not passed over
        try:
            agent = plan.cls.from_state(state, plan.record["device"], plan.task, str(path))
            return agent, run_log_of(state, agent, folder)
        except (CheckpointError, ConfigError, KeyError, TypeError, ValueError, IndexError) as e:
            raise CheckpointError(
                f"{path} does not hold a consistent run ({type(e).__name__}: {e})"
            ) from None

    found = folder.first_usable(use, "resuming from")
    if found is None:
        return None
    (agent, run_log), path = found
    return agent, run_log, path


def check_own_checkpoint(plan: RunPlan, state: dict[str, Any], path: Path) -> None:
    """:class:`ConfigError` unless the checkpoint at ``path`` is of this plan's run: the same
    algorithm, task, profile, horizon, seed and resolved config."""
    r = plan.record
    asked = {
        "algo": plan.cls.name,
        "task": r["task"],
        "profile": r["profile"],
        "horizon": r["horizon"],
        "seed": r["seed"],
        "config": r["config"],
    }
    try:
        config = config_from_dict(plan.cls.config_cls, state["config"])
        resolved = plan.cls.resolve_config(config, plan.task, r["device"])
        held = {
            "algo": state["algo"],
            "task": state["task"],
            "profile": state.get("task_profile", "default"),
            "horizon": int(state["horizon"]),
            "seed": int(state["seed"]),
            "config": plain(dataclasses.asdict(resolved)),
        }
    except (ConfigError, KeyError, TypeError, ValueError) as e:
        raise ConfigError(
            f"--resume: {path} is not a checkpoint of this run ({type(e).__name__}: {e}); "
            "refused (nothing was changed)"
        ) from None
    diff = differences(held, asked)
    if diff:
        raise ConfigError(
            f"--resume: {path} was made by another run ({'; '.join(diff[:4])}: the "
            "checkpoint's vs this folder's); refused (nothing was changed)"
        )


def run_log_of(state: dict[str, Any], agent: Algorithm, folder: RunFolder) -> RunLog:
    """The :class:`RunLog` a checkpoint saved, checked against the agent's history (a
    ValueError where their lengths disagree)."""
    run = state.get("run") or {}
    if len(agent.history) != agent.iteration:
        raise ValueError(f"{len(agent.history)} history rows for {agent.iteration} iterations")
    walls = run.get("wall_s") or logged_walls(folder, agent.history)
    if len(walls) != len(agent.history):
        raise ValueError(f"{len(walls)} wall times for {len(agent.history)} iterations")
    evaluations = [dict(e) for e in run.get("evaluations") or []]
    if any(not isinstance(e.get("real_steps"), int | float) for e in evaluations):
        raise ValueError("an evaluation row without real_steps")
    return RunLog([float(w) for w in walls], evaluations)


def rebuild_logs(plan: RunPlan, folder: RunFolder) -> None:
    """``progress.csv`` (and ``evaluations.csv``) of a finished run rebuilt from its last
    checkpoint where either is missing or does not hold one row per iteration."""
    loaded = load_agent(plan, folder)
    if loaded is None:
        return
    agent, run_log, _ = loaded
    if logged_rows(folder.progress_path) != len(agent.history):
        log.warning(
            "warning: %s is missing or torn; rebuilt from the checkpoint", folder.progress_path
        )
        rows = [{"wall_s": w, **h} for w, h in zip(run_log.wall_s, agent.history, strict=True)]
        CSVLogger(folder.progress_path, rows)
    if plan.eval_every and logged_rows(folder.evaluations_path) != len(run_log.evaluations):
        CSVLogger(folder.evaluations_path, run_log.evaluations)


def logged_rows(path: Path) -> int:
    """Complete rows of a CSV log (-1 when it is missing or cannot be read). A log ends each
    row with a newline: a last row without one was cut inside a field and is not complete."""
    try:
        with open(path, newline="") as f:
            text = f.read()
        header, *rows = csv.reader(text.splitlines(keepends=True))
    except (OSError, ValueError, csv.Error, UnicodeDecodeError):
        return -1
    if rows and not text.endswith("\n"):
        rows = rows[:-1]
    return sum(1 for row in rows if len(row) == len(header))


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

    def handler(signum: int, frame: Any) -> None:
        if stop:  # a second signal forces the quit: no checkpoint of the iteration in progress
            raise KeyboardInterrupt
        stop.append(signum)

    old = {sig: signal.signal(sig, handler) for sig in sigs}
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
    imagination = ImaginationWatch(agent.history)
    with stop_on_signals() as stop:

        def after_iteration(a: Algorithm, stats: dict[str, float]) -> bool:
            nonlocal eval_s
            imagination.write(stats)
            walls.append(wall0 + time.perf_counter() - t0 - eval_s)  # training time only
            for logger in loggers:
                logger.write({"wall_s": walls[-1], **stats})
            evaluated: dict[str, float] = {}
            if evals is not None and evaluation_due(a, plan, run_log):
                evaluated = periodic_evaluation(a, plan)
                run_log.evaluations.append(evaluated)
                evals.write(evaluated)
                eval_s += evaluated["time_eval_s"]
            if bar is not None:
                bar(a, stats)
            # and at each evaluation: a run stopped on its result (ASHA) resumes from there
            if stop or a.iteration % plan.checkpoint_every == 0 or evaluated:
                save_checkpoint(a, folder, run_log)
            if on_iteration is not None:  # with this iteration's evaluation, if one ran
                on_iteration({**stats, **evaluated})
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
        **imagination_summary(agent.history),
        "provenance": prov,
    }
    folder.write_summary(summary)
