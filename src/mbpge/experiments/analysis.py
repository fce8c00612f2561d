"""Learning curves and statistics across seeds from run folders (``progress.csv`` files).

The curve of one run is the mean return of its last ``window`` real episodes as a function of
real steps (per-iteration episode means weighted by their episode counts), interpolated on a
common real-step grid; across seeds we report the mean and a 95% percentile-bootstrap band of
the mean. Final-performance statistics (IQM, probability of improvement) use rliable.
"""

from __future__ import annotations

import csv
import json
import logging
import warnings
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

log = logging.getLogger("mbpge")


@dataclass
class Run:
    folder: Path
    task: str
    algo: str
    seed: int
    columns: dict[str, np.ndarray]
    summary: dict = field(default_factory=dict)
    commit: str = "unrecorded"
    """Short commit of the code that made the run (``+dirty`` if the tree was), from its
    config.yaml provenance; ``unrecorded`` for runs made before provenance was written."""

    def col(self, name: str) -> np.ndarray:
        return self.columns.get(name, np.full(len(self.columns["real_steps"]), np.nan))


def find_runs(paths: list[str | Path], label_by: str | None = None) -> list[Run]:
    """Every run folder (one holding ``progress.csv``) under ``paths``; a folder that cannot be
    read (no or a damaged ``config.yaml``, a malformed ``progress.csv``) is skipped with a
    one-line warning that names it, and the rest are returned.

    ``label_by`` names a resolved config value (dotted, e.g. ``alpha`` or ``model.preset``):
    runs whose config has it are labelled ``{algo}-{leaf}{value}``, whatever label they were
    trained under. Figure 2 uses ``alpha``, so that a default-profile ``mbpge`` run shows as
    the alpha its task resolved to (Hopper 1, Walker2d 0.8) next to the ``--set alpha=X`` runs.
    """
    folders = set()
    for p in map(Path, paths):
        if (p / "progress.csv").exists():
            folders.add(p)
        folders.update(f.parent for f in p.rglob("progress.csv"))
    runs = []
    for f in sorted(folders):
        try:
            run = load_run(f, label_by)
        except (OSError, ValueError, KeyError, TypeError, csv.Error, yaml.YAMLError) as e:
            why = (str(e).splitlines() or [""])[0]
            log.warning("warning: skipped %s (%s: %s)", f, type(e).__name__, why)
            continue
        if run is not None:
            runs.append(run)
    return runs


