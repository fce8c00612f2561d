"""Statistics of learning curves across seeds.

The curve of one run is the mean return of its last ``window`` real episodes as a function of
real steps (per-iteration episode means weighted by their episode counts), interpolated on a
common real-step grid; across seeds we report the mean and a 95% percentile-bootstrap band of
the mean (:func:`bootstrap`, the one resampler). Final-performance statistics (IQM,
probability of improvement) use rliable, in :mod:`mbpge.experiments.tables`.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable

import numpy as np

from mbpge.experiments.loading import Run, group


def bootstrap(
    stat: Callable[..., np.ndarray | float],
    groups: list[np.ndarray],
    n_boot: int,
    rng: np.random.Generator,
) -> np.ndarray:
    """``stat`` of ``n_boot`` resamples: each resample draws every group's rows (seeds) with
    replacement, group after group; ``stat`` takes the resampled groups in order."""
    return np.array(
        [stat(*(g[rng.integers(0, len(g), len(g))] for g in groups)) for _ in range(n_boot)]
    )


def final_upscale(run: Run) -> float:
    """Total (real + fictitious) over real samples at the run's last iteration (Fig. 1e)."""
    return float(run.col("total_steps")[-1] / run.col("real_steps")[-1])


def episode_curve(run: Run, window: int = 10) -> tuple[np.ndarray, np.ndarray]:
    """(real steps, mean return of the last ``window`` real episodes) after every iteration."""
    steps, means, counts = run.col("real_steps"), run.col("return_real_mean"), run.col("n_real")
    counts = np.nan_to_num(counts, nan=1.0).astype(int).clip(min=1)
    values, out = [], []
    for m, c in zip(means, counts, strict=True):
        values.extend([m] * c)
        out.append(float(np.mean(values[-window:])))
    return steps, np.array(out)


def on_grid(run: Run, grid: np.ndarray, window: int = 10) -> np.ndarray:
    x, y = episode_curve(run, window)
    v = np.interp(grid, x, y)
    v[(grid < x[0]) | (grid > x[-1])] = np.nan
    return v


def bootstrap_band(values: np.ndarray, n_boot: int = 2000, seed: int = 0, ci: float = 0.95):
    """Mean over axis 0 and its percentile-bootstrap CI (rows are seeds)."""
    rng = np.random.default_rng(seed)
    values = np.asarray(values, dtype=float)
    n = values.shape[0]
    with warnings.catch_warnings():  # grid points no seed has reached yet are NaN, by design
        warnings.simplefilter("ignore", RuntimeWarning)
        mean = np.nanmean(values, axis=0)
        if n < 2:
            return mean, mean.copy(), mean.copy()
        boots = bootstrap(lambda v: np.nanmean(v, axis=0), [values], n_boot, rng)
        lo, hi = np.nanpercentile(boots, [(1 - ci) / 2 * 100, (1 + ci) / 2 * 100], axis=0)
    return mean, lo, hi


def common_grid(runs: list[Run], n: int = 100) -> np.ndarray:
    last = min(r.col("real_steps")[-1] for r in runs)
    return np.linspace(0, last, n)


def iteration_seconds(run: Run, up_to: float) -> np.ndarray:
    """Seconds of each iteration that ended at or before ``up_to`` real steps (all if none)."""
    dt = np.diff(run.col("wall_s"), prepend=0.0)
    keep = run.col("real_steps") <= up_to
    return dt[keep] if keep.any() else dt


def final_step(runs: list[Run], task: str) -> float:
    """The last real step every run of ``task`` has reached: where final returns compare."""
    return min(r.col("real_steps")[-1] for r in runs if r.task == task)


def final_scores(runs: list[Run], window: int = 10) -> dict[tuple[str, str], np.ndarray]:
    """Per (task, algo): each seed's return at the task's common final real step."""
    out = {}
    for (task, algo), rs in group(runs).items():
        last = np.array([final_step(runs, task)])
        out[(task, algo)] = np.array([on_grid(r, last, window)[0] for r in rs])
    return out


def steps_to_reach(grid: np.ndarray, curve: np.ndarray, target: float) -> float:
    """First grid point where ``curve`` is at least ``target``; inf if it never is."""
    hit = np.flatnonzero(curve >= target)
    return float(grid[hit[0]]) if hit.size else np.inf


def efficiency_ratio(
    grid: np.ndarray, base: np.ndarray, other: np.ndarray
) -> tuple[float, float, float, float]:
    """(R*, baseline steps to R*, other's steps to R*, ratio) from per-seed curves on ``grid``
    (rows are seeds): R* is the baseline's mean return at the grid's end, and a method's steps
    are where its mean curve first reaches R* (within the grid: the budget is the same). The
    ratio is 0 when ``other`` never reaches R*."""
    with warnings.catch_warnings():  # grid points before a run's first iteration are NaN
        warnings.simplefilter("ignore", RuntimeWarning)
        b, o = np.nanmean(base, axis=0), np.nanmean(other, axis=0)
    target = float(b[-1])
    n_base, n_other = steps_to_reach(grid, b, target), steps_to_reach(grid, o, target)
    return target, n_base, n_other, (n_base / n_other if np.isfinite(n_other) else 0.0)
