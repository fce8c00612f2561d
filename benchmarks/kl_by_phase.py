"""KL per PPO update by phase of a Hopper run, and what the return does after the largest ones.

Reads committed ``progress.csv`` files (``approx_kl``: the KL of one iteration's update on its
own batch, ``return_real_mean``: that iteration's real episodes) and prints a markdown table:
per run and 100k span, the iterations, the median KL, how many updates have KL > 0.5, and the
mean change of the real return from the 3 iterations before such an update to the 3 after it.
A second table gives per span the median policy std and the median of KL x std^2. For a
Gaussian policy whose mean moves by d (std s, per dimension) the KL is ~d^2 / (2 s^2), so where
KL x std^2 holds still while the KL grows, the updates grow because the policy narrows, not
because its mean moves further.

    python benchmarks/kl_by_phase.py > results/beyond/mbpge_plus_fm4_cap14/kl_by_phase.md
"""

import csv
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1] / "results"
RUNS = [
    *sorted((ROOT / "paper/hopper400k/runs/Hopper").glob("*/seed*")),
    *sorted((ROOT / "beyond/mbpge_plus_fm4_cap14/hopper400k/Hopper").glob("*/seed*")),
]
SPANS = [(0, 100_000), (100_000, 200_000), (200_000, 300_000), (300_000, 400_001)]
BIG = 0.5


def columns(folder: Path) -> dict[str, np.ndarray]:
    with open(folder / "progress.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    keys = ("real_steps", "approx_kl", "return_real_mean", "policy_std")
    return {k: np.array([float(r[k]) for r in rows]) for k in keys}


def span_cell(c: dict[str, np.ndarray], lo: int, hi: int) -> str:
    inside = (c["real_steps"] >= lo) & (c["real_steps"] < hi)
    if not inside.any():
        return "not reached"
    ret = c["return_real_mean"]
    big = [i for i in np.flatnonzero(inside & (c["approx_kl"] > BIG)) if 3 <= i < len(ret) - 3]
    change = [ret[i + 1 : i + 4].mean() - ret[i - 3 : i].mean() for i in big]
    after = f"{np.mean(change):+.0f}" if change else "n/a"
    median = np.median(c["approx_kl"][inside])
    return f"{inside.sum()} / {median:.3f} / {len(big)} / {after}"


def narrowing_cell(c: dict[str, np.ndarray], lo: int, hi: int) -> str:
    inside = (c["real_steps"] >= lo) & (c["real_steps"] < hi)
    if not inside.any():
        return "not reached"
    std, kl = c["policy_std"][inside], c["approx_kl"][inside]
    return f"{np.median(std):.2f} / {np.median(kl * std**2):.4f}"


def table(cell, spans: list[str]) -> None:
    print("| run | " + " | ".join(spans) + " |")
    print("|---" * (len(SPANS) + 1) + "|")
    for folder in RUNS:
        c = columns(folder)
        name = f"{folder.parent.name} {folder.name} (to {c['real_steps'][-1] / 1000:.0f}k)"
        print(f"| {name} | " + " | ".join(cell(c, lo, hi) for lo, hi in SPANS) + " |")


def main() -> None:
    print(f"KL > {BIG}: updates per span. Cell: iterations / median KL / updates with KL > {BIG} /")
    print("mean real-return change from the 3 iterations before to the 3 after them.\n")
    spans = [f"{lo // 1000}-{min(hi, 400_000) // 1000}k" for lo, hi in SPANS]
    table(span_cell, spans)
    print("\nCell: median policy std / median KL x std^2 of the span's updates.\n")
    table(narrowing_cell, spans)


if __name__ == "__main__":
    main()
