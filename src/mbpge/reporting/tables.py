"""Markdown tables of a set of runs (one writer, :func:`markdown_table`): returns at given real
steps, sample efficiency against PPO, upscale (Fig. 1e), the model-based logs, and rliable's
final-return statistics; :func:`report` puts them together."""

from __future__ import annotations

import re

import numpy as np

from mbpge.reporting.loading import Run, group
from mbpge.reporting.statistics import (
    MIN_SEEDS_FOR_CI,
    band_name,
    compare,
    efficiency_interval,
    efficiency_ratio,
    final_scores,
    final_upscale,
    iteration_seconds,
    on_grid,
    seed_band,
)
from mbpge.running import studies

_MARKUP = re.compile(r"[\\`*<>\[\]&~$:@]|(?<![0-9A-Za-z])_|_(?![0-9A-Za-z])")
"""What markdown (GitHub's) may read as markup in a name: backslash, code, emphasis, HTML,
links, entities, strike-through, math, emoji codes, mentions, and an underscore that starts
or ends a word (``mbpge_plus`` is plain text, ``_x_`` is emphasis)."""


def markdown_text(name: object) -> str:
    """``name`` (a run label, a task name: any text a user chose) as literal markdown: each
    character of :data:`_MARKUP` backslash-escaped (a ``|`` is :func:`markdown_table`'s)."""
    return _MARKUP.sub(lambda m: "\\" + m.group(0), str(name))


def in_thousands(steps: int) -> str:
    """A step count in thousands as a column title: ``25k``, ``12.5k``, ``1000000000k`` (``:g``
    wrote 1e12 steps as ``1e+09k``)."""
    return f"{int(steps) // 1000}k" if steps % 1000 == 0 else f"{steps / 1000}k"


def markdown_table(header: list[str], rows: list[list[str]]) -> str:
    """A markdown table: the header, its separator, one line per row; a ``|`` inside a cell (a
    run label may hold one) is escaped, so that every value stays in its column. Cells are
    markdown: a name a user chose goes in through :func:`markdown_text`."""

    def line(cells: list[str]) -> str:
        return "| " + " | ".join(str(c).replace("|", "\\|") for c in cells) + " |"

    return "\n".join([line(header), "|" + "---|" * len(header), *map(line, rows)]) + "\n"


def summary_table(
    runs: list[Run], at: tuple[int, ...] = (25_000, 50_000, 100_000), window: int = 10
) -> str:
    """Markdown: return at given real steps (mean over seeds and the interval the last column
    names), upscale, s per 10k real steps, the median seconds per iteration up to the last of
    ``at``, and the commits that made the runs."""
    header = ["task", "algo", "seeds", *(f"return @ {in_thousands(a)}" for a in at)]
    header += ["upscale total/real", "s per 10k real steps", "s per iteration (median)", "commits"]
    header.append("interval")
    rows = []
    for (task, algo), rs in group(runs).items():
        grid = np.array(at, dtype=float)
        vals = np.stack([on_grid(r, grid, window) for r in rs])
        bands = [seed_band(vals[:, j]) for j in range(len(at))]
        cells = [b.cell() + (f" ({b.statistic})" if 0 < b.n < len(rs) else "") for b in bands]
        ups = [final_upscale(r) for r in rs if "total_steps" in r.columns]  # none: a peer's
        up = f"{np.mean(ups):.2f}" if ups else "n/a"
        wall = [r.col("wall_s")[-1] / r.col("real_steps")[-1] * 1e4 for r in rs]
        per_it = np.median(np.concatenate([iteration_seconds(r, max(at)) for r in rs]))
        commits = ", ".join(sorted({r.commit for r in rs}))
        rows.append(
            [
                markdown_text(task),
                markdown_text(algo),
                str(len(rs)),
                *cells,
                up,
                f"{np.mean(wall):.1f}",
            ]
            + [f"{per_it:.2f}", commits, band_name(len(rs))]
        )
    return markdown_table(header, rows)


