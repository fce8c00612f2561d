"""The members screen read by its rule (README.md): per task, the return at the 100k mark (as
``../imagined_batch/dose.py`` reads it) of ``s64000-members`` and of the committed ``s64000``
runs on the same seeds, and the last quarter's relative optimism gap of ``mbpge diagnose
--logs``; writes ``read.md`` beside this file:

    python results/beyond/members/read.py
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mbpge.reporting.diagnostics import _optimism_stats
from mbpge.reporting.evaluations import by_label, load_eval_curves, on_marks
from mbpge.reporting.loading import find_runs
from mbpge.reporting.tables import markdown_table

HERE = Path(__file__).resolve().parent
SCREEN = HERE.parent / "imagined_batch" / "runs"
ARMS = {"s64000": SCREEN, "s64000-members": HERE / "runs"}
SEEDS = {"HalfCheetah": (10, 11), "Hopper": (10,), "Walker2d": (10,)}


def main() -> None:
    rows = []
    for task, seeds in SEEDS.items():
        for arm, root in ARMS.items():
            curves = [c for c in by_label(load_eval_curves([root / task]), task).get(arm, [])
                      if c.seed in seeds]  # fmt: skip
            at = np.array([on_marks(c, np.array([100_000.0]))[0] for c in curves])
            runs = [r for r in find_runs([root / task / arm]) if r.seed in seeds]
            gap = np.mean([_optimism_stats(r)[3][1] for r in runs]) if runs else np.nan
            per_seed = ", ".join(f"{v:.0f}" for v in at)
            mean = f"{at.mean():.0f}" if at.size else "n/a"
            rows.append([task, arm, str(len(curves)), mean, per_seed, f"{gap:+.1%}"])
    head = ["task", "arm", "seeds", "return at 100k (mean)", "per seed", "relative gap, Q4"]
    text = "\n".join(["# The members screen, read by its rule (`read.py`)", "",
                      markdown_table(head, rows), ""])  # fmt: skip
    (HERE / "read.md").write_text(text)
    print(text)


if __name__ == "__main__":
    main()
