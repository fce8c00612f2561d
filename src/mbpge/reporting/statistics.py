"""Statistics of learning curves across seeds.

The curve of one run is the mean return of its last ``window`` real episodes as a function of
real steps (per-iteration episode means weighted by their episode counts), interpolated on a
common real-step grid. Across seeds a table reports the mean and an interval whose name it
prints (:class:`Band`): below :data:`MIN_SEEDS_FOR_CI` seeds the lowest and highest seed (a
percentile bootstrap of 3 values lands on them), from there on rliable's stratified bootstrap
CI of the mean and the IQM with a fixed, recorded seed. Comparisons (:class:`Comparison`) give
rliable's probability of improvement and SciPy's exact permutation test over seeds.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from mbpge.reporting.loading import Run, group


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


def final_scores(
    runs: list[Run], window: int = 10
) -> dict[tuple[str, str], tuple[float, np.ndarray]]:
    """Per (task, algo): the real step its seeds are scored at and each seed's return there.
    The step is the task's common final real step (:func:`final_step`), where the methods
    compare; a group with a seed that has no point by then (its first iteration ends past it)
    is scored at its own final step instead, never as NaN."""
    out = {}
    for (task, algo), rs in group(runs).items():
        step = final_step(runs, task)
        vals = np.array([on_grid(r, np.array([step]), window)[0] for r in rs])
        if not np.isfinite(vals).all():
            step = final_step(rs, task)
            vals = np.array([on_grid(r, np.array([step]), window)[0] for r in rs])
        out[(task, algo)] = (step, vals)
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
    ratio is 0 when ``other`` never reaches R*. A curve at R* from the grid's start counts as
    reaching it at the grid's first point after 0 (its resolution): no method gets there in
    0 steps, and a bootstrap resample with a low R* would otherwise divide by 0."""
    with warnings.catch_warnings():  # grid points before a run's first iteration are NaN
        warnings.simplefilter("ignore", RuntimeWarning)
        b, o = np.nanmean(base, axis=0), np.nanmean(other, axis=0)
    target, first = float(b[-1]), float(grid[grid > 0][0])
    n_base, n_other = (max(steps_to_reach(grid, c, target), first) for c in (b, o))
    return target, n_base, n_other, (n_base / n_other if np.isfinite(n_other) else 0.0)


MIN_SEEDS_FOR_CI = 5
"""Below this many seeds an interval is the seed range, not a bootstrap CI."""
BOOT_SEED = 0
"""The seed of every bootstrap a report prints (named beside its interval)."""
BOOT_REPS = 2000


@dataclass(frozen=True)
class Band:
    """A point estimate over seeds (the mean or the IQM) and an interval around it, with the
    interval's name (``statistic``)."""

    point: float
    lo: float
    hi: float
    n: int
    statistic: str

    def cell(self, fmt: str = ".0f") -> str:
        """``mean [lo, hi]`` (``n/a`` with no value)."""
        if not np.isfinite(self.point):
            return "n/a"
        return f"{self.point:{fmt}} [{self.lo:{fmt}}, {self.hi:{fmt}}]"


def band_name(n: int, what: str = "mean") -> str:
    """The name of the interval :func:`seed_band` gives for ``n`` seeds."""
    if n < MIN_SEEDS_FOR_CI:
        return f"min-max of {n} seed{'s' * (n != 1)}"
    boot = f"{BOOT_REPS} resamples, seed {BOOT_SEED}"
    return f"95% stratified bootstrap CI of the {what}, {n} seeds ({boot})"


def _seeded_bootstraps():
    """rliable's two stratified bootstraps, drawing their resample indices from the bootstrap's
    own generator. rliable 1.2 draws them with the global ``np.random.choice``, so the
    ``random_state`` it forwards to arch seeds nothing and two calls give two intervals."""
    from rliable import library as rly

    class Stratified(rly.StratifiedBootstrap):
        def update_indices(self):
            indices = self.generator.choice(self._num_items, self._args_shape, replace=True)
            if self._task_bootstrap:
                shape = self._strata_indices[0].shape
                tasks = self.generator.choice(self._num_tasks, shape, replace=True)
                return (indices, tasks, *self._strata_indices[1:])
            return (indices, *self._strata_indices)

    class StratifiedIndependent(rly.StratifiedIndependentBootstrap):
        def _get_indices(self, num_runs, array_shape, strata_indices):
            return (self.generator.choice(num_runs, array_shape, replace=True), *strata_indices)

    return Stratified, StratifiedIndependent