def load_run(folder: Path, label_by: str | None = None) -> Run | None:
    """The run in ``folder`` (None if it has no iteration yet); raises on a damaged file."""
    meta = yaml.safe_load((folder / "config.yaml").read_text())
    if not isinstance(meta, dict):
        raise ValueError("config.yaml is not a run record")
    with open(folder / "progress.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    if not rows:
        return None
    cols = {k: np.array([float(r[k]) if r[k] != "" else np.nan for r in rows]) for k in rows[0]}
    if "real_steps" not in cols or len(cols["real_steps"]) == 0:
        raise ValueError("progress.csv has no real_steps column")
    summary = (
        json.loads((folder / "summary.json").read_text())
        if (folder / "summary.json").exists()
        else {}
    )
    label = meta.get("label", meta["algo"])
    if label_by is not None:
        value = _config_value(meta.get("config") or {}, label_by)
        if value is not None:
            label = variant_label(meta["algo"], label_by, value)
    prov = meta.get("provenance") or {}
    commit = str(prov.get("commit", "unrecorded"))
    commit = (commit[:7] if commit != "unrecorded" else commit) + (
        "+dirty" if prov.get("dirty") else ""
    )
    return Run(folder, meta["task"], label, int(meta["seed"]), cols, summary, commit)


def variant_label(algo: str, key: str, value) -> str:
    """The label of a run that differs by one config value, e.g. ``mbpge-alpha0.8`` (the labels
    ``reproduce figure2`` trains under and ``find_runs(label_by=...)`` gives)."""
    shown = f"{value:g}" if isinstance(value, float) else str(value)
    return f"{algo}-{key.rsplit('.', 1)[-1]}{shown}"


def _config_value(config: dict, dotted: str):
    """``config['a']['b']`` for ``'a.b'``; None where the run's config has no such key."""
    value = config
    for key in dotted.split("."):
        if not isinstance(value, dict) or key not in value:
            return None
        value = value[key]
    return value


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
        idx = rng.integers(0, n, size=(n_boot, n))
        boots = np.nanmean(values[idx], axis=1)
        lo, hi = np.nanpercentile(boots, [(1 - ci) / 2 * 100, (1 + ci) / 2 * 100], axis=0)
    return mean, lo, hi


def group(runs: list[Run]) -> dict[tuple[str, str], list[Run]]:
    out: dict[tuple[str, str], list[Run]] = defaultdict(list)
    for r in runs:
        out[(r.task, r.algo)].append(r)
    return dict(sorted(out.items()))


def common_grid(runs: list[Run], n: int = 100) -> np.ndarray:
    last = min(r.col("real_steps")[-1] for r in runs)
    return np.linspace(0, last, n)


def plot_curves(runs: list[Run], out: str | Path, window: int = 10) -> Path:
    """Return vs real steps, mean and 95% bootstrap band over seeds, one panel per task; plus a
    panel of total (real + fictitious) vs real samples when model-based runs are present."""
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
            mean, lo, hi = bootstrap_band(np.stack([on_grid(r, grid, window) for r in rs]))
            ax.plot(grid, mean, color=color[algo], label=f"{algo} (n={len(rs)})")
            ax.fill_between(grid, lo, hi, color=color[algo], alpha=0.25)
        ax.set(title=task, xlabel="real environment steps", ylabel=f"return (last {window} ep.)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    if enriched:
        # tasks told apart by colour, the enrichment variants by line style
        ax = axes[n_panels - 1]
        task_color = {t: f"C{i}" for i, t in enumerate(sorted({r.task for r in enriched}))}
        variants = sorted({r.algo for r in enriched})
        styles = dict(zip(variants, ("-", "--", ":", "-."), strict=False))
        for (task, algo), rs in group(enriched).items():
            grid = common_grid(rs)
            totals = np.stack(
                [np.interp(grid, r.col("real_steps"), r.col("total_steps")) for r in rs]
            )
            up = np.mean([final_upscale(r) for r in rs])
            ax.plot(
                grid,
                totals.mean(0),
                color=task_color[task],
                ls=styles.get(algo, "-"),
                label=f"{task} {algo} (x{up:.2f})",
            )
        ax.plot([0, ax.get_xlim()[1]], [0, ax.get_xlim()[1]], "k", lw=0.8, label="real only")
        ax.set(title="samples used for updates", xlabel="real steps", ylabel="real + fictitious")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def summary_table(
    runs: list[Run], at: tuple[int, ...] = (25_000, 50_000, 100_000), window: int = 10
) -> str:
    """Markdown: return at given real steps (mean [95% CI] over seeds), upscale, s per 10k real
    steps, the median seconds per iteration up to the last of ``at``, and the commits that made
    the runs."""
    head = (
        "| task | algo | seeds | "
        + " | ".join(f"return @ {a / 1000:g}k" for a in at)
        + " | upscale total/real | s per 10k real steps | s per iteration (median) | commits |"
    )
    lines = [head, "|" + "---|" * (7 + len(at))]
    for (task, algo), rs in group(runs).items():
        grid = np.array(at, dtype=float)
        vals = np.stack([on_grid(r, grid, window) for r in rs])
        mean, lo, hi = bootstrap_band(vals)
        reached = np.isfinite(vals).sum(0)
        cells = [
            (f"{m:.0f} [{a:.0f}, {b:.0f}]" + (f" (n={c})" if c < len(rs) else ""))
            if np.isfinite(m)
            else "n/a"
            for m, a, b, c in zip(mean, lo, hi, reached, strict=True)
        ]
        up = np.mean([final_upscale(r) for r in rs])
        wall = [r.col("wall_s")[-1] / r.col("real_steps")[-1] * 1e4 for r in rs]
        per_it = np.median(np.concatenate([iteration_seconds(r, max(at)) for r in rs]))
        lines.append(
            f"| {task} | {algo} | {len(rs)} | "
            + " | ".join(cells)
            + f" | {up:.2f} | {np.mean(wall):.1f} | {per_it:.2f} | "
            + f"{', '.join(sorted({r.commit for r in rs}))} |"
        )
    return "\n".join(lines) + "\n"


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


def rliable_table(runs: list[Run], baseline: str = "ppo", window: int = 10) -> str:
    """Final return: IQM with 95% stratified-bootstrap CI (rliable), and the probability that
    each algorithm improves on ``baseline`` per task."""
    from rliable import library as rly
    from rliable import metrics

    scores = final_scores(runs, window)
    tasks = sorted({t for t, _ in scores})
    algos = sorted({a for _, a in scores})
    lines = [
        "| task | algo | seeds | at real step | mean final return | IQM [95% CI] "
        f"| P(algo > {baseline}) |",
        "|---|---|---|---|---|---|---|",
    ]
    for task in tasks:
        for algo in algos:
            if (task, algo) not in scores:
                continue
            s = scores[(task, algo)][:, None]
            point, ci = rly.get_interval_estimates(
                {algo: s},
                lambda x: np.array([metrics.aggregate_iqm(x)]),
                reps=2000,
                random_state=np.random.RandomState(0),
            )
            p_imp = "n/a"
            if algo != baseline and (task, baseline) in scores:
                b = scores[(task, baseline)][:, None]
                p_imp = f"{float(metrics.probability_of_improvement(s, b)):.2f}"
            lines.append(
                f"| {task} | {algo} | {len(s)} | {final_step(runs, task):.0f} | {s.mean():.1f} | "
                f"{float(point[algo][0]):.1f} [{ci[algo][0][0]:.1f}, {ci[algo][1][0]:.1f}] "
                f"| {p_imp} |"
            )
    return "\n".join(lines) + "\n"


PAPER_UPSCALE = {"Hopper": 10.62, "Swimmer": 4.62, "HalfCheetah": 2.44, "Walker2d": 1.94}
"""MBPGE's total / real samples at 4e5 real steps, as printed in the paper's text on Fig. 1e."""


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
    reaches the target counts as ratio 0, and the share of resamples that reach it is given)."""
    rng = np.random.default_rng(seed)
    groups = group(runs)
    grid = np.linspace(0.0, at, 401)
    lines = [
        f"| task | algo | seeds (algo/{baseline}) | {baseline} return @ {at / 1000:g}k "
        f"| {baseline} steps to it | algo steps to it | ratio [95% CI] | resamples reaching it |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for (task, algo), rs in groups.items():
        base = groups.get((task, baseline))
        if algo == baseline or not base or min(r.col("real_steps")[-1] for r in base) < at:
            continue  # no baseline, or it has not reached ``at``: no target
        b = np.stack([on_grid(r, grid, window) for r in base])
        o = np.stack([on_grid(r, grid, window) for r in rs])
        target, n_base, n_other, ratio = efficiency_ratio(grid, b, o)
        boots = np.array(
            [
                efficiency_ratio(
                    grid,
                    b[rng.integers(0, len(b), len(b))],
                    o[rng.integers(0, len(o), len(o))],
                )[3]
                for _ in range(n_boot)
            ]
        )
        lo, hi = np.percentile(boots, [2.5, 97.5])
        other = f"{n_other:,.0f}" if np.isfinite(n_other) else f"not reached by {at:,.0f}"
        point = f"{ratio:.2f}" if np.isfinite(n_other) else f"< {n_base / at:.2f}"
        lines.append(
            f"| {task} | {algo} | {len(rs)}/{len(base)} | {target:.0f} | {n_base:,.0f} | {other} "
            f"| {point} [{lo:.2f}, {hi:.2f}] | {np.mean(boots > 0):.0%} |"
        )
    return "\n".join(lines) + "\n"


def upscale_table(runs: list[Run], at: float = 100_000) -> str:
    """Markdown: total (real + fictitious) / real samples of the MBPGE variants at ``at`` real
    steps (mean [95% bootstrap CI] over seeds) next to the paper's Fig. 1e factor at 4e5."""
    lines = [
        f"| task | algo | seeds | upscale @ {at / 1000:g}k | paper @ 400k (Fig. 1e) |",
        "|---|---|---|---|---|",
    ]
    for (task, algo), rs in group(runs).items():
        if not algo.startswith("mbpge"):
            continue
        ups = [
            np.interp(at, r.col("real_steps"), r.col("total_steps")) / at
            for r in rs
            if r.col("real_steps")[-1] >= at
        ]
        if not ups:
            continue
        mean, lo, hi = bootstrap_band(np.array(ups)[:, None])
        paper = f"{PAPER_UPSCALE[task]:.2f}" if task in PAPER_UPSCALE else "n/a"
        lines.append(
            f"| {task} | {algo} | {len(ups)} | {mean[0]:.2f} [{lo[0]:.2f}, {hi[0]:.2f}] | {paper} |"
        )
    return "\n".join(lines) + "\n"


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
    lines = [
        "| task | algo | seeds | " + " | ".join(f"{c} first / last quarter" for c in cols) + " |",
        "|" + "---|" * (3 + len(cols)),
    ]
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
        lines.append(f"| {task} | {algo} | {len(rs)} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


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
            f"## Sample efficiency against PPO (at {last / 1000:g}k real steps)\n",
            sample_efficiency_table(runs, last, window=window),
            f"## Upscale (Fig. 1e) at {last / 1000:g}k real steps\n",
            upscale_table(runs, last),
            "## The model-based runs' logs: eq. 16 ratio, enrichment, model calibration\n",
            diagnostics_table(runs),
            "## Final return (rliable)\n",
            rliable_table(runs, window=window),
        ]
    )
