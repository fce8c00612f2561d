"""What a learning-curve figure shows, as numbers: per task, each method's mean curve (the one
``mbpge plot`` draws: the mean over seeds of the last-10-episode return, on a grid of real steps)
at every 50k mark, its range over a span, and the real steps where two methods' mean curves
cross. Prose about a curve's shape or a crossing cites this script's output, not a figure.

Run: python benchmarks/curve_facts.py RUNS [RUNS ...] [--from 100000] [--step 1000]
     [--pairs A:B ...] [--out FILE.md]
"""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

import numpy as np

from mbpge.reporting.loading import find_runs, group
from mbpge.reporting.statistics import on_grid
from mbpge.reporting.tables import markdown_table


def mean_curve(runs, grid: np.ndarray) -> np.ndarray:
    with warnings.catch_warnings():  # grid points a seed has not reached are NaN
        warnings.simplefilter("ignore", RuntimeWarning)
        return np.nanmean(np.stack([on_grid(r, grid) for r in runs]), axis=0)


def crossings(grid: np.ndarray, a: np.ndarray, b: np.ndarray) -> list[tuple[float, str]]:
    """Grid points where the sign of ``a - b`` changes, with who is ahead after."""
    d = a - b
    ok = np.isfinite(d)
    out, last = [], None
    for x, v in zip(grid[ok], d[ok], strict=True):
        s = np.sign(v)
        if s == 0:
            continue
        if last is not None and s != last:
            out.append((float(x), "first ahead" if s > 0 else "second ahead"))
        last = s
    return out


def facts(paths: list[str], start: float, step: float, pairs: list[str]) -> str:
    runs = find_runs(paths)
    groups = group(runs)
    lines = [f"# Curve facts: `python benchmarks/curve_facts.py {' '.join(sys.argv[1:])}`", ""]
    for task in sorted({t for t, _ in groups}):
        labels = sorted(a for t, a in groups if t == task)
        end = min(min(r.col("real_steps")[-1] for r in groups[(task, a)]) for a in labels)
        grid = np.arange(step, end + 1, step)
        curves = {a: mean_curve(groups[(task, a)], grid) for a in labels}
        marks = [m for m in range(50_000, int(end) + 1, 50_000)]
        idx = [int(np.argmin(np.abs(grid - m))) for m in marks]
        header = ["method", "seeds", *(f"@ {m // 1000}k" for m in marks)]
        header.append(f"range from {start / 1000:g}k (min / max, at)")
        rows = []
        span = grid >= start
        for a in labels:
            c = curves[a]
            lo, hi = (
                int(np.nanargmin(np.where(span, c, np.nan))),
                int(np.nanargmax(np.where(span, c, np.nan))),
            )
            rows.append(
                [a, str(len(groups[(task, a)])), *(f"{c[i]:.0f}" for i in idx)]
                + [f"{c[lo]:.0f} at {grid[lo] / 1000:g}k / {c[hi]:.0f} at {grid[hi] / 1000:g}k"]
            )
        lines += [f"## {task} (mean curves on a {step:g}-step grid to {end:,.0f})", ""]
        lines += [markdown_table(header, rows)]
        for pair in pairs:
            first, second = pair.split(":")
            if first not in curves or second not in curves:
                continue
            cx = crossings(grid, curves[first], curves[second])
            names = {"first ahead": first, "second ahead": second}
            shown = ", ".join(f"{x / 1000:g}k ({names[who]} ahead)" for x, who in cx) or "none"
            last = cx[-1] if cx else None
            end_note = (
                f"; from {last[0] / 1000:g}k to the end {names[last[1]]} stays ahead"
                if last
                else ""
            )
            lines.append(
                f"- {first} vs {second}: the mean curves cross {len(cx)} times: {shown}{end_note}"
            )
        lines.append("")
    return "\n".join(lines)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("runs", nargs="+")
    p.add_argument("--from", dest="start", type=float, default=100_000)
    p.add_argument("--step", type=float, default=1000)
    p.add_argument("--pairs", nargs="*", default=[], help="METHOD_A:METHOD_B to find crossings")
    p.add_argument("--out", help="also write the markdown here")
    a = p.parse_args()
    text = facts(a.runs, a.start, a.step, a.pairs)
    print(text)
    if a.out:
        Path(a.out).write_text(text + "\n")


if __name__ == "__main__":
    main()
