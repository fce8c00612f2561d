"""The standard benchmark's report (issue 31): every run, ours and the peers', scored the same
way, by its periodic evaluation (``evaluations.csv``: the mean action, 10 episodes on a separate
env, every 5k real steps), with published reference rows beside them.

Per task a table (evaluation return at 25k/50k/75k/100k real steps, mean [95% percentile
bootstrap CI] over seeds; the real steps SB3 PPO needs to reach its own 100k return divided by
the method's; wall-clock seconds per 10k real steps, evaluations excluded) and a figure.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from mbpge.algorithms import ALGORITHMS
from mbpge.config import ConfigError, config_from_dict
from mbpge.experiments.loading import run_folders
from mbpge.experiments.plots import save_figure
from mbpge.experiments.runs import ALGO_VARIANTS
from mbpge.experiments.statistics import bootstrap, bootstrap_band, efficiency_ratio
from mbpge.experiments.tables import markdown_table

log = logging.getLogger("mbpge")
MARKS = (25_000, 50_000, 75_000, 100_000)

PUBLISHED_SOURCE = (
    "4kubo/erl_lib, results/main/gym/{mbpo,sac,esvg}/<Task>.csv at commit 6d23b5b6 (the "
    "DHMBPO paper's Figure 2 and Table 1; Gymnasium v4, 1000-step episodes, test returns), not "
    "re-run here: per method and mark, the mean over the file's 'seed' rows at the logged step "
    "nearest the mark (ties to the earlier). SAC and DHMBPO ('esvg') log 8 seeds every 10k "
    "steps; MBPO's files hold 5 curves evenly spaced around their middle one (a mean and "
    "bands, not 5 seeds), whose mean is that middle curve"
)
PUBLISHED_RUNS: dict[tuple[str, str, int], tuple[float, ...]] = {
    ("DHMBPO", "HalfCheetah", 50000): (
        10037.44,
        4648.02,
        11114.62,
        6970.98,
        4065.88,
        9874.85,
        9808.87,
        2330.15,
    ),
    ("DHMBPO", "HalfCheetah", 100000): (
        12017.95,
        9110.05,
        10146.99,
        11501.17,
        9962.54,
        12160.09,
        11721.66,
        2406.54,
    ),
    ("DHMBPO", "Hopper", 50000): (
        3584.34,
        3242.33,
        3508.4,
        3565.04,
        3685.04,
        3306.34,
        3371.64,
        3494.15,
    ),
    ("DHMBPO", "Hopper", 100000): (
        3650.84,
        3400.16,
        3650.93,
        3766.44,
        2126.87,
        3573.3,
        3500.36,
        3522.63,
    ),
    ("DHMBPO", "Walker2d", 50000): (
        4278.15,
        5021.42,
        1165.48,
        5083.78,
        3992.86,
        6017.56,
        3916.25,
        4633.12,
    ),
    ("DHMBPO", "Walker2d", 100000): (
        5249.91,
        6953.45,
        8394.12,
        5527.97,
        6571.09,
        6284.68,
        7350.05,
        5323.95,
    ),
    ("MBPO", "HalfCheetah", 50000): (7962.94,),
    ("MBPO", "HalfCheetah", 100000): (9553.35,),
    ("MBPO", "Hopper", 50000): (571.55, 1136.79, 1702.04, 2267.28, 2832.53),
    ("MBPO", "Hopper", 100000): (2842.74, 3078.93, 3315.12, 3551.31, 3787.51),
    ("MBPO", "Walker2d", 50000): (835.66,),
    ("MBPO", "Walker2d", 100000): (3475.53,),
    ("SAC", "HalfCheetah", 50000): (
        6377.67,
        5451.65,
        5187.15,
        5985.13,
        6059.89,
        5234.92,
        6471.64,
        5092.16,
    ),
    ("SAC", "HalfCheetah", 100000): (
        7598.6,
        6617.96,
        6529.88,
        7350.05,
        8080.53,
        6609.49,
        7156.54,
        6369.31,
    ),
    ("SAC", "Hopper", 50000): (811.42, 769.3, 2027.93, 172.05, 399.38, 2742.68, 933.52, 1145.95),
    ("SAC", "Hopper", 100000): (
        3073.9,
        2843.35,
        2466.85,
        764.26,
        2847.68,
        3075.84,
        3191.06,
        3074.61,
    ),
    ("SAC", "Walker2d", 50000): (2119.71, 367.91, 302.32, 336.8, 1943.57, 2627.61, 233.23, 118.11),
    ("SAC", "Walker2d", 100000): (540.82, 13.0, 356.99, 228.61, 3622.12, 995.17, 800.33, 1802.19),
}
"""The published rows' values, transcribed by hand from :data:`PUBLISHED_SOURCE` (rounded to
0.01): per (method, task, real steps), the value of each 'seed' row. Where a MBPO file's middle
curve was not read, the mean of its two curves around it (the curves are evenly spaced)."""

PUBLISHED: dict[str, dict[str, dict[int, float]]] = {}
for (_method, _task, _steps), _values in PUBLISHED_RUNS.items():
    PUBLISHED.setdefault(f"{_method} (published)", {}).setdefault(_task, {})[_steps] = float(
        np.mean(_values)
    )
"""Published rows, not re-run: method -> task -> real steps -> mean return."""


@dataclass
class EvalCurve:
    """One run's periodic evaluations: real steps and the mean evaluation return there."""

    folder: Path
    task: str
    label: str
    seed: int
    steps: np.ndarray
    returns: np.ndarray
    s_per_10k: float
    """Training wall-clock seconds per 10k real steps (evaluations excluded); NaN if unknown."""
    horizon: int | None = None
    eval_episodes: int | None = None
    settings: str = ""
    """The run's config (ours) or hyperparameters (the peers') as canonical JSON: runs pool
    only where it, the horizon and the evaluation episodes agree."""

    @property
    def pool_key(self) -> tuple:
        return (self.horizon, self.eval_episodes, self.settings)


