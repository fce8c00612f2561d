"""Issue 50's first confirmation's goals (``plan.yaml``), read one by one on its runs: our PPO
on its long-episode base against SB3 PPO. Prints the table and writes ``goals.md`` beside
this file:

    python results/beyond/base/confirm/goals.py

A task is read only where both methods have every planned seed at 100k; a goal over the tasks
("on every task") is met where every task meets it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml

from mbpge.reporting.evaluations import by_label, load_eval_curves, on_marks
from mbpge.reporting.statistics import compare, seed_band
from mbpge.reporting.tables import markdown_table

HERE = Path(__file__).resolve().parent


def at(curves, mark: int) -> np.ndarray:
    return np.array([on_marks(c, np.array([float(mark)]))[0] for c in curves])


def rows_of(plan: dict, groups: dict) -> list[list[str]]:
    n, rows = len(plan["seeds"]), []
    verdicts: dict[str, list[bool | None]] = {"level": [], "cost": []}
    for task in plan["tasks"]:
        ours, peer = groups[task].get("ppo", []), groups[task].get("sb3-ppo", [])
        a, b = at(ours, 100_000), at(peer, 100_000)
        full = int(np.isfinite(a).sum()) == n and int(np.isfinite(b).sum()) == n
        ia, ib = seed_band(a, "IQM"), seed_band(b, "IQM")
        verdicts["level"].append(ia.point >= ib.point if full else None)
        c = compare(a, b) if full else None
        detail = f"P(ppo > sb3-ppo) {c.improve_cell()}, permutation p {c.p_cell()}" if c else ""
        gap = f"{ia.point - ib.point:+.0f}"
        rows.append(["level (IQM at 100k)", task, ia.cell(), f">= {ib.cell()}",
                     word(verdicts["level"][-1]), gap, detail])  # fmt: skip
        cost = [np.mean([x.s_per_10k for x in cs]) if cs else np.nan for cs in (ours, peer)]
        verdicts["cost"].append(cost[0] <= cost[1] if full else None)
        rows.append(["cost (s per 10k real steps)", task, f"{cost[0]:.1f}", f"<= {cost[1]:.1f}",
                     word(verdicts["cost"][-1]), f"{cost[0] / cost[1]:.2f}", "ratio"])  # fmt: skip
    for goal, vs in verdicts.items():
        done = [v for v in vs if v is not None]
        whole = "not read" if len(done) < len(vs) else word(all(done))
        rows.append([goal, "all", "", "every task", f"{whole} ({sum(done)} of {len(vs)})", "", ""])
    return rows


def word(v: bool | None) -> str:
    return "not read" if v is None else ("met" if v else "not met")


def main() -> None:
    plan = yaml.safe_load((HERE / "plan.yaml").read_text())
    curves = load_eval_curves([HERE / plan["runs"]])
    groups = {task: by_label(curves, task) for task in plan["tasks"]}
    head = ["goal", "task", "ppo", "target (sb3-ppo)", "reading", "distance", "test"]
    lines = [
        "# Issue 50's base confirmation: the goals (`goals.py`)",
        "",
        "IQM over the 5 seeds with rliable's 95% stratified bootstrap CI (2000 resamples, seed"
        " 0); the distance is our PPO's IQM minus SB3 PPO's (the cost: a ratio). The test column"
        " gives rliable's probability of improvement with its CI and SciPy's exact permutation p"
        " (252 splits); it decides no goal.",
        "",
        markdown_table(head, rows_of(plan, groups)),
        "",
    ]
    (HERE / "goals.md").write_text("\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