def _rliable_interval(func: Callable, scores, seed: int) -> tuple[float, float, float]:
    """rliable's point estimate and 95% stratified-bootstrap percentile interval of ``func`` on
    ``scores`` (an array of runs x tasks, or a tuple of them for a pairwise statistic), the
    resamples drawn from a generator of ``seed``."""
    stratified, independent = _seeded_bootstraps()
    rng = np.random.default_rng(seed)
    pair = isinstance(scores, tuple)
    boot = independent(*scores, seed=rng) if pair else stratified(scores, seed=rng)
    point = func(*scores) if pair else func(scores)
    ci = boot.conf_int(lambda *s: np.atleast_1d(func(*s)), reps=BOOT_REPS, method="percentile")
    return float(point), float(ci[0][0]), float(ci[1][0])


def finite_mean(x) -> float:
    """The mean of the finite values of ``x`` (NaN where there are none, without NumPy's
    "Mean of empty slice" warning, which a run with damaged logs printed in every report)."""
    x = np.asarray(x, dtype=float)
    x = x[np.isfinite(x)]
    return float(x.mean()) if x.size else float("nan")


def seed_band(values, what: str = "mean", seed: int = BOOT_SEED) -> Band:
    """``what`` (``mean`` or ``IQM``) of the finite ``values`` (one per seed) and its interval:
    the seed range below :data:`MIN_SEEDS_FOR_CI` seeds, rliable's stratified bootstrap CI from
    there on."""
    from rliable import metrics

    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    n = len(v)
    if n == 0:
        return Band(np.nan, np.nan, np.nan, 0, band_name(0, what))
    stat = metrics.aggregate_iqm if what == "IQM" else metrics.aggregate_mean
    if n < MIN_SEEDS_FOR_CI:
        return Band(float(stat(v[:, None])), float(v.min()), float(v.max()), n, band_name(n, what))
    point, lo, hi = _rliable_interval(stat, v[:, None], seed)
    return Band(point, lo, hi, n, band_name(n, what))


def permutation_p(a, b) -> float:
    """Exact two-sided permutation test of equal means over seeds (SciPy, every split of the
    pooled seeds): the share of splits whose difference of means is at least as extreme; NaN
    where a group has one seed."""
    from scipy import stats

    a, b = (np.asarray(x, dtype=float) for x in (a, b))
    a, b = a[np.isfinite(a)], b[np.isfinite(b)]
    if min(len(a), len(b)) < 2:
        return float("nan")  # one seed has no spread to test against
    result = stats.permutation_test(
        (a, b),
        lambda x, y, axis: np.mean(x, axis=axis) - np.mean(y, axis=axis),
        permutation_type="independent",
        n_resamples=np.inf,
        alternative="two-sided",
        vectorized=True,
    )
    return float(result.pvalue)


@dataclass(frozen=True)
class Comparison:
    """Method A against method B over seeds: P(A > B) (rliable's probability of improvement)
    with its interval where both have enough seeds, and the exact permutation p."""

    p_improve: float
    lo: float
    hi: float
    p_value: float
    n_a: int
    n_b: int

    def p_cell(self) -> str:
        return f"{self.p_value:.2f}" if np.isfinite(self.p_value) else "n/a (1 seed)"

    def improve_cell(self) -> str:
        if np.isnan(self.lo):
            return f"{self.p_improve:.2f} (no CI below {MIN_SEEDS_FOR_CI} seeds)"
        return f"{self.p_improve:.2f} [{self.lo:.2f}, {self.hi:.2f}]"


