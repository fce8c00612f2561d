"""The standard benchmark's report: every run, ours and the peers', scored the same
way, by its periodic evaluation (``evaluations.csv``: the mean action, 10 episodes on a separate
env, every 5k real steps), with published reference rows beside them.

Per task a table (evaluation return at 25k/50k/75k/100k real steps: the mean over seeds and an
interval the table names, :class:`~mbpge.reporting.statistics.Band`; the real steps SB3 PPO
needs to reach its own 100k return divided by the method's; wall-clock seconds per 10k real
steps, evaluations excluded), the comparisons with the peers, and a figure; across tasks the
IQM of normalised scores and a performance profile.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from mbpge.reporting.evaluations import EvalCurve, by_label, load_eval_curves, on_marks
from mbpge.reporting.loading import by_number, pooled
from mbpge.reporting.plots import finish_axes, plot_seeds, save_figure
from mbpge.reporting.statistics import (
    BOOT_SEED,
    MIN_SEEDS_FOR_CI,
    Band,
    aggregate_iqm,
    compare,
    efficiency_interval,
    efficiency_ratio,
    finite_mean,
    profile_intervals,
    seed_band,
)
from mbpge.reporting.tables import markdown_table, markdown_text
from mbpge.running import studies

log = logging.getLogger("mbpge")
MARKS = (25_000, 50_000, 75_000, 100_000)


def load_published() -> tuple[dict, str]:
    """(method -> task -> real steps -> per-'seed' values, the source in one sentence), from
    ``studies/published.yaml``."""
    doc = studies.load("published")
    src = doc["source"]
    source = (
        f"{src['repository']}, {src['files']} at commit {src['commit']} ({src['what']} "
        f"{src['mbpo']}), not re-run here: per method and mark, the mean over the file's 'seed' "
        "rows at the logged step nearest the mark (ties to the earlier)"
    )
    runs = {
        m: {t: {int(k): tuple(map(float, v)) for k, v in marks.items()} for t, marks in ts.items()}
        for m, ts in doc["runs"].items()
    }
    return runs, source


PUBLISHED_RUNS, PUBLISHED_SOURCE = load_published()
PUBLISHED: dict[str, dict[str, dict[int, float]]] = {
    f"{m} (published)": {t: {k: float(np.mean(v)) for k, v in marks.items()}
                         for t, marks in ts.items()}
    for m, ts in PUBLISHED_RUNS.items()
}  # fmt: skip
"""Published rows, not re-run: method -> task -> real steps -> mean return."""


def marks_band(cs: list[EvalCurve], marks: np.ndarray) -> list[Band]:
    """Per mark, the mean over ``cs``'s seeds that reached it and its named interval."""
    vals = np.stack([on_marks(c, marks) for c in cs])
    return [seed_band(vals[:, j]) for j in range(len(marks))]


PUBLISHED_HORIZON = 1000
"""The episode horizon of the published rows (Gymnasium's own for the MuJoCo tasks): they stand
beside runs of this horizon only."""


