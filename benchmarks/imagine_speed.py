"""Imagined steps/s of ``imagine`` (15 trajectories x 200 steps, K = 5) next to the simulator's
real steps/s with the same policy, in one run, one torch thread.

The models are fitted first on Hopper data from a PPO policy (an untrained model drives states
to 1e8+ within 200 steps, which slows rollouts up to 2.4x: it times something else).
Imagined trajectories stop at their predicted termination; the rate counts only the steps
actually imagined (the batch keeps stepping finished rows until all are done, which is
included in the time).

Run: python benchmarks/imagine_speed.py [--reps 3]
Writes results/speed/imagine_speed/imagine_speed.md.
"""

from __future__ import annotations

import argparse
import statistics
import time
import warnings
from pathlib import Path

import numpy as np
import torch

import mbpge
from benchlib import measured_on, write_report
from mbpge.collect import collect_real
from mbpge.data import TransitionDataset
from mbpge.imagine import imagine
from mbpge.models import DynamicsConfig, DynamicsModel

warnings.filterwarnings("ignore")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--reps", type=int, default=3)
    p.add_argument("--task", default="Hopper")
    p.add_argument("--out", type=Path, default=Path("results/speed/imagine_speed/imagine_speed.md"))
    args = p.parse_args()
    torch.set_num_threads(1)
    stamp = measured_on()  # before any work: the load average is that of other processes
    task = mbpge.make_task(args.task)
    agent = mbpge.PPO(task, seed=0).learn(20_000)  # a policy that stays up for a while
    rng = np.random.default_rng(0)
    D = TransitionDataset()
    D.add(
        collect_real(agent.env, agent.policy, rng, min_steps=5000),
        task.action_low,
        task.action_high,
    )
    rows = []
    # the simulator: real steps/s of collect_real with the same policy
    times, steps = [], []
    for _ in range(args.reps):
        t0 = time.perf_counter()
        trajs = collect_real(agent.env, agent.policy, rng, n_trajectories=15)
        times.append(time.perf_counter() - t0)
        steps.append(sum(len(t) for t in trajs))
    sim_rate = statistics.median(s / t for s, t in zip(steps, times, strict=True))
    rows.append(("simulator (collect_real)", "-", sim_rate, float(np.mean(steps))))
    for preset in ("fast", "paper"):
        for bf16 in (False, True):
            model = DynamicsModel(
                task.obs_dim,
                task.act_dim,
                DynamicsConfig(preset=preset, bf16=bf16, max_epochs=3),
                task.position_dims,
                torch.Generator().manual_seed(0),
            )
            model.fit(D)
            g = torch.Generator().manual_seed(0)
            rates, n_steps = [], []
            for _ in range(args.reps):
                t0 = time.perf_counter()
                _, info = imagine(
                    model,
                    task,
                    agent.policy,
                    D.initial_states(),
                    15,
                    task.horizon,
                    g,
                )
                rates.append(info.steps / (time.perf_counter() - t0))
                n_steps.append(info.steps)
            rows.append(
                (
                    f"imagine, {preset} preset",
                    str(bf16),
                    statistics.median(rates),
                    float(np.mean(n_steps)),
                )
            )
    lines = [
        f"# Imagined vs real steps/s on {args.task} (15 trajectories, horizon 200, K = 5)",
        "",
        f"Command: `python benchmarks/imagine_speed.py --reps {args.reps}`.  ",
        stamp,
        "",
        "| source | bf16 | steps/s | steps per call (mean) | vs simulator |",
        "|---|---|---|---|---|",
    ]
    for name, bf16, rate, n in rows:
        lines.append(f"| {name} | {bf16} | {rate:,.0f} | {n:.0f} | {rate / sim_rate:.2f}x |")
    write_report(lines, args.out)


if __name__ == "__main__":
    main()
