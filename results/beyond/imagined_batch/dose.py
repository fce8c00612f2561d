"""The imagined-batch screen's dose-response (README.md): per task and imagined batch S, the
evaluation return at 100k over the seeds, the mean gradient cosine of the last quarter and the
seconds per 10k real steps, beside our PPO on the base (``../base/``); writes ``dose.md`` and
``dose.png`` beside this file:

    python results/beyond/imagined_batch/dose.py
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from mbpge.reporting.evaluations import by_label, load_eval_curves, on_marks  # noqa: E402
from mbpge.reporting.loading import find_runs  # noqa: E402
from mbpge.reporting.tables import markdown_table  # noqa: E402

HERE = Path(__file__).resolve().parent
TASKS = ("HalfCheetah", "Hopper", "Walker2d")
DOSES = {"s4000": 4000, "s16000": 16000, "s64000": 64000}
BASE = "ppo-c-t1000-g0.995"  # our PPO on the long-episode base (../base/README.md)
OTHER = ("on-base", "s16000-ent", "s16000-h20")


def at_100k(curves) -> np.ndarray:
    return np.array([on_marks(c, np.array([100_000.0]))[0] for c in curves])


def cell(x: np.ndarray, f: str = ".0f") -> str:
    x = x[np.isfinite(x)]
    if not x.size:
        return "n/a"
    return f"{x.mean():{f}}" if x.size == 1 else f"{x.mean():{f}} [{x.min():{f}}, {x.max():{f}}]"


def last_quarter(run, column: str) -> float:
    x = run.col(column)
    x = x[len(x) * 3 // 4 :]
    x = x[np.isfinite(x)]
    return float(x.mean()) if x.size else float("nan")


def main() -> None:
    curves = load_eval_curves([HERE / "runs", HERE.parent / "base" / "runs"])
    logs = find_runs([HERE / "runs"])
    rows, points = [], {t: [] for t in TASKS}
    for task in TASKS:
        groups = by_label(curves, task)
        base = at_100k(groups.get(BASE, []))
        for label in [BASE, *DOSES, *OTHER]:
            got = at_100k(groups.get(label, []))
            runs = [r for r in logs if r.task == task and r.algo == label]
            cos = np.array([last_quarter(r, "grad_cosine") for r in runs])
            share = np.array([last_quarter(r, "fict_steps_iter") / max(
                last_quarter(r, "fict_steps_iter") + last_quarter(r, "real_steps_iter"), 1)
                for r in runs])  # fmt: skip
            cost = [c.s_per_10k for c in groups.get(label, [])]
            ratio = np.mean(got) / np.mean(base) if got.size and base.size else np.nan
            rows.append([task, label, str(got.size), cell(got), f"{ratio:.2f}",
                         cell(cos, ".3f") if runs else "-", cell(share * 100) if runs else "-",
                         f"{np.mean(cost):.0f}" if cost else "-"])  # fmt: skip
            if label in DOSES and got.size:
                points[task].append((DOSES[label], got, cos))
    head = ["task", "arm", "seeds", "return at 100k", "/ base PPO's mean"]
    head += ["grad cosine (last quarter)", "imagined % of update steps (last quarter)"]
    head += ["s per 10k real steps"]
    lines = ["# The imagined-batch screen's dose-response (`dose.py`)", "",
             "Mean [min-max] of the seeds (2 for the doses and the base's 3, 1 otherwise): a "
             "screen, no test. `/ base PPO's mean`: the arm's mean at 100k over our PPO's on the "
             "long-episode base (seeds 10-12).", "", markdown_table(head, rows), ""]  # fmt: skip
    (HERE / "dose.md").write_text("\n".join(lines))
    print("\n".join(lines))
    fig, axes = plt.subplots(2, 3, figsize=(11, 6), sharex=True)
    for j, task in enumerate(TASKS):
        for s, got, cos in points[task]:
            axes[0, j].scatter([s] * len(got), got, color="C0")
            axes[1, j].scatter([s] * len(cos), cos, color="C1")
        means = [(s, np.mean(g), np.nanmean(c)) for s, g, c in points[task]]
        if means:
            xs, ys, cs = zip(*means, strict=True)
            axes[0, j].plot(xs, ys, color="C0")
            axes[1, j].plot(xs, cs, color="C1")
        base = at_100k(by_label(curves, task).get(BASE, []))
        if base.size:
            axes[0, j].axhline(base.mean(), color="k", ls="--", lw=1, label="our PPO (base)")
            axes[0, j].legend(fontsize=7)
        axes[0, j].set_title(task)
        axes[1, j].set_xscale("log")
        axes[1, j].set_xticks(list(DOSES.values()), [f"{v // 1000}k" for v in DOSES.values()])
        axes[1, j].minorticks_off()
        axes[1, j].set_xlabel("imagined steps per update (S)")
    axes[0, 0].set_ylabel("evaluation return at 100k")
    axes[1, 0].set_ylabel("gradient cosine, last quarter")
    fig.suptitle("Imagined batch at a fixed gradient budget (points: seeds; line: mean)")
    fig.tight_layout()
    fig.savefig(HERE / "dose.png", dpi=110)


if __name__ == "__main__":
    main()
