"""Resuming a run: its record, its newest usable checkpoint (refusing another run's), the logs
a checkpoint rebuilds, and the checks that a finished run is the one asked for."""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import logging
import math
from pathlib import Path
from typing import Any

from mbpge.algorithms.base import Algorithm
from mbpge.callbacks import (
    CSVLogger,
)
from mbpge.checkpoint import CheckpointError
from mbpge.config import ConfigError, config_from_dict
from mbpge.running.run_folder import RunFolder
from mbpge.running.spec import ResolvedRun, plain

log = logging.getLogger("mbpge")


def read_record(resolved: ResolvedRun, folder: RunFolder, resume: bool) -> dict[str, Any] | None:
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
        loaded = load_agent(resolved, folder)  # refuses a checkpoint of another run
        if loaded is None:
            raise
        steps = resolved.steps
        if folder.finished:
            done = folder.read_summary().get("real_steps")
            steps = (
                min(resolved.steps, done)
                if isinstance(done, int) and done < resolved.steps
                else steps
            )
        log.warning("warning: %s; rebuilt from %s", e, loaded[2])
        record = {**resolved.record, "steps": steps}
        folder.write_record(record)  # the run's own record: what the checkpoint holds
        return record


def extends(resolved: ResolvedRun, stored: dict[str, Any]) -> bool:
    """The finished run recorded in ``stored`` is this resolved run, asked for more real steps."""
    steps = stored.get("steps")
    return resolved.same_run(stored) and isinstance(steps, int) and steps < resolved.steps


def check_finished(resolved: ResolvedRun, path: Path, stored: dict[str, Any]) -> None:
    if not resolved.same_run(stored) or stored.get("steps") != resolved.steps:
        raise ConfigError(
            f"{path} holds a finished run with other settings (steps "
            f"{stored.get('steps')} vs {resolved.steps}, or its config.yaml differs"
            f"{differences_note(resolved, stored)}); choose another --out or --label, or pass "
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


def differences_note(resolved: ResolvedRun, stored: dict[str, Any]) -> str:
    """``: key: stored vs asked, ...`` for the first differing keys of a record (compared as
    resolved), or nothing."""
    mine = {k: v for k, v in stored.items() if k not in ("steps", "provenance", "label")}
    asked = {k: v for k, v in resolved.record.items() if k != "label"}
    with contextlib.suppress(ConfigError, KeyError, TypeError):
        config = config_from_dict(resolved.cls.config_cls, mine["config"])
        resolved = resolved.cls.resolve_config(config, resolved.task, resolved.record["device"])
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
    resolved: ResolvedRun, folder: RunFolder, resume: bool, stored: dict[str, Any] | None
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
        return resolved.new_agent(), RunLog(), None
    if stored is not None and not resolved.same_run(stored):
        raise ConfigError(
            f"--resume: the resolved config differs from {folder.record_path}"
            f"{differences_note(resolved, stored)}; resume with the same --algo/--task/--horizon/"
            "--profile/--seed/--set as the original (model.bf16 'auto' resolves per machine: "
            "--set model.bf16=true or false to match it)"
        )
    prov = (stored or {}).get("provenance")
    loaded = load_agent(resolved, folder)
    if loaded is None:
        log.warning("warning: %s has no checkpoint; starting it from iteration 0", folder.path)
        return resolved.new_agent(), RunLog(), prov
    agent, run_log, _ = loaded
    return agent, run_log, prov


def load_agent(resolved: ResolvedRun, folder: RunFolder) -> tuple[Algorithm, RunLog, Path] | None:
    """The agent and run log of the folder's newest usable checkpoint (``latest.pt``, else
    ``previous.pt`` with a warning) and its path; None without checkpoint files. A checkpoint
    that cannot be read or does not hold a consistent agent is passed over; one of another
    run (its algorithm, task, horizon, seed or config) is refused: a :class:`ConfigError`."""

    def use(state: dict[str, Any], path: Path) -> tuple[Algorithm, RunLog]:
        check_own_checkpoint(resolved, state, path)  # another run's: refused, not passed over
        try:
            agent = resolved.cls.from_state(
                state, resolved.record["device"], resolved.task, str(path)
            )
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


def check_own_checkpoint(resolved: ResolvedRun, state: dict[str, Any], path: Path) -> None:
    """:class:`ConfigError` unless the checkpoint at ``path`` is of this resolved run: the same
    algorithm, task, profile, horizon, seed and resolved config."""
    r = resolved.record
    asked = {
        "algo": resolved.cls.name,
        "task": r["task"],
        "profile": r["profile"],
        "horizon": r["horizon"],
        "seed": r["seed"],
        "config": r["config"],
    }
    try:
        config = config_from_dict(resolved.cls.config_cls, state["config"])
        resolved = resolved.cls.resolve_config(config, resolved.task, r["device"])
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


def rebuild_logs(resolved: ResolvedRun, folder: RunFolder) -> None:
    """``progress.csv`` (and ``evaluations.csv``) of a finished run rebuilt from its last
    checkpoint where either is missing or does not hold one row per iteration."""
    loaded = load_agent(resolved, folder)
    if loaded is None:
        return
    agent, run_log, _ = loaded
    if logged_rows(folder.progress_path) != len(agent.history):
        log.warning(
            "warning: %s is missing or torn; rebuilt from the checkpoint", folder.progress_path
        )
        rows = [{"wall_s": w, **h} for w, h in zip(run_log.wall_s, agent.history, strict=True)]
        CSVLogger(folder.progress_path, rows)
    if resolved.eval_every and logged_rows(folder.evaluations_path) != len(run_log.evaluations):
        log.warning(
            "warning: %s is missing or torn; rebuilt from the checkpoint", folder.evaluations_path
        )
        CSVLogger(folder.evaluations_path, run_log.evaluations)


def logged_rows(path: Path) -> int:
    """The rows of a CSV log; -1 where it is missing, cannot be read, or holds a row the
    reports would skip the run for: one of another length than the header, one with text where
    the logs write numbers, or a last row without its newline (cut inside a field)."""
    try:
        with open(path, newline="") as f:
            text = f.read()
        header, *rows = csv.reader(text.splitlines(keepends=True))
    except (OSError, ValueError, csv.Error, UnicodeDecodeError):
        return -1
    if rows and not text.endswith("\n"):
        return -1  # a last row cut inside a field: the reports would read it as junk
    whole = all(len(row) == len(header) and all(map(numeric, row)) for row in rows)
    return len(rows) if whole else -1


def numeric(field: str) -> bool:
    """A CSV log's field as the logs write them: a number (NaN and inf included) or empty."""
    try:
        float(field or "nan")
    except ValueError:
        return False
    return True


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
