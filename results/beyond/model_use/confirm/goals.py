"""Issue 39's goals read one by one on the confirmation's runs, as ``plan.yaml`` says to read
them (its targets are the published rows the plan names). Prints a table per goal and writes
``goals.md`` beside this file:

    python results/beyond/model_use/confirm/goals.py

A task's reading needs every planned seed of both sides at the mark; until then its row says
how many seeds each side has. A goal over the tasks ("on every task", "on 2 of 3") is read as
soon as the tasks read decide it: met once enough tasks meet it, not met once too few tasks are
left unread to reach the count.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml

from mbpge.reporting.evaluations import by_label, load_eval_curves, on_marks
from mbpge.reporting.statistics import compare, seed_band
from mbpge.reporting.tables import markdown_table

HERE = Path(__file__).resolve().parent
FORM = "mbpge-plus-branched"
TARGETS = {  # per task, the plan's goal readings (Hopper, Walker2d, HalfCheetah)
    "floor": {"Hopper": 2320, "Walker2d": 2430, "HalfCheetah": 6700},  # 0.7 x MBPO at 100k
    # CrossQ at 100k (2754 / 3253 / 7927; dojeon-ai/SimbaV2, results/baseline/crossq.csv,
    # 10 seeds), rounded down to 50, as the plan transcribed it
    "model-free level": {"Hopper": 2750, "Walker2d": 3250, "HalfCheetah": 7900},
    "moonshot": {"Hopper": 3399, "Walker2d": 6457, "HalfCheetah": 9878},  # DHMBPO at 100k
}
NEEDED = {"floor": 3, "model-free level": 2, "moonshot": 3}  # tasks of 3 that must meet it


def at(curves, mark: int) -> np.ndarray:
    return np.array([on_marks(c, np.array([float(mark)]))[0] for c in curves])


def reading(full: bool, ok: bool, seeds: str) -> str:
    """The goal's verdict where every planned seed is in, else how many seeds are."""
    return ("met" if ok else "not met") if full else f"not read ({seeds} seeds)"


def overall(verdicts: list[str], needed: int, unit: str = "tasks") -> str:
    """A goal over the tasks from its tasks' readings: decided once the tasks read settle it."""
    met = verdicts.count("met")
    unread = sum(v.startswith("not read") for v in verdicts)
    read = len(verdicts) - unread
    if met >= needed:
        return f"met ({met} of {len(verdicts)} {unit})"
    if met + unread < needed:
        return f"not met ({met} of {read} {unit} read meet it, {needed} needed)"
    return f"not read ({read} of {len(verdicts)} {unit})"


def signed(x: float, fmt: str = "+.0f") -> str:
    return f"{x:{fmt}}" if np.isfinite(x) else "-"


def level_rows(groups, plan) -> list[list[str]]:
    n = len(plan["seeds"])
    rows = []
    for goal, targets in TARGETS.items():
        verdicts = []
        for task, target in targets.items():
            band = seed_band(at(groups[task].get(FORM, []), 100_000), "IQM")
            verdicts.append(reading(band.n == n, band.point >= target, f"{band.n}/{n}"))
            rows.append([goal, task, band.cell(), str(target), verdicts[-1],
                         signed(band.point - target)])  # fmt: skip
        rows.append([goal, "all", "", f"{NEEDED[goal]} of 3 tasks", overall(verdicts,
                     NEEDED[goal]), ""])  # fmt: skip
    return rows


def peer_rows(groups, plan) -> list[list[str]]:
    n, rows = len(plan["seeds"]), []
    verdicts: dict[str, list[str]] = {"over SB3 SAC": [], "never below our PPO": [], "cost": []}
    for task in plan["tasks"]:
        form = groups[task].get(FORM, [])
        sac, ppo = groups[task].get("sb3-sac", []), groups[task].get("ppo", [])
        a, b = at(form, 100_000), at(sac, 100_000)
        na, nb = int(np.isfinite(a).sum()), int(np.isfinite(b).sum())
        c = compare(a, b) if min(na, nb) else None
        full = na == n and nb == n
        ok = full and c.p_improve >= 0.75 and c.lo > 0.5
        verdicts["over SB3 SAC"].append(reading(full, ok, f"{na} and {nb} of {n}"))
        rows.append(["over SB3 SAC", task, c.improve_cell() if c else "n/a",
                     ">= 0.75, CI above 0.5", verdicts["over SB3 SAC"][-1],
                     signed(c.p_improve - 0.75, "+.2f") if c else "-"])  # fmt: skip
        for mark in plan["marks"]:
            a, b = seed_band(at(form, mark), "IQM"), seed_band(at(ppo, mark), "IQM")
            full = a.n == n and b.n == n
            verdicts["never below our PPO"].append(
                reading(full, a.point >= b.point, f"{a.n} and {b.n} of {n}")
            )
            rows.append([f"never below our PPO ({mark // 1000}k)", task, a.cell(),
                         f">= {b.cell()}", verdicts["never below our PPO"][-1],
                         signed(a.point - b.point)])  # fmt: skip
        cost = [np.mean([x.s_per_10k for x in cs]) if cs else np.nan for cs in (form, sac)]
        full = len(form) == n and len(sac) == n and all(x.steps[-1] >= 100_000 for x in form + sac)
        verdicts["cost"].append(
            reading(full, cost[0] <= cost[1], f"{len(form)} and {len(sac)} of {n}")
        )
        bound, ratio = f"<= {signed(cost[1], '.0f')}", signed(cost[0] / cost[1], ".2f")
        rows.append(["cost (s per 10k real steps)", task, signed(cost[0], ".0f"), bound,
                     verdicts["cost"][-1], ratio])  # fmt: skip
    for goal, vs in verdicts.items():  # each of these goals asks for every task (and mark)
        one = "task-mark" if goal == "never below our PPO" else "task"
        rows.append([goal, "all", "", f"every {one}", overall(vs, len(vs), one + "s"), ""])
    return rows


def main() -> None:
    plan = yaml.safe_load((HERE / "plan.yaml").read_text())
    curves = load_eval_curves([HERE / plan["runs"]])
    groups = {task: by_label(curves, task) for task in plan["tasks"]}
    head = ["goal", "task", "mbpge-plus-branched", "target", "reading", "distance"]
    lines = [
        "# Issue 39's goals on the confirmation (`goals.py`)",
        "",
        "IQM over the seeds with its interval (rliable's stratified bootstrap CI from 5 seeds,"
        " the seed range below); a goal is read only where every planned seed has reached the"
        " mark ('A and B of 5': the seeds of the form and of its peer). The distance is the"
        " IQM minus the target (or our PPO's IQM; the cost a ratio).",
        "",
        markdown_table(head, level_rows(groups, plan) + peer_rows(groups, plan)),
        "",
    ]
    (HERE / "goals.md").write_text("\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
