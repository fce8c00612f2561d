"""The learning-curve figure: return vs real steps per task, and Fig. 1e's samples panel."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mbpge.reporting.loading import Run, group
from mbpge.reporting.statistics import (
    MIN_SEEDS_FOR_CI,
    bootstrap_band,
    common_grid,
    final_upscale,
    on_grid,
)


def plot_curves(runs: list[Run], out: str | Path, window: int = 10) -> Path:
    """Return vs real steps, one panel per task: each seed a thin line, the mean over seeds
    bold (with a 95% bootstrap band from 5 seeds); plus a panel of total (real + fictitious)
    vs real samples when model-based runs are present."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    groups = group(runs)
    tasks = sorted({t for t, _ in groups})
    color = {a: f"C{i}" for i, a in enumerate(sorted({a for _, a in groups}))}  # same in panels
    # Fig. 1e: MBPGE's real vs total samples (MB-MPO's imagined counts dwarf it: see the table)
    enriched = [r for r in runs if r.algo.startswith("mbpge") and "upscale" in r.columns]
    n_panels = len(tasks) + int(bool(enriched))
    n_cols = min(n_panels, 3)
    n_rows = -(-n_panels // n_cols)
    fig, axes = plt.subplots(n_rows, n_cols, figsize=(5.2 * n_cols, 4 * n_rows), squeeze=False)
    axes = list(axes.flat)
    for ax in axes[n_panels:]:
        ax.set_visible(False)
    for ax, task in zip(axes, tasks, strict=False):
        for (t, algo), rs in groups.items():
            if t != task:
                continue
            grid = common_grid(rs)
            vals = np.stack([on_grid(r, grid, window) for r in rs])
            plot_seeds(ax, grid, vals, color[algo], f"{algo} (n={len(rs)})")
        finish_axes(ax, f"{task} (thin: seeds, bold: mean)", f"return (last {window} ep.)")
    if enriched:
        plot_samples(axes[n_panels - 1], enriched)
    return save_figure(fig, out, dpi=110)


def plot_samples(ax, enriched: list[Run]) -> None:
    """Fig. 1e's panel: total (real + fictitious) against real samples of the MBPGE runs, tasks
    told apart by colour, the enrichment variants by line style."""
    task_color = {t: f"C{i}" for i, t in enumerate(sorted({r.task for r in enriched}))}
    variants = sorted({r.algo for r in enriched})
    styles = dict(zip(variants, ("-", "--", ":", "-."), strict=False))
    for (task, algo), rs in group(enriched).items():
        grid = common_grid(rs)
        totals = np.stack([np.interp(grid, r.col("real_steps"), r.col("total_steps")) for r in rs])
        up = np.mean([final_upscale(r) for r in rs])
        ax.plot(grid, totals.mean(0), color=task_color[task], ls=styles.get(algo, "-"),
                label=f"{task} {algo} (x{up:.2f})")  # fmt: skip
    ax.plot([0, ax.get_xlim()[1]], [0, ax.get_xlim()[1]], "k", lw=0.8, label="real only")
    ax.set(title="samples used for updates", xlabel="real steps", ylabel="real + fictitious")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)


def finish_axes(ax, title: str, ylabel: str) -> None:
    """A learning-curve panel's title and labels (x: real environment steps), grid and legend."""
    ax.set(title=title, xlabel="real environment steps", ylabel=ylabel)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)


def plot_seeds(ax, grid: np.ndarray, vals: np.ndarray, color: str, label: str) -> None:
    """Each seed's curve (rows of ``vals`` on ``grid``) a thin line, their mean bold, and from
    :data:`MIN_SEEDS_FOR_CI` seeds the mean's 95% bootstrap band."""
    for v in vals:
        ax.plot(grid, v, color=color, lw=0.6, alpha=0.45)
    mean, lo, hi = bootstrap_band(vals)
    ax.plot(grid, mean, color=color, lw=2, label=label)
    if len(vals) >= MIN_SEEDS_FOR_CI:
        ax.fill_between(grid, lo, hi, color=color, alpha=0.2)


def save_figure(fig, out: str | Path, dpi: int = 110) -> Path:
    """Lay ``fig`` out, write it to ``out`` (its folder made), close it, return the path.
    Legends and titles are literal text: a ``$`` in a run label is a dollar sign, not
    matplotlib's mathtext (``'$^$'`` made the whole figure fail); axis labels keep theirs."""
    import matplotlib.pyplot as plt

    for ax in fig.axes:
        legend = ax.get_legend()
        for text in [ax.title, *(legend.get_texts() if legend else [])]:
            text.set_parse_math(False)
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=dpi)
    plt.close(fig)
    return out
