"""How much an MBPGE run uses its model, and where its time goes (issue 39's diagnosis).

For each finished run folder (ours, with ``evaluations.csv``), up to ``--at`` real steps: the
evaluation return at 25k and at ``--at``; the policy updates; imagined steps per real step and
per update; the imagined trajectories that diverged or were cut per one used in an update; the
model refits; and the share of the iteration time spent collecting, fitting, imagining and
updating (the runs' own ``time_<phase>_s`` columns).

    python benchmarks/model_use.py RUN_FOLDERS... [--at 50000] [--out FILE.md]
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

import numpy as np
import yaml

from mbpge.hardware import describe
from mbpge.reporting.loading import policy_updates, run_folders
from mbpge.reporting.tables import markdown_table

PHASES = ("collect", "model_fit", "imagine", "update")


def read_csv(path: Path) -> dict[str, np.ndarray]:
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    cols: dict[str, np.ndarray] = {}
    for key in rows[0]:
        vals = []
        for r in rows:
            try:
                vals.append(float(r[key]))
            except (TypeError, ValueError):
                vals.append(np.nan)
        cols[key] = np.array(vals)
    return cols


def eval_at(evals: dict[str, np.ndarray], step: float) -> float:
    x, y = evals["real_steps"], evals["eval_return_mean"]
    return float(np.interp(step, x, y)) if x[-1] >= step else float("nan")


def row(folder: Path, at: float) -> list[str]:
    record = yaml.safe_load((folder / "config.yaml").read_text())
    p = read_csv(folder / "progress.csv")
    evals = read_csv(folder / "evaluations.csv")
    keep = p["real_steps"] <= at
    real = p["real_steps"][keep][-1]
    updates = int(policy_updates(p, record.get("config") or {})[keep].sum())
    cells = [record["task"], record.get("label", record["algo"]), str(record["seed"])]
    cells += [f"{eval_at(evals, 25_000):.0f}", f"{eval_at(evals, at):.0f}", str(updates)]
    if "fict_steps_iter" in p:
        imagined = p["total_steps"][keep][-1] - real
        used = np.nansum(p["n_fict_used"][keep])
        left = np.nansum(p["n_fict_diverged"][keep])  # diverged, or cut (dropped or truncated)
        refits = np.nansum(p["model_refit"][keep]) if "model_refit" in p else keep.sum()
        cells += [f"{imagined / real:.2f}", f"{imagined / updates:.0f}"]
        cells += [f"{left / used:.2f}" if used else "n/a", str(int(refits))]
    else:
        cells += ["-", "-", "-", "-"]
    none = np.zeros(len(keep))
    times = np.array([np.nansum(p.get(f"time_{k}_s", none)[keep]) for k in PHASES])
    share = times / times.sum() if times.sum() > 0 else times
    cells += [" / ".join(f"{100 * s:.0f}" for s in share)]
    cells.append(f"{p['wall_s'][keep][-1] / real * 1e4:.0f}")
    return cells


HEADER = ["task", "run", "seed", "eval @ 25k", "eval @ AT", "policy updates", "imagined / real"]
HEADER += ["imagined per update", "diverged or cut per trajectory used", "model refits"]
HEADER += ["time % collect / fit / imagine / update", "s per 10k real"]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("runs", nargs="+", help="run folders, or folders of them")
    p.add_argument("--at", type=float, default=50_000, help="read up to this many real steps")
    p.add_argument("--out", help="write the table to this markdown file too")
    a = p.parse_args(argv)
    folders = run_folders(a.runs, "evaluations.csv")
    rows = [row(f, a.at) for f in folders if (f / "summary.json").exists()]  # finished runs
    rows.sort(key=lambda r: (r[0], r[1], r[2]))
    header = [h.replace("AT", f"{a.at / 1000:g}k") for h in HEADER]
    text = f"Up to {a.at:,.0f} real steps; read on {describe()} from the runs' own logs.\n\n"
    text += markdown_table(header, rows)
    print(text)
    if a.out:
        Path(a.out).write_text(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
