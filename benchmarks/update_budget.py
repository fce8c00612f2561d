"""How many policy updates a run's real steps buy: per run, the iterations (one PPO update each)
by a given real-step count, the real steps per iteration, MBPGE's n_k and ñ_k, and the imagined
steps per real step. At 1000-step episodes Algorithm 2 collects n_k whole episodes per iteration
(15 in the first), so the same real budget buys far fewer updates than at 200 steps.

Run: python benchmarks/update_budget.py RUNS [RUNS ...] [--by 50000] [--out FILE.md]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from mbpge.reporting.loading import find_runs
from mbpge.reporting.tables import markdown_table


def budget_table(paths: list[str], by: float) -> str:
    header = ["task", "run", "seed", f"iterations by {by / 1000:g}k", "real steps / iteration"]
    header += ["n_k (median, first)", "ñ_k (median)", "imagined / real steps"]
    rows = []
    for r in find_runs(paths):
        steps = r.col("real_steps")
        upto = steps <= by
        per_iter = np.diff(steps, prepend=0.0)[upto]
        n_real, n_fict = r.col("n_real_k")[upto], r.col("n_fict_k")[upto]
        fict = r.col("fict_steps_iter")[upto]
        nk = f"{np.median(n_real):.0f} ({n_real[0]:.0f})" if np.isfinite(n_real).any() else "-"
        nf = f"{np.median(n_fict):.0f}" if np.isfinite(n_fict).any() else "-"
        imagined = np.nansum(fict) if np.isfinite(fict).any() else 0.0
        ratio = f"{imagined / max(per_iter.sum(), 1):.1f}"
        rows.append(
            [r.task, r.algo, str(r.seed), str(int(upto.sum())), f"{np.median(per_iter):.0f}"]
            + [nk, nf, ratio]
        )
    return markdown_table(header, rows)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("runs", nargs="+")
    p.add_argument("--by", type=float, default=50_000)
    p.add_argument("--out")
    a = p.parse_args()
    text = f"# Update budget: `python benchmarks/update_budget.py {' '.join(sys.argv[1:])}`\n\n"
    text += budget_table(a.runs, a.by)
    print(text)
    if a.out:
        Path(a.out).write_text(text)


if __name__ == "__main__":
    main()