def rliable_table(runs: list[Run], baseline: str = "ppo", window: int = 10) -> str:
    """Final return per task and algorithm at the real step :func:`final_scores` scores it
    at: the mean and the IQM (rliable) with the interval the last column names, and against
    ``baseline`` scored at the same step the probability of improvement (rliable, its CI from
    5 seeds each) and the exact permutation p over seeds."""
    scores = final_scores(runs, window)
    tasks = sorted({t for t, _ in scores})
    algos = sorted({a for _, a in scores})
    header = ["task", "algo", "seeds", "at real step", "mean final return", "IQM [interval]"]
    name = markdown_text(baseline)
    header += [f"P(algo > {name})", f"permutation p vs {name}", "interval"]
    rows = []
    for task in tasks:
        for algo in algos:
            if (task, algo) not in scores:
                continue
            at, s = scores[(task, algo)]
            iqm = seed_band(s, "IQM")
            p_imp, p_val = "n/a", "n/a"
            if algo != baseline and (task, baseline) in scores:
                base_at, base = scores[(task, baseline)]
                if at == base_at:  # compared only at one real step
                    c = compare(s, base)
                    p_imp, p_val = c.improve_cell(), c.p_cell()
                else:
                    p_imp = p_val = f"n/a (scored at another step than {baseline})"
            step, mean = f"{at:.0f}", f"{s.mean():.1f}"
            rows.append(
                [
                    markdown_text(task),
                    markdown_text(algo),
                    str(len(s)),
                    step,
                    mean,
                    iqm.cell(".1f"),
                    p_imp,
                    p_val,
                    iqm.statistic,
                ]
            )
    return markdown_table(header, rows)


PAPER_UPSCALE: dict[str, float] = studies.load("paper")["upscale"]
"""MBPGE's total / real samples at 4e5 real steps, as the paper prints them (``studies/``)."""


def sample_efficiency_table(
    runs: list[Run],
    at: float = 100_000,
    baseline: str = "ppo",
    window: int = 10,
    n_boot: int = 2000,
    seed: int = 0,
) -> str:
    """Markdown: per task and method, the real steps ``baseline`` needs to reach its own return
    at ``at`` divided by the real steps the method needs to reach it, with a 95% percentile
    bootstrap interval (seeds of both methods resampled; a resample where the method never
    reaches the target counts as ratio 0, and the share of resamples that reach it is given).
    Each cell resamples with its own generator of ``seed``, so its interval does not depend on
    which other runs the table holds."""
    groups = group(runs)
    grid = np.linspace(0.0, at, 401)
    name = markdown_text(baseline)
    header = ["task", "algo", f"seeds (algo/{name})", f"{name} return @ {in_thousands(at)}"]
    header += [f"{name} steps to it", "algo steps to it", "ratio [95% bootstrap CI]"]
    header.append("resamples reaching it")
    rows = []
    for (task, algo), rs in groups.items():
        base = groups.get((task, baseline))
        if algo == baseline or not base or min(r.col("real_steps")[-1] for r in base) < at:
            continue  # no baseline, or it has not reached ``at``: no target
        b = np.stack([on_grid(r, grid, window) for r in base])
        o = np.stack([on_grid(r, grid, window) for r in rs])
        target, n_base, n_other, ratio = efficiency_ratio(grid, b, o)
        if not np.isfinite(target):  # the baseline has no point by ``at``: no target either
            continue
        other = f"{n_other:,.0f}" if np.isfinite(n_other) else f"not reached by {at:,.0f}"
        point = f"{ratio:.2f}" if np.isfinite(n_other) else f"< {n_base / at:.2f}"
        interval = efficiency_interval(grid, b, o, n_boot, seed)
        if interval is None:
            cells = [f"{point} (no CI below {MIN_SEEDS_FOR_CI} seeds)", "-"]
        else:
            cells = [f"{point} [{interval[0]:.2f}, {interval[1]:.2f}]", f"{interval[2]:.0%}"]
        rows.append(
            [
                markdown_text(task),
                markdown_text(algo),
                f"{len(rs)}/{len(base)}",
                f"{target:.0f}",
                f"{n_base:,.0f}",
                other,
            ]
            + cells
        )
    return markdown_table(header, rows)