def load_eval_curves(paths: list[str | Path]) -> list[EvalCurve]:
    """Every run folder with an ``evaluations.csv`` under ``paths`` (ours and the peers'); a
    folder that cannot be read (a damaged ``config.yaml``, a torn or non-numeric
    ``evaluations.csv``, a missing column) is skipped with a one-line warning naming it."""
    curves = []
    for f in run_folders(paths, "evaluations.csv"):
        try:
            curve = load_eval_curve(f)
        except (OSError, ValueError, KeyError, TypeError, csv.Error, yaml.YAMLError,
                ConfigError) as e:  # fmt: skip
            why = (str(e).splitlines() or [""])[0]
            log.warning("warning: skipped %s (%s: %s)", f, type(e).__name__, why)
            continue
        if curve is None:
            log.warning("warning: skipped %s (evaluations.csv has no rows yet)", f)
            continue
        curves.append(curve)
    return curves


def load_eval_curve(f: Path) -> EvalCurve | None:
    """The :class:`EvalCurve` of run folder ``f`` (None before its first evaluation); raises on
    a damaged file."""
    meta = yaml.safe_load((f / "config.yaml").read_text())
    if not isinstance(meta, dict):
        raise ValueError("config.yaml is not a run record")
    with open(f / "evaluations.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    if not rows:
        return None
    if any(None in r or None in r.values() for r in rows):
        raise ValueError("evaluations.csv has a row of another length (torn?)")
    steps = np.array([float(r["real_steps"]) for r in rows])
    rets = np.array([float(r["eval_return_mean"]) for r in rows])
    if not (np.isfinite(steps).all() and np.isfinite(rets).all()):
        raise ValueError("evaluations.csv holds a value that is not a finite number")
    return EvalCurve(
        f,
        str(meta["task"]),
        str(meta.get("label", meta["algo"])),
        int(meta["seed"]),
        steps,
        rets,
        _seconds_per_10k(f),
        horizon=meta.get("horizon"),
        eval_episodes=meta.get("eval_episodes"),
        settings=json.dumps(settings_of(meta), sort_keys=True, default=str),
    )


def settings_of(meta: dict) -> object:
    """What a run trained with: our config read back through its dataclass (a record from
    before a key existed gets the key's default, as ``--resume`` reads it), or the peers'
    hyperparameters."""
    if "hyperparameters" in meta or meta.get("algo") not in ALGO_VARIANTS or "config" not in meta:
        return meta.get("hyperparameters", meta.get("config"))
    cls = ALGORITHMS[ALGO_VARIANTS[meta["algo"]][0]]
    return dataclasses.asdict(config_from_dict(cls.config_cls, meta["config"]))


def _seconds_per_10k(folder: Path) -> float:
    """From the last row of ``progress.csv``; NaN where it is missing or unreadable."""
    try:
        with open(folder / "progress.csv", newline="") as fh:
            rows = list(csv.DictReader(fh))
        return float(rows[-1]["wall_s"]) / float(rows[-1]["real_steps"]) * 1e4
    except (OSError, IndexError, KeyError, TypeError, ValueError, ZeroDivisionError, csv.Error):
        return float("nan")


def pooled(curves: list[EvalCurve]) -> tuple[list[EvalCurve], list[str]]:
    """The curves relabelled so that one label pools only comparable runs (the same horizon,
    evaluation episodes and settings), each seed once; and notes saying what was kept apart."""
    notes: list[str] = []
    groups: dict[tuple[str, str], dict[tuple, list[EvalCurve]]] = {}
    for c in curves:
        groups.setdefault((c.task, c.label), {}).setdefault(c.pool_key, []).append(c)
    out: list[EvalCurve] = []
    for (task, label), kinds in sorted(groups.items()):
        for i, (key, cs) in enumerate(sorted(kinds.items(), key=lambda kv: -len(kv[1]))):
            name = label if len(kinds) == 1 else f"{label} ({describe_key(key, kinds, i)})"
            seen: dict[int, EvalCurve] = {}
            for c in cs:
                if c.seed in seen:
                    notes.append(f"{task} {name}: seed {c.seed} twice ({seen[c.seed].folder} "
                                 f"and {c.folder}); the second left out")  # fmt: skip
                    continue
                seen[c.seed] = c
                out.append(dataclasses.replace(c, label=name))
        if len(kinds) > 1:
            notes.append(
                f"{task} {label}: runs of {len(kinds)} different settings (horizon, evaluation "
                "episodes or config) are reported apart"
            )
    return out, notes


def describe_key(key: tuple, kinds: dict[tuple, list[EvalCurve]], i: int) -> str:
    """What tells this group of one label from the others: horizon, episodes, or a number."""
    horizon, episodes, _ = key
    if len({k[0] for k in kinds}) > 1:
        return f"horizon {horizon}"
    if len({k[1] for k in kinds}) > 1:
        return f"{episodes} eval episodes"
    return f"settings {i + 1}"


def on_marks(curve: EvalCurve, marks: np.ndarray) -> np.ndarray:
    """The evaluation return at each mark, interpolated between the evaluations around it
    (ours evaluate at the first iteration's end past a multiple of 5k, the peers at it); NaN
    past the run's last evaluation."""
    x = np.concatenate([[0.0], curve.steps]) if curve.steps[0] > 0 else curve.steps
    y = np.concatenate([[curve.returns[0]], curve.returns]) if curve.steps[0] > 0 else curve.returns
    v = np.interp(marks, x, y)
    v[marks > curve.steps[-1]] = np.nan
    return v


def by_label(curves: list[EvalCurve], task: str) -> dict[str, list[EvalCurve]]:
    out: dict[str, list[EvalCurve]] = {}
    for c in curves:
        if c.task == task:
            out.setdefault(c.label, []).append(c)
    return dict(sorted(out.items()))


def standard_table(curves: list[EvalCurve], task: str, baseline: str = "sb3-ppo") -> str:
    """Markdown: per method of ``task``, the evaluation return at :data:`MARKS`, the steps
    ratio against ``baseline`` at 100k and the seconds per 10k real steps; then the published
    rows."""
    marks = np.array(MARKS, dtype=float)
    grid = np.linspace(0.0, MARKS[-1], 401)
    groups = by_label(curves, task)
    header = ["method", "seeds", *(f"eval return @ {m // 1000}k" for m in MARKS)]
    header += [f"{baseline} steps to its 100k return / method's [95% CI]", "s per 10k real steps"]
    rows = []
    base = groups.get(baseline)
    for label, cs in groups.items():
        vals = np.stack([on_marks(c, marks) for c in cs])
        mean, lo, hi = bootstrap_band(vals)
        cells = [
            f"{m:.0f} [{a:.0f}, {b:.0f}]" if np.isfinite(m) else "n/a"
            for m, a, b in zip(mean, lo, hi, strict=True)
        ]
        ratio = "-"
        if base and label != baseline and all(c.steps[-1] >= MARKS[-1] for c in cs + base):
            b = np.stack([on_marks(c, grid) for c in base])
            o = np.stack([on_marks(c, grid) for c in cs])
            _, _, n_other, r = efficiency_ratio(grid, b, o)
            boots = bootstrap(
                lambda bb, oo: efficiency_ratio(grid, bb, oo)[3],
                [b, o],
                2000,
                np.random.default_rng(0),
            )
            lo_r, hi_r = np.percentile(boots, [2.5, 97.5])
            ratio = f"{r:.2f} [{lo_r:.2f}, {hi_r:.2f}]" if np.isfinite(n_other) else "not reached"
        wall = np.nanmean([c.s_per_10k for c in cs])
        rows.append([label, str(len(cs)), *cells, ratio, f"{wall:.0f}"])
    for method, tasks in PUBLISHED.items():
        if task in tasks:
            cells = [f"{tasks[task][m]:.0f}" if m in tasks[task] else "" for m in MARKS]
            rows.append([method, "", *cells, "", ""])
    return markdown_table(header, rows)


def plot_standard(curves: list[EvalCurve], task: str, out: str | Path) -> Path:
    """Evaluation return vs real steps of every method on ``task`` (mean, 95% bootstrap band),
    the published rows as markers."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    grid = np.linspace(5_000, MARKS[-1], 20)
    mine = [c for c in curves if c.task == task]
    for i, (label, cs) in enumerate(by_label(curves, task).items()):
        mean, lo, hi = bootstrap_band(np.stack([on_marks(c, grid) for c in cs]))
        ax.plot(grid, mean, color=f"C{i}", label=f"{label} (n={len(cs)})")
        ax.fill_between(grid, lo, hi, color=f"C{i}", alpha=0.2)
    for j, (method, tasks) in enumerate(PUBLISHED.items()):
        if task in tasks:
            xs = sorted(tasks[task])
            ax.plot(xs, [tasks[task][x] for x in xs], "k" + "s^vD"[j % 4], ls="", label=method)
    horizons = sorted({c.horizon for c in mine}, key=str)
    episodes = sorted({c.eval_episodes for c in mine}, key=str)
    ax.set(
        title=f"{task} ({' / '.join(map(str, horizons))}-step episodes)",
        xlabel="real environment steps",
        ylabel=f"evaluation return ({' / '.join(map(str, episodes))} episodes, mean action)",
    )
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return save_figure(fig, out, dpi=120)


def report_standard(paths: list[str | Path], out_dir: str | Path) -> list[Path]:
    """``<Task>.md`` and ``<Task>.png`` per task in ``out_dir``; returns the files written
    (none, and no folder made, where no run has an evaluation)."""
    curves, notes = pooled(load_eval_curves(paths))
    if not curves:
        return []
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    for note in notes:
        log.warning("note: %s", note)
    for task in sorted({c.task for c in curves}):
        md = out_dir / f"{task}.md"
        apart = "".join(f"Note: {n}.\n" for n in notes if n.startswith(f"{task} "))
        md.write_text(
            f"# {task}: the standard benchmark\n\n{standard_table(curves, task)}\n"
            f"{apart}Published rows: {PUBLISHED_SOURCE}.\n"
        )
        written += [md, plot_standard(curves, task, out_dir / f"{task}.png")]
    return written