def standard_table(
    curves: list[EvalCurve], task: str, baseline: str = "sb3-ppo", published: bool = True
) -> str:
    """Markdown: per method of ``task``, the evaluation return at :data:`MARKS` (mean and the
    interval its last column names), the IQM at 100k from 5 seeds, the steps ratio against
    ``baseline`` at 100k and the seconds per 10k real steps; then, with ``published``, the
    published rows. ``curves`` are of one horizon (:func:`report_standard` splits them)."""
    marks = np.array(MARKS, dtype=float)
    grid = np.linspace(0.0, MARKS[-1], 401)
    groups = by_label(curves, task)
    header = ["method", "seeds", *(f"eval return @ {m // 1000}k" for m in MARKS)]
    header += [f"IQM @ {MARKS[-1] // 1000}k [its 95% CI] (from {MIN_SEEDS_FOR_CI} seeds)"]
    header += [f"{markdown_text(baseline)} steps to its 100k return / method's"]
    header.append("s per 10k real steps")
    header.append("interval of the eval return columns")
    rows = []
    base = groups.get(baseline)
    for label, cs in groups.items():
        bands = marks_band(cs, marks)
        cells = [b.cell() for b in bands]
        last = np.array([on_marks(c, marks[-1:])[0] for c in cs])
        iqm = seed_band(last, "IQM")
        iqm_cell = iqm.cell() if iqm.n >= MIN_SEEDS_FOR_CI else "-"
        ratio = "-"
        if base and label != baseline and all(c.steps[-1] >= MARKS[-1] for c in cs + base):
            ratio = ratio_cell(grid, base, cs)
        wall = finite_mean([c.s_per_10k for c in cs])
        names = sorted({b.statistic for b in bands if b.n})
        rows.append(
            [
                markdown_text(label),
                str(len(cs)),
                *cells,
                iqm_cell,
                ratio,
                f"{wall:.0f}",
                "; ".join(names),
            ]
        )
    for method, tasks in PUBLISHED.items() if published else ():
        if task in tasks:
            cells = [f"{tasks[task][m]:.0f}" if m in tasks[task] else "" for m in MARKS]
            name = method.split(" (")[0]
            n = "/".join(map(str, sorted({len(v) for v in PUBLISHED_RUNS[name][task].values()})))
            what = "the middle curve (a mean)" if name == "MBPO" else f"mean of {n} seeds"
            rows.append([method, "", *cells, "", "", "", what])
    note = ""
    if base and all(c.steps[-1] >= MARKS[-1] for c in base):
        b = np.stack([on_marks(c, grid) for c in base])
        target, n_base, _, _ = efficiency_ratio(grid, b, b)
        note = (
            f"\n{baseline}'s mean first reaches its own {MARKS[-1] // 1000}k mean ({target:.0f}) "
            f"at {n_base:,.0f} real steps (a grid of {grid[1] - grid[0]:.0f}-step points).\n"
        )
    return markdown_table(header, rows) + note


def ratio_cell(grid: np.ndarray, base: list[EvalCurve], cs: list[EvalCurve]) -> str:
    """The baseline's steps to its own final mean over the method's (:func:`efficiency_ratio`),
    with a 95% bootstrap interval (both methods' seeds resampled, seed :data:`BOOT_SEED`) only
    where both have :data:`MIN_SEEDS_FOR_CI` seeds."""
    b = np.stack([on_marks(c, grid) for c in base])
    o = np.stack([on_marks(c, grid) for c in cs])
    _, _, n_other, r = efficiency_ratio(grid, b, o)
    if not np.isfinite(n_other):
        return "not reached"
    interval = efficiency_interval(grid, b, o)
    if interval is None:
        return f"{r:.2f}"
    return f"{r:.2f} [{interval[0]:.2f}, {interval[1]:.2f}] (95% bootstrap, seed {BOOT_SEED})"


COMPARED_WITH = ("ppo", "sb3-ppo", "sb3-sac")
"""The methods every other method is compared with, where they have runs."""


def comparison_table(curves: list[EvalCurve], task: str, mark: int = MARKS[-1]) -> str:
    """Markdown: each method of ``task`` against each peer of :data:`COMPARED_WITH` at ``mark``: the
    probability that a seed of the method beats a seed of the peer (rliable; its CI from 5
    seeds each) and the exact two-sided permutation p of equal means over seeds."""
    groups = by_label(curves, task)
    at = np.array([float(mark)])
    scores = {k: np.array([on_marks(c, at)[0] for c in cs]) for k, cs in groups.items()}
    header = ["method", "peer", "seeds (method/peer)", f"mean @ {mark // 1000}k (method/peer)"]
    header += ["P(method > peer)", "permutation p (exact, two-sided)"]
    rows = []
    for label, a in scores.items():
        for peer in COMPARED_WITH:
            if peer == label or peer not in scores:
                continue
            if label in COMPARED_WITH and COMPARED_WITH.index(peer) < COMPARED_WITH.index(label):
                continue  # two peers once
            b = scores[peer]
            if not (np.isfinite(a).any() and np.isfinite(b).any()):
                continue
            c = compare(a, b)
            means = f"{np.nanmean(a):.0f} / {np.nanmean(b):.0f}"
            names = [markdown_text(label), markdown_text(peer)]
            rows.append([*names, f"{c.n_a}/{c.n_b}", means, c.improve_cell(), c.p_cell()])
    return markdown_table(header, rows)


NORMALISERS = ("SAC", "MBPO")
"""Published rows that scale scores for the aggregate: score / the row's mean at the mark."""