def probability_of_improvement(x: np.ndarray, y: np.ndarray) -> float:
    """rliable's ``metrics.probability_of_improvement`` (Agarwal et al. 2021) of runs x tasks
    scores ``x`` over ``y``, value for value (tested): per task the Mann-Whitney U of ``x``
    over the pairs, count(x > y) + count(x = y) / 2, divided by their number, then the mean
    over tasks. rliable asks SciPy for each U, whose per-call overhead made 2000 bootstrap
    resamples of it most of a report's time; here U is counted with NumPy."""
    per_task = []
    for t in range(x.shape[1]):
        xt, yt = x[:, t, None], y[None, :, t]
        u = np.count_nonzero(xt > yt) + 0.5 * np.count_nonzero(xt == yt)
        per_task.append(u / (x.shape[0] * y.shape[0]))
    return np.mean(per_task)


def compare(a, b, seed: int = BOOT_SEED) -> Comparison:
    """:class:`Comparison` of the finite per-seed scores ``a`` against ``b``."""
    a, b = (np.asarray(x, dtype=float) for x in (a, b))
    a, b = a[np.isfinite(a)], b[np.isfinite(b)]
    pair = (a[:, None], b[:, None])
    if min(len(a), len(b)) < MIN_SEEDS_FOR_CI:
        p, lo, hi = float(probability_of_improvement(*pair)), np.nan, np.nan
    else:
        p, lo, hi = _rliable_interval(probability_of_improvement, pair, seed)
    return Comparison(p, lo, hi, permutation_p(a, b), len(a), len(b))


def aggregate_iqm(scores: np.ndarray, seed: int = BOOT_SEED) -> Band:
    """IQM over every run of every task of ``scores`` (runs x tasks, normalised), with rliable's
    stratified bootstrap CI from :data:`MIN_SEEDS_FOR_CI` runs per task, the range below."""
    from rliable import metrics

    n = scores.shape[0]
    point = float(metrics.aggregate_iqm(scores))
    if n < MIN_SEEDS_FOR_CI:
        name = f"min-max of {scores.size} runs ({n} seeds x {scores.shape[1]} tasks)"
        return Band(point, float(scores.min()), float(scores.max()), n, name)
    _, lo, hi = _rliable_interval(metrics.aggregate_iqm, scores, seed)
    return Band(point, lo, hi, n, band_name(n, "IQM") + f" per task, {scores.shape[1]} tasks")


def profile_intervals(scores: dict[str, np.ndarray], taus: np.ndarray) -> dict[str, np.ndarray]:
    """rliable's 95% stratified bootstrap band of each score distribution (the performance
    profile at ``taus``), resampled with a generator of seed :data:`BOOT_SEED`."""
    from rliable import library as rly

    stratified, _ = _seeded_bootstraps()
    bands = {}
    for key, s in scores.items():
        boot = stratified(s, seed=np.random.default_rng(BOOT_SEED))
        func = lambda x: rly.score_distributions(x, taus)  # noqa: E731
        bands[key] = boot.conf_int(func, reps=BOOT_REPS, method="percentile")
    return bands


def efficiency_interval(
    grid: np.ndarray,
    base: np.ndarray,
    other: np.ndarray,
    n_boot: int = BOOT_REPS,
    seed: int = BOOT_SEED,
) -> tuple[float, float, float] | None:
    """95% percentile bootstrap interval of :func:`efficiency_ratio` (both methods' seeds
    resampled with a generator of ``seed``; a resample where ``other`` never reaches the target
    counts as 0) and the share of resamples that reach it; None below :data:`MIN_SEEDS_FOR_CI`
    seeds in either."""
    if min(len(base), len(other)) < MIN_SEEDS_FOR_CI:
        return None
    rng = np.random.default_rng(seed)
    boots = bootstrap(lambda b, o: efficiency_ratio(grid, b, o)[3], [base, other], n_boot, rng)
    lo, hi = np.percentile(boots, [2.5, 97.5])
    return float(lo), float(hi), float(np.mean(boots > 0))
