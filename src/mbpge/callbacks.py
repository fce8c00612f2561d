"""What watches a training loop: a progress bar and the writers of ``progress.csv`` and
TensorBoard events (Stable-Baselines3's split of the loop from its loggers).

``Algorithm.learn(callback=...)`` calls ``callback(agent, stats)`` after every iteration; the
writers take the row a run logs (``stats`` plus the run's ``wall_s``) through ``write(row)``.
"""

from __future__ import annotations

import csv
import io
import logging
import math
import shutil
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from mbpge.checkpoint import write_text_atomic

log = logging.getLogger("mbpge")


def to_float(v: Any) -> Any:
    return float(v) if isinstance(v, int | float) and not isinstance(v, bool) else v


class ProgressBar:
    """A tqdm bar over real steps, with the iteration's mean real return."""

    def __init__(self, total_steps: int, initial: int = 0) -> None:
        from tqdm.auto import tqdm

        self.total = total_steps
        self.bar = tqdm(total=total_steps, initial=min(initial, total_steps), unit="step")

    def __call__(self, agent: Any, stats: dict[str, float]) -> None:
        self.bar.update(min(int(stats["real_steps"]), self.total) - self.bar.n)
        self.bar.set_postfix(ret=f"{stats.get('return_real_mean', float('nan')):.1f}")

    def close(self) -> None:
        self.bar.close()


class CSVLogger:
    """``progress.csv``: one row per iteration, columns from the first row, each row flushed
    as it is written. It starts from ``rows`` (the history a resumed run rebuilds), written
    whole and atomically, so the file never keeps a torn row or a row the run will redo."""

    def __init__(self, path: str | Path, rows: Iterable[dict[str, Any]] = ()) -> None:
        self.path = Path(path)
        rows = list(rows)
        self.fields: list[str] | None = list(rows[0]) if rows else None
        buf = io.StringIO()
        if rows:
            w = self._writer(buf)
            w.writeheader()
            w.writerows({k: to_float(v) for k, v in r.items()} for r in rows)
        write_text_atomic(self.path, buf.getvalue())

    def _writer(self, f) -> csv.DictWriter:
        return csv.DictWriter(f, fieldnames=self.fields, extrasaction="ignore", restval="")

    def write(self, row: dict[str, Any]) -> None:
        new = self.fields is None
        if new:
            self.fields = list(row)
        with open(self.path, "a", newline="") as f:
            w = self._writer(f)
            if new:
                w.writeheader()
            w.writerow({k: to_float(v) for k, v in row.items()})


class TensorBoardLogger:
    """TensorBoard scalars of every finite numeric column, at ``global_step = real_steps``.
    It starts from ``rows`` in a fresh event file (older event files are removed), so a
    resumed run shows each iteration once."""

    def __init__(self, log_dir: str | Path, rows: Iterable[dict[str, Any]] = ()) -> None:
        from torch.utils.tensorboard import SummaryWriter

        log_dir = Path(log_dir)
        if log_dir.exists():
            shutil.rmtree(log_dir)  # derived from the checkpoint's history, rebuilt below
        self.writer = SummaryWriter(log_dir=str(log_dir))
        for row in rows:
            self.write(row)

    def write(self, row: dict[str, Any]) -> None:
        for k, v in row.items():
            if isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v):
                self.writer.add_scalar(k, v, global_step=int(row["real_steps"]))

    def close(self) -> None:
        self.writer.close()


NO_IMAGINATION_AFTER = 3
"""Iterations in a row without one usable imagined trajectory after which a run says so."""


class ImaginationWatch:
    """Watches ``n_fict_used`` of a model-based run: after :data:`NO_IMAGINATION_AFTER`
    iterations in a row in which no imagined trajectory was usable (all diverged), a one-line
    warning that the updates use real data alone, once per such streak. It starts from the
    ``history`` a resumed run carries."""

    def __init__(self, history: Iterable[dict[str, Any]] = ()) -> None:
        self.streak = self.longest = self.total = 0
        for stats in history:
            self.count(stats)

    def count(self, stats: dict[str, Any]) -> int:
        """Take one iteration's stats in; the current streak."""
        empty = "n_fict_used" in stats and stats["n_fict_used"] == 0
        self.streak = self.streak + 1 if empty else 0
        self.total += empty
        self.longest = max(self.longest, self.streak)
        return self.streak

    def write(self, stats: dict[str, Any]) -> None:
        if self.count(stats) == NO_IMAGINATION_AFTER:
            log.warning(
                "warning: iteration %d: no usable imagined trajectory for %d iterations in a "
                "row (%d diverged in the last): the updates use real data alone",
                stats["iteration"],
                self.streak,
                stats.get("n_fict_diverged", 0),
            )


def imagination_summary(history: list[dict[str, Any]]) -> dict[str, int]:
    """For ``summary.json`` of a model-based run (one that logs ``n_fict_used``): the
    iterations without one usable imagined trajectory, in all and in the longest streak."""
    if not any("n_fict_used" in h for h in history):
        return {}
    watch = ImaginationWatch(history)
    return {
        "iterations_without_imagined_data": watch.total,
        "longest_streak_without_imagined_data": watch.longest,
    }