def upscale_table(runs: list[Run], at: float = 100_000) -> str:
    """Markdown: total (real + fictitious) / real samples of the MBPGE variants at ``at`` real
    steps (the mean over seeds and the interval the last column names) next to the paper's
    Fig. 1e factor at 4e5."""
    header = ["task", "algo", "seeds", f"upscale @ {in_thousands(at)}", "paper @ 400k (Fig. 1e)"]
    header.append("interval")
    rows = []
    for (task, algo), rs in group(runs).items():
        if not algo.startswith("mbpge"):
            continue
        ups = [  # only runs with points on both sides of ``at``: never extrapolated
            np.interp(at, r.col("real_steps"), r.col("total_steps")) / at
            for r in rs
            if r.col("real_steps")[0] <= at <= r.col("real_steps")[-1]
        ]
        if not ups:
            continue
        band = seed_band(ups)
        paper = f"{PAPER_UPSCALE[task]:.2f}" if task in PAPER_UPSCALE else "n/a"
        rows.append(
            [
                markdown_text(task),
                markdown_text(algo),
                str(len(ups)),
                band.cell(".2f"),
                paper,
                band.statistic,
            ]
        )
    return markdown_table(header, rows)


def diagnostics_table(runs: list[Run]) -> str:
    """Markdown: what the logs of the model-based enrichment say, per task and method, over the
    first and the last quarter of each run's iterations (median over iterations and seeds):
    the eq. 16 return ratio, the fictitious trajectories per real one, and the model's held-out
    normalised RMSE and 1/2-sigma coverage (nominal 0.68 / 0.95)."""
    cols = {
        "return ratio (eq. 16)": "return_ratio",
        "n_fict / n_real": None,
        "model RMSE (normalised)": "model_rmse_normalized",
        "coverage 1 sigma": "model_coverage_1sigma",
        "coverage 2 sigma": "model_coverage_2sigma",
    }
    header = ["task", "algo", "seeds", *(f"{c} first / last quarter" for c in cols)]
    rows = []
    for (task, algo), rs in group(runs).items():
        if not all("return_ratio" in r.columns for r in rs):
            continue
        cells = []
        for name in cols.values():
            parts = []
            for quarter in (0, 3):
                vals = []
                for r in rs:
                    v = (
                        r.col("n_fict_k") / r.col("n_real_k").clip(min=1)
                        if name is None
                        else r.col(name)
                    )
                    q = np.array_split(v, 4)[quarter]
                    vals.extend(q[np.isfinite(q)])
                parts.append(f"{np.median(vals):.2f}" if vals else "n/a")
            cells.append(" / ".join(parts))
        rows.append([markdown_text(task), markdown_text(algo), str(len(rs)), *cells])
    return markdown_table(header, rows)


def report(
    runs: list[Run], at: tuple[int, ...] = (25_000, 50_000, 100_000), window: int = 10
) -> str:
    """Every table of a set of runs, in one markdown text: returns, sample efficiency against
    PPO and upscale at the last of ``at``, and rliable's final-return statistics."""
    last = max(at)
    return "\n".join(
        [
            "## Return, upscale and cost\n",
            summary_table(runs, at, window),
            f"## Sample efficiency against PPO (at {in_thousands(last)} real steps)\n",
            sample_efficiency_table(runs, last, window=window),
            f"## Upscale (Fig. 1e) at {in_thousands(last)} real steps\n",
            upscale_table(runs, last),
            "## The model-based runs' logs: eq. 16 ratio, enrichment, model calibration\n",
            diagnostics_table(runs),
            "## Final return (rliable)\n",
            rliable_table(runs, window=window),
        ]
    )
