"""Issue 50's form confirmation's goals (``plan.yaml``), read one by one: mbpge-plus-wide on its
runs here, SB3 SAC's returns from issue 39's committed runs (seeds 20-24) and its cost from this
plan's seed-20 runs, our PPO from the base confirmation. Prints the table and writes
``goals.md`` beside this file:

    python results/beyond/imagined_batch/confirm/goals.py

A task is read only where every planned seed has reached the mark; a goal over the tasks is
met where every task meets it (the step goal: over all runs of the three tasks).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml

from mbpge.reporting.evaluations import by_label, load_eval_curves, on_marks
from mbpge.reporting.statistics import aggregate_iqm, compare, seed_band
from mbpge.reporting.tables import markdown_table

HERE = Path(__file__).resolve().parent
RESULTS = HERE.parents[2]
FORM = "mbpge-plus-wide"
SAC_RUNS = RESULTS / "beyond/model_use/confirm/runs"
PPO_RUNS = RESULTS / "beyond/base/confirm/runs"
MBPO = {"Hopper": 3315, "Walker2d": 3476, "HalfCheetah": 9553}  # published, at 100k
TARGETS = {
    "floor": {"Hopper": 2320, "Walker2d": 2430, "HalfCheetah": 6687},  # 0.7 x MBPO
    "moonshot": {"Hopper": 3399, "Walker2d": 6457, "HalfCheetah": 9878},  # DHMBPO
}


def at(curves, mark: int) -> np.ndarray:
    return np.array([on_marks(c, np.array([float(mark)]))[0] for c in curves])


def word(v: bool | None) -> str:
    return "not read" if v is None else ("met" if v else "not met")


def overall(vs: list[bool | None]) -> str:
    done = [v for v in vs if v is not None]
    if done and not all(done):
        return f"not met ({sum(done)} of {len(vs)})"
    return f"{'met' if len(done) == len(vs) else 'not read'} ({sum(done)} of {len(vs)})"


def rows_of(plan: dict) -> list[list[str]]:
    n, rows = len(plan["seeds"]), []
    ours = load_eval_curves([HERE / plan["runs"]])
    sac = [c for c in load_eval_curves([SAC_RUNS]) if c.label == "sb3-sac"]
    ppo = [c for c in load_eval_curves([PPO_RUNS]) if c.label == "ppo"]
    verdicts: dict[str, list] = {k: [] for k in ("floor", "moonshot", "over SB3 SAC",
                                                   "never below our PPO", "cost")}  # fmt: skip
    scores = []
    for task in plan["tasks"]:
        form = by_label(ours, task).get(FORM, [])
        a = at(form, 100_000)
        full = int(np.isfinite(a).sum()) == n
        band = seed_band(a, "IQM")
        scores.append(a / MBPO[task])
        for goal, targets in TARGETS.items():
            verdicts[goal].append(band.point >= targets[task] if full else None)
            gap = f"{band.point - targets[task]:+.0f}"
            rows.append([goal, task, band.cell(), f">= {targets[task]}",
                         word(verdicts[goal][-1]), gap])  # fmt: skip
        b = at(by_label(sac, task).get("sb3-sac", []), 100_000)
        c = compare(a, b) if full and np.isfinite(b).sum() == n else None
        ok = None if c is None else (c.p_improve >= 0.75 and c.lo > 0.5)
        verdicts["over SB3 SAC"].append(ok)
        test = f"p {c.p_cell()}" if c else ""
        rows.append(["over SB3 SAC", task, c.improve_cell() if c else "n/a",
                     ">= 0.75, CI above 0.5", word(ok), test])  # fmt: skip
        base = by_label(ppo, task).get("ppo", [])
        for mark in plan["marks"]:
            x, y = seed_band(at(form, mark), "IQM"), seed_band(at(base, mark), "IQM")
            ok = x.point >= y.point if x.n == n and y.n == n else None
            verdicts["never below our PPO"].append(ok)
            rows.append([f"never below our PPO ({mark // 1000}k)", task, x.cell(),
                         f">= {y.cell()}", word(ok), f"{x.point - y.point:+.0f}"])  # fmt: skip
        mine = [c.s_per_10k for c in form if c.seed == 20]
        peer = [c.s_per_10k for c in by_label(ours, task).get("sb3-sac", []) if c.seed == 20]
        ok = mine[0] <= peer[0] if mine and peer else None
        verdicts["cost"].append(ok)
        rows.append(["cost (seed 20, s per 10k)", task, f"{mine[0]:.0f}" if mine else "n/a",
                     f"<= {peer[0]:.0f}" if peer else "n/a", word(ok),
                     f"{mine[0] / peer[0]:.2f}" if ok is not None else ""])  # fmt: skip
    for goal, vs in verdicts.items():
        rows.append([goal, "all", "", "every task", overall(vs), ""])
    if all(np.isfinite(s).sum() == n for s in scores):
        agg = aggregate_iqm(np.stack(scores, axis=1))  # runs x tasks
        rows.append(["step", "all", agg.cell(".2f"), ">= 0.5", word(agg.point >= 0.5), ""])
    else:
        rows.append(["step", "all", "", ">= 0.5", "not read", ""])
    return rows


def main() -> None:
    plan = yaml.safe_load((HERE / "plan.yaml").read_text())
    head = ["goal", "task", FORM, "target", "reading", "distance"]
    lines = ["# Issue 50's form confirmation: the goals (`goals.py`)", "",
             "IQM over the 5 seeds with rliable's 95% stratified bootstrap CI (2000 resamples, "
             "seed 0); SB3 SAC's returns are issue 39's committed runs, our PPO's the base "
             "confirmation's (unpaired); the cost compares the seed-20 runs of one `mbpge "
             "confirm` batch on Hopper and HalfCheetah; on Walker2d the form's seed 20 ran in the "
             "batch before SB3 SAC's (whose first try the session's end cut), on a CPU of the "
             "same kind (AMD EPYC, 2 cores, two runs at a time).", "",
             markdown_table(head, rows_of(plan)), ""]  # fmt: skip
    (HERE / "goals.md").write_text("\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
