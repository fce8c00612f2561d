"""How eq. 16 behaves on HalfCheetah, from committed progress.csv files: per run group, the mean
over seeds of the iterations, the share of iterations whose ratio is 0, the mean ratio, the
mean n_fict, and the mean |change of n_fict| between iterations. Writes eq16_stats.md.

    python benchmarks/eq16_stats.py
"""

import csv
import glob
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1] / "results"
GROUPS = {
    "MBPGE (Figure 1)": "paper/figure1/runs/HalfCheetah/mbpge/seed*",
    "MBPGE-Det (Figure 1)": "paper/figure1/runs/HalfCheetah/mbpge-det/seed*",
    "ratio_scale": "beyond/screen_switches/runs/HalfCheetah/mbpge-rs/seed*",
    "mbpge-plus": "beyond/mbpge_plus/runs/HalfCheetah/mbpge-plus/seed*",
}


def stats(folder: str) -> list[float]:
    rows = list(csv.DictReader(open(Path(folder) / "progress.csv")))
    ratio = np.array([float(r["return_ratio"]) for r in rows])
    n_fict = np.array([float(r["n_fict_k"]) for r in rows])
    return [
        len(rows),
        np.mean(ratio == 0),
        ratio.mean(),
        n_fict.mean(),
        np.abs(np.diff(n_fict)).mean(),
    ]


lines = [
    "| runs (HalfCheetah) | seeds | iterations | share with ratio 0 | mean ratio | mean n_fict "
    "| mean abs. change of n_fict |",
    "|---|---|---|---|---|---|---|",
]
for name, pattern in GROUPS.items():
    folders = sorted(glob.glob(str(ROOT / pattern)))
    it, zero, ratio, nf, dnf = np.mean([stats(f) for f in folders], axis=0)
    lines.append(
        f"| {name} | {len(folders)} | {it:.0f} | {zero:.0%} | {ratio:.2f} | {nf:.1f} | {dnf:.1f} |"
    )
(ROOT / "beyond/screen_switches/eq16_stats.md").write_text("\n".join(lines) + "\n")
print("\n".join(lines))