def normalised_scores(
    curves: list[EvalCurve], tasks: list[str], by: str, mark: int = MARKS[-1]
) -> dict[str, np.ndarray]:
    """Per method with runs on every task, its scores at ``mark`` divided by the published
    ``by`` row's mean there: an array seeds x tasks (the seeds every task has, in order)."""
    at = np.array([float(mark)])
    ref = {t: PUBLISHED[f"{by} (published)"][t][mark] for t in tasks}
    out = {}
    labels = set.intersection(*(set(by_label(curves, t)) for t in tasks)) if tasks else set()
    for label in sorted(labels):
        per_task = []
        for t in tasks:
            cs = sorted(by_label(curves, t)[label], key=lambda c: c.seed)
            per_task.append([on_marks(c, at)[0] / ref[t] for c in cs])
        n = min(len(v) for v in per_task)
        m = np.array([v[:n] for v in per_task]).T
        if np.isfinite(m).all():
            out[label] = m
    return out


def aggregate_table(curves: list[EvalCurve], tasks: list[str], mark: int = MARKS[-1]) -> str:
    """Markdown: per method, the IQM over every run of every task of the score at ``mark``
    normalised by each of :data:`NORMALISERS`, with its named interval."""
    header = ["method", "seeds x tasks"]
    header += [f"IQM of score / published {by} @ {mark // 1000}k" for by in NORMALISERS]
    header.append("interval of the IQM columns")
    per = {by: normalised_scores(curves, tasks, by, mark) for by in NORMALISERS}
    rows = []
    for label, m in per[NORMALISERS[0]].items():
        bands = [aggregate_iqm(per[by][label]) for by in NORMALISERS]
        shape = f"{m.shape[0]} x {m.shape[1]}"
        rows.append(
            [markdown_text(label), shape, *(b.cell(".2f") for b in bands), bands[0].statistic]
        )
    return markdown_table(header, rows)


def plot_profile(curves: list[EvalCurve], tasks: list[str], out: str | Path) -> Path:
    """rliable's performance profile (the share of runs whose score / published MBPO at 100k
    exceeds tau), with its stratified bootstrap band from 5 seeds per task."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from rliable import library as rly
    from rliable import plot_utils

    scores = normalised_scores(curves, tasks, "MBPO")
    taus = np.linspace(0.0, 1.5, 61)
    profiles = {k: rly.score_distributions(v, taus) for k, v in scores.items()}
    cis = None
    if scores and min(v.shape[0] for v in scores.values()) >= MIN_SEEDS_FOR_CI:
        cis = profile_intervals(scores, taus)
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    colors = {k: f"C{i}" for i, k in enumerate(scores)}
    plot_utils.plot_performance_profiles(
        profiles, taus, performance_profile_cis=cis, colors=colors, ax=ax,
        xlabel=r"score / published MBPO at 100k ($\tau$)",
        ylabel=r"fraction of runs with score $> \tau$",
    )  # fmt: skip
    n = {v.shape[0] for v in scores.values()}
    band = "95% stratified bootstrap band" if cis else "no band below 5 seeds per task"
    ax.set_title(f"{', '.join(tasks)}: {'/'.join(map(str, sorted(n)))} seeds per task ({band})",
                 fontsize=9)  # fmt: skip
    ax.legend(handles=[plt.Line2D([], [], color=c, label=k) for k, c in colors.items()],
              fontsize=7)  # fmt: skip
    return save_figure(fig, out, dpi=120)


def plot_standard(
    curves: list[EvalCurve], task: str, out: str | Path, published: bool = True
) -> Path:
    """Evaluation return vs real steps of every method on ``task``: each seed a thin line, the
    mean bold (with a 95% bootstrap band from 5 seeds), with ``published`` the published rows
    as markers."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    grid = np.linspace(5_000, MARKS[-1], 20)
    mine = [c for c in curves if c.task == task]
    for i, (label, cs) in enumerate(by_label(curves, task).items()):
        vals = np.stack([on_marks(c, grid) for c in cs])
        plot_seeds(ax, grid, vals, f"C{i}", f"{label} (n={len(cs)})")
    for j, (method, tasks) in enumerate(PUBLISHED.items() if published else ()):
        if task in tasks:
            xs = sorted(tasks[task])
            ax.plot(xs, [tasks[task][x] for x in xs], "k" + "s^vD"[j % 4], ls="", label=method)
    horizons = sorted({c.horizon for c in mine}, key=by_number)
    episodes = sorted({c.eval_episodes for c in mine}, key=by_number)
    finish_axes(
        ax,
        f"{task} ({' / '.join(map(str, horizons))}-step episodes; thin: seeds, bold: mean)",
        f"evaluation return ({' / '.join(map(str, episodes))} episodes, mean action)",
    )
    return save_figure(fig, out, dpi=120)


