"""Held-out accuracy, calibration and fit time of the dynamics model across its options.

Data: Hopper transitions from a PPO policy trained for ``--ppo-steps`` real steps (sampled with
its Gaussian noise, so the states are those a learning agent visits) plus random-policy episodes.
Every configuration is fitted from scratch on the same D with the same held-out trajectories
(every 10th), GL early stopping, at most ``--epochs`` epochs, one torch thread.

Compared: preset fast (4 x 200) vs paper (1000/900/800/700), absolute x position excluded from
the inputs or not, fp32 vs bf16 autocast; and for every fitted model both forms of the predictive
variance (eq. 15): 'per_dim' (the default) and 'isotropic' (eq. 15 as printed, the 'paper'
profile). The variance form changes only the predictive distribution, not the fit, so both are
scored on the same weights.

Run: python benchmarks/dynamics_quality.py [--ppo-steps 30000] [--steps 15000] [--epochs 20]
Writes results/beyond/dynamics_quality/dynamics_quality.md.
"""

from __future__ import annotations

import argparse
import time
import warnings
from pathlib import Path

import numpy as np
import torch

import mbpge
from benchlib import measured_on, write_report
from mbpge.collect import collect_real
from mbpge.data import TransitionDataset
from mbpge.models import DynamicsConfig, DynamicsModel
from mbpge.models.ensemble import VARIANCES

warnings.filterwarnings("ignore")


def make_dataset(task, ppo_steps: int, steps: int, seed: int) -> TransitionDataset:
    agent = mbpge.PPO(task, seed=seed).learn(ppo_steps)
    rng = np.random.default_rng(seed)
    trajs = collect_real(agent.env, agent.policy, rng, min_steps=int(steps * 0.8))
    trajs += collect_real(
        agent.env,
        mbpge.nets.GaussianPolicy(
            task.obs_dim,
            task.act_dim,
            generator=torch.Generator().manual_seed(seed),
            output_scale=0.01,
        ),
        rng,
        min_steps=int(steps * 0.2),
    )
    rng.shuffle(trajs)  # mix policies across the held-out split
    D = TransitionDataset()
    D.add(trajs, task.action_low, task.action_high)
    return D


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--ppo-steps", type=int, default=30_000)
    p.add_argument("--steps", type=int, default=15_000)
    p.add_argument("--epochs", type=int, default=20)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--out", type=Path, default=Path("results/beyond/dynamics_quality/dynamics_quality.md")
    )
    args = p.parse_args()
    torch.set_num_threads(1)
    stamp = measured_on()  # before any work: the load average is that of other processes
    task = mbpge.make_task("Hopper")
    D = make_dataset(task, args.ppo_steps, args.steps, args.seed)
    configs = [
        ("fast", True, False),
        ("fast", False, False),
        ("fast", True, True),
        ("paper", False, False),
        ("paper", False, True),
    ]
    lines = [
        "# Dynamics model on Hopper: held-out accuracy and calibration",
        "",
        f"Command: `python benchmarks/dynamics_quality.py --ppo-steps {args.ppo_steps} "
        f"--steps {args.steps} --epochs {args.epochs}`  ",
        f"D: {len(D)} real transitions in {D.n_trajectories} trajectories (80% from a PPO policy "
        f"after {args.ppo_steps} steps, 20% random); every 10th trajectory held out. "
        "RMSE of the next state, normalised per target dimension; 'no change' predicts "
        "s_{t+1} = s_t. A calibrated Gaussian covers 68.3% / 95.4%. NLL per dimension in "
        "normalised target units (lower is better).  ",
        f"{stamp} (fit s: see the load average)",
        "",
        "| preset | x excluded | bf16 | variance (eq. 15) | epochs | fit s | RMSE (norm.) "
        "| no-change RMSE (norm.) | RMSE raw | NLL/dim | 1-sigma cover | 2-sigma cover |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for preset, excl, bf16 in configs:
        cfg = DynamicsConfig(
            preset=preset, exclude_position_inputs=excl, bf16=bf16, max_epochs=args.epochs
        )
        model = DynamicsModel(
            task.obs_dim,
            task.act_dim,
            cfg,
            task.position_dims,
            torch.Generator().manual_seed(args.seed),
        )
        t0 = time.perf_counter()
        s = model.fit(D)
        fit_s = time.perf_counter() - t0
        held_out = D.split(model.config.holdout_every)[1]
        for variance in VARIANCES:
            model.main.ens.variance = variance
            c = model.calibration(held_out)
            lines.append(
                f"| {preset} | {excl} | {bf16} | {variance} | {s['model_epochs']:.0f} | "
                f"{fit_s:.0f} | {c['rmse_normalized']:.3f} | {c['rmse_no_change_normalized']:.3f} "
                f"| {c['rmse']:.4f} | {c['nll']:.2f} | {c['coverage_1sigma']:.3f} | "
                f"{c['coverage_2sigma']:.3f} |"
            )
            print(lines[-1], flush=True)
    write_report(lines, args.out)


if __name__ == "__main__":
    main()
