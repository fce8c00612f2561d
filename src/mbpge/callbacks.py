"""What watches a training loop: a progress bar and the writers of ``progress.csv`` and
TensorBoard events (Stable-Baselines3's split of the loop from its loggers).

``Algorithm.learn(callback=...)`` calls ``callback(agent, stats)`` after every iteration; the
writers take the row a run logs (``stats`` plus the run's ``wall_s``) through ``write(row)``.
"""

from __future__ import annotations

import csv
import io
import math
import shutil
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from mbpge.checkpoint import write_text_atomic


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