def report_standard(paths: list[str | Path], out_dir: str | Path) -> list[Path]:
    """``<Task>.md`` and ``<Task>.png`` per task in ``out_dir`` (``<Task>-h<H>.md`` per horizon
    H where a task has runs at several: no table pools or compares runs of two horizons), and
    across the tasks' runs at the published rows' horizon ``aggregate.md`` and ``profile.png``;
    returns the files written (none, and no folder made, where no run has an evaluation)."""
    found = load_eval_curves(paths)
    horizons = sorted({c.horizon for c in found}, key=by_number)
    curves, notes = [], []
    for h in horizons:  # pooled per horizon: a label's seeds and settings within one horizon
        got, said = pooled([c for c in found if c.horizon == h])
        curves += got
        notes += [f"{n} ({h}-step)" for n in said]
    if not curves:
        return []
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    for note in notes:
        log.warning("note: %s", note)
    for task in sorted({c.task for c in curves}):
        at = [h for h in horizons if any(c.task == task and c.horizon == h for c in curves)]
        for h in at:
            mine = [c for c in curves if c.task == task and c.horizon == h]
            name = task if len(at) == 1 else f"{task}-h{h}"
            said = [n for n in notes if n.startswith(f"{task} ") and f"({h}-step)" in n]
            written += write_task_report(mine, task, h, out_dir / name, said)
    standard = [c for c in curves if c.horizon == PUBLISHED_HORIZON]
    tasks = sorted({c.task for c in standard})
    known = [t for t in tasks if all(t in PUBLISHED[f"{b} (published)"] for b in NORMALISERS)]
    several = [m for m in normalised_scores(standard, known, "MBPO").values() if len(m) > 1]
    if len(known) > 1 and several:  # a screen of one seed per task has nothing to aggregate
        md = out_dir / "aggregate.md"
        md.write_text(
            f"# Across {', '.join(known)} at {PUBLISHED_HORIZON}-step episodes: score / "
            f"published rows at {MARKS[-1] // 1000}k\n\n{aggregate_table(standard, known)}\n"
            f"{AGGREGATE_NOTE}\n"
        )
        written += [md, plot_profile(standard, known, out_dir / "profile.png")]
    return written


def write_task_report(
    curves: list[EvalCurve], task: str, horizon, stem: Path, notes: list[str]
) -> list[Path]:
    """``stem.md`` and ``stem.png`` for ``task``'s runs of one horizon: the table, the notes of
    what was kept apart, the published rows only at :data:`PUBLISHED_HORIZON`, the comparisons,
    the figure."""
    published = horizon == PUBLISHED_HORIZON
    rows = "".join(f"Note: {n}.\n" for n in notes) + (
        f"Published rows: {PUBLISHED_SOURCE}.\n"
        if published
        else f"No published rows: they are at {PUBLISHED_HORIZON}-step episodes, these runs at "
        f"{horizon}.\n"
    )
    md = stem.with_suffix(".md")
    md.write_text(
        f"# {task}, {horizon}-step episodes: evaluation return, ours and the peers'\n\n"
        f"{standard_table(curves, task, published=published)}\n{rows}\n"
        f"## Against the peers at {MARKS[-1] // 1000}k\n\n{comparison_table(curves, task)}\n"
        f"{COMPARISON_NOTE}\n"
    )
    return [md, plot_standard(curves, task, stem.with_suffix(".png"), published)]


COMPARISON_NOTE = (
    "P(method > peer) is rliable's probability of improvement: the chance that a seed of the "
    "method scores above a seed of the peer (ties count half), its 95% stratified bootstrap CI "
    f"from {MIN_SEEDS_FOR_CI} seeds each (seed {BOOT_SEED}). The permutation p splits the "
    "pooled seeds every possible way (SciPy's exact test): with 3 seeds against 3 it cannot "
    "fall below 0.10, so no difference between two 3-seed groups is shown at the 5% level."
)
AGGREGATE_NOTE = (
    "Each run's evaluation return at 100k divided by the published row's mean at 100k on its "
    "task (SAC: 8 seeds; MBPO: the middle curve, see the task tables), then the IQM over all "
    "runs of all tasks (rliable). `profile.png`: the share of runs whose score / MBPO exceeds tau."
)
