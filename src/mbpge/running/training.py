"""Training one run into its folder (``OUT/<task>/<label>/seed<seed>``, :class:`RunFolder`).

:func:`train_run` reads top to bottom: check every input (nothing written yet), take the
folder's lock, start or resume the agent, record what runs, train with the loggers watching,
summarise. Every launcher (CLI, local pool, Ray, ``mbpge tune``) calls it, so all write the
same files.
"""

from __future__ import annotations

import contextlib
import logging
import math
import signal
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from mbpge.algorithms.base import Algorithm
from mbpge.callbacks import (
    CSVLogger,
    ImaginationWatch,
    ProgressBar,
    TensorBoardLogger,
    imagination_summary,
)
from mbpge.config import ConfigError
from mbpge.running.provenance import provenance
from mbpge.running.recovery import (
    RunLog,
    check_finished,
    extends,
    open_run,
    read_record,
    rebuild_logs,
)
from mbpge.running.run_folder import RunFolder, check_writable
from mbpge.running.spec import (
    ResolvedRun,
    RunSpec,
    resolve_run,
    run_dir,
)

log = logging.getLogger("mbpge")


STOP_GRACE_S = 20.0
"""Seconds a SIGTERM/SIGINT leaves the iteration in progress to end (and be checkpointed):
past them it is dropped and the run exits at once, to resume from its last checkpoint, within
the grace a scheduler gives (often 30 s) however long an iteration takes."""


class RunInterrupted(Exception):
    """Training stopped by SIGTERM/SIGINT: after a checkpoint of the iteration in progress, or,
    where that iteration did not end within :data:`STOP_GRACE_S`, with it dropped (the last
    checkpoint stands); resume with --resume."""

    def __init__(self, folder: Path, signum: int, dropped: str | None = None) -> None:
        how = (
            "checkpoint saved"
            if dropped is None
            else f"the iteration in progress did not end within {STOP_GRACE_S:g} s and was "
            f"dropped; the last checkpoint ({dropped}) stands"
        )
        super().__init__(f"run {folder} interrupted by signal {signum}; {how}, continue with "
                         "--resume")  # fmt: skip
        self.folder, self.signum = folder, signum


class IterationDropped(BaseException):
    """Raised in the main thread once :data:`STOP_GRACE_S` has passed since a stop signal (a
    BaseException, as KeyboardInterrupt: no `except Exception` on the way may swallow it)."""


def train_run(
    spec: RunSpec,
    *,
    resume: bool = False,
    progress: bool = True,
    tensorboard: bool = True,
    on_iteration: Callable[[dict[str, float]], None] | None = None,
) -> Path:
    """Train the run ``spec`` into its folder and return the folder. Everything is checked
    before anything is written; one process at a time writes a folder; a finished run (its
    ``summary.json`` present) that is the run asked for is skipped. ``on_iteration(stats)`` is
    called after every iteration, with the iteration's evaluation where one ran (the Ray
    launchers report from it)."""
    if not isinstance(spec, RunSpec):
        raise TypeError(f"train_run takes a RunSpec, got {type(spec).__name__}")
    return train_resolved(resolve_run(spec), spec.out, progress, resume, tensorboard, on_iteration)


def train_resolved(
    resolved: ResolvedRun,
    out: str | Path,
    progress: bool = True,
    resume: bool = False,
    tensorboard: bool = True,
    on_iteration: Callable[[dict[str, float]], None] | None = None,
) -> Path:
    """:func:`train_run` of a checked :class:`ResolvedRun`, into ``OUT/<task>/<label>/seed<S>``."""
    steps, device = resolved.steps, resolved.record["device"]
    folder = RunFolder(
        run_dir(out, resolved.record["task"], resolved.record["label"], resolved.seed)
    )
    check_writable(folder.path)
    if resume and not folder.started:
        raise ConfigError(
            f"--resume: {folder.path} holds no run (no config.yaml, progress.csv or checkpoint); "
            "start it without --resume"
        )
    with folder.lock():
        # every read and check comes first: a refusal leaves the folder as it was
        stored = read_record(resolved, folder, resume) if folder.started else None
        extending = None
        if folder.finished:
            if not (resume and extends(resolved, stored)):
                check_finished(resolved, folder.path, stored)
                if resume:
                    rebuild_logs(resolved, folder)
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
        agent, run_log, resumed_from = open_run(resolved, folder, resume, stored)
        if extending is not None:
            folder.set_summary_aside(extending)  # the first write
        prov = provenance(device)
        if resumed_from is not None:
            prov["resumed_from"] = resumed_from  # the code that made the first part of the run
        folder.write_record({**resolved.record, "steps": steps, "provenance": prov})
        folder.remove_stale_temps()
        try:
            stopped = train(agent, resolved, folder, run_log, progress, tensorboard, on_iteration)
        except IterationDropped as e:
            raise RunInterrupted(folder.path, e.args[0], last_checkpoint(folder)) from None
        if stopped is not None:
            raise RunInterrupted(folder.path, stopped)
        finish(agent, resolved, folder, run_log, prov)
    return folder.path


