"""Run folders as evaluation curves (``evaluations.csv``: the mean action's return every so
many real steps), ours and the peers' alike, pooled only where their settings agree."""

from __future__ import annotations

import csv
import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mbpge.reporting.loading import load_folders, read_folder, settings_json
from mbpge.running.run_folder import RunFolder

log = logging.getLogger("mbpge")


@dataclass
class EvalCurve:
    """One run's periodic evaluations: real steps and the mean evaluation return there."""

    folder: Path
    task: str
    label: str
    seed: int
    steps: np.ndarray
    returns: np.ndarray
    s_per_10k: float
    """Training wall-clock seconds per 10k real steps (evaluations excluded); NaN if unknown."""
    horizon: int | None = None
    eval_episodes: int | None = None
    settings: str = ""
    """The run's config (ours) or hyperparameters (the peers') as canonical JSON: runs pool
    only where it, the horizon and the evaluation episodes agree."""

    @property
    def pool_key(self) -> tuple:
        return (self.horizon, self.eval_episodes, self.settings)


def load_eval_curves(paths: list[str | Path]) -> list[EvalCurve]:
    """Every run folder with an ``evaluations.csv`` under ``paths`` (ours and the peers'); a
    folder that cannot be read (a damaged ``config.yaml``, a torn or non-numeric
    ``evaluations.csv``, a missing column) is skipped with a one-line warning naming it."""
    return load_folders(paths, RunFolder.EVALUATIONS, load_eval_curve)


def load_eval_curve(f: Path) -> EvalCurve | None:
    """The :class:`EvalCurve` of run folder ``f`` (None before its first evaluation); raises on
    a damaged file."""
    meta, rows = read_folder(f, RunFolder.EVALUATIONS)
    if not rows:
        return None
    steps = np.array([float(r["real_steps"]) for r in rows])
    rets = np.array([float(r["eval_return_mean"]) for r in rows])
    if not (np.isfinite(steps).all() and np.isfinite(rets).all()):
        raise ValueError("evaluations.csv holds a value that is not a finite number")
    if (np.diff(steps) <= 0).any():
        raise ValueError("evaluations.csv's real_steps do not increase row by row (out of order?)")
    return EvalCurve(
        f,
        str(meta["task"]),
        str(meta.get("label", meta["algo"])),
        int(meta["seed"]),
        steps,
        rets,
        _seconds_per_10k(f),
        horizon=meta.get("horizon"),
        eval_episodes=meta.get("eval_episodes"),
        settings=settings_json(meta),
    )


def _seconds_per_10k(folder: Path) -> float:
    """From the last row of ``progress.csv``; NaN where it is missing or unreadable."""
    try:
        with open(RunFolder(folder).progress_path, newline="") as fh:
            rows = list(csv.DictReader(fh))
        return float(rows[-1]["wall_s"]) / float(rows[-1]["real_steps"]) * 1e4
    except (OSError, IndexError, KeyError, TypeError, ValueError, ZeroDivisionError, csv.Error):
        return float("nan")


def on_marks(curve: EvalCurve, marks: np.ndarray) -> np.ndarray:
    """The evaluation return at each mark, interpolated between the evaluations around it
    (ours evaluate at the first iteration's end past a multiple of 5k, the peers at it); NaN
    past the run's last evaluation."""
    x = np.concatenate([[0.0], curve.steps]) if curve.steps[0] > 0 else curve.steps
    y = np.concatenate([[curve.returns[0]], curve.returns]) if curve.steps[0] > 0 else curve.returns
    v = np.interp(marks, x, y)
    v[marks > curve.steps[-1]] = np.nan
    return v


def by_label(curves: list[EvalCurve], task: str) -> dict[str, list[EvalCurve]]:
    out: dict[str, list[EvalCurve]] = {}
    for c in curves:
        if c.task == task:
            out.setdefault(c.label, []).append(c)
    return dict(sorted(out.items()))
