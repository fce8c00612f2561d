"""`make run`: MBPGE on Hopper with a short budget, next to PPO on the same budget.

Writes run folders under ``runs/main/`` and a learning-curve PNG; prints where they are. A run
that already finished is not trained again (delete its folder to retrain).
"""

from __future__ import annotations

import argparse
import warnings

import torch

from mbpge.reporting.loading import find_runs
from mbpge.reporting.plots import plot_curves
from mbpge.reporting.tables import summary_table
from mbpge.running.spec import RunSpec
from mbpge.running.training import train_run


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--steps", type=int, default=25_000, help="real steps per run")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default="runs/main")
    args = p.parse_args(argv)
    warnings.filterwarnings("ignore", message=".*settotalmass.*")
    torch.set_num_threads(1)
    folders = []
    for algo in ("mbpge", "ppo"):
        print(f"training {algo} on Hopper for {args.steps} real steps (seed {args.seed})")
        folders.append(
            train_run(RunSpec(algo, "Hopper", seed=args.seed, steps=args.steps, out=args.out))
        )
    png = plot_curves(find_runs(folders), f"{args.out}/curves.png")
    print(summary_table(find_runs(folders), at=(args.steps // 2, args.steps)))
    for f in folders:
        print(f"results: {f}  (progress.csv, summary.json, checkpoints/latest.pt, tensorboard/)")
    print(f"learning curves: {png}")


if __name__ == "__main__":
    main()