def last_checkpoint(folder: RunFolder) -> str:
    """Where the run's last checkpoint stands, in words (for the message of a dropped
    iteration)."""
    state = folder.load_checkpoint()
    if state is None:
        return "none: the run starts again from iteration 0"
    return f"iteration {state.get('iteration')}, {state.get('real_steps', 0):,} real steps"


@contextlib.contextmanager
def stop_on_signals() -> Iterator[list[int]]:
    """Collects SIGTERM/SIGINT instead of dying on them, so that the iteration in progress
    ends and is checkpointed; where it has not ended :data:`STOP_GRACE_S` later, an alarm
    raises :class:`IterationDropped` wherever the main thread is (the folder then holds what a
    SIGKILL would leave, from which ``--resume`` is exact). A second signal quits at once.
    Handlers can only be set from the main thread (Ray runs function trainables in a thread;
    there Ray's own stop mechanism applies and checkpoints stay periodic)."""
    stop: list[int] = []
    in_main = threading.current_thread() is threading.main_thread()
    sigs = (signal.SIGTERM, signal.SIGINT) if in_main else ()
    alarm = in_main and hasattr(signal, "setitimer")

    def handler(signum: int, frame: Any) -> None:
        if stop:  # a second signal forces the quit: no checkpoint of the iteration in progress
            raise KeyboardInterrupt
        stop.append(signum)
        if alarm:
            signal.setitimer(signal.ITIMER_REAL, STOP_GRACE_S)

    def overdue(signum: int, frame: Any) -> None:
        raise IterationDropped(stop[0])

    old = {sig: signal.signal(sig, handler) for sig in sigs}
    if alarm:
        old[signal.SIGALRM] = signal.signal(signal.SIGALRM, overdue)
    try:
        yield stop
    finally:
        if alarm:
            signal.setitimer(signal.ITIMER_REAL, 0)
        for sig, handler in old.items():
            signal.signal(sig, handler)


def save_checkpoint(agent: Algorithm, folder: RunFolder, run_log: RunLog) -> Path:
    """The agent's state with the run's :class:`RunLog` (so ``progress.csv`` and
    ``evaluations.csv`` can be rebuilt whole from it)."""
    return folder.save_checkpoint({**agent.state_dict(), "run": run_log.state()})


def evaluation_due(agent: Algorithm, resolved: ResolvedRun, run_log: RunLog) -> bool:
    """A periodic evaluation is due once the real steps pass the next multiple of
    ``eval_every`` (one evaluation where an iteration passes several)."""
    if resolved.eval_every is None:
        return False
    last = run_log.evaluations[-1]["real_steps"] if run_log.evaluations else 0
    return agent.real_steps // resolved.eval_every > int(last) // resolved.eval_every


def periodic_evaluation(agent: Algorithm, resolved: ResolvedRun) -> dict[str, float]:
    """One row of ``evaluations.csv``: ``eval_episodes`` episodes of the mean action on a
    separate env (:meth:`Algorithm.evaluate`; training randomness untouched)."""
    t0 = time.perf_counter()
    ev = agent.evaluate(resolved.eval_episodes)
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
    resolved: ResolvedRun,
    folder: RunFolder,
    run_log: RunLog,
    progress: bool,
    tensorboard: bool,
    on_iteration: Callable[[dict[str, float]], None] | None,
) -> int | None:
    """``agent.learn`` to ``resolved.steps`` with the run's loggers, which start from the history
    the agent carries; returns the signal that stopped it, if one did."""
    walls = run_log.wall_s
    rows = [{"wall_s": w, **h} for w, h in zip(walls, agent.history, strict=True)]
    loggers: list[Any] = [CSVLogger(folder.progress_path, rows)]
    if tensorboard:
        loggers.append(TensorBoardLogger(folder.tensorboard_path, rows))
    evals = CSVLogger(folder.evaluations_path, run_log.evaluations) if resolved.eval_every else None
    bar = ProgressBar(resolved.steps, agent.real_steps) if progress else None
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
            if evals is not None and evaluation_due(a, resolved, run_log):
                evaluated = periodic_evaluation(a, resolved)
                run_log.evaluations.append(evaluated)
                evals.write(evaluated)
                eval_s += evaluated["time_eval_s"]
            if bar is not None:
                bar(a, stats)
            # and at each evaluation: a run stopped on its result (ASHA) resumes from there
            if stop or a.iteration % resolved.checkpoint_every == 0 or evaluated:
                save_checkpoint(a, folder, run_log)
            if on_iteration is not None:  # with this iteration's evaluation, if one ran
                on_iteration({**stats, **evaluated})
            return not stop

        try:
            agent.learn(resolved.steps, callback=after_iteration)
        finally:
            for closer in (*loggers, bar):
                if hasattr(closer, "close"):
                    closer.close()
    return stop[0] if stop else None


def finish(
    agent: Algorithm, resolved: ResolvedRun, folder: RunFolder, run_log: RunLog, prov: dict
) -> None:
    """The last checkpoint, an evaluation, and ``summary.json`` (which marks the run done)."""
    walls = run_log.wall_s
    save_checkpoint(agent, folder, run_log)
    ev = agent.evaluate(resolved.eval_episodes)
    last = agent.history[-1] if agent.history else {}
    wall = walls[-1] if walls else 0.0
    r = resolved.record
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
