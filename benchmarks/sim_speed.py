"""Simulator steps/s per task with a random policy (single env, as the algorithms use it).

Run: python benchmarks/sim_speed.py [--steps 5000]
Prints and writes (``--out``, default results/speed/sim_speed/sim_speed.md) a markdown table:
raw env.step throughput, and the throughput of reward_fn and termination_fn on the same
transitions batched afterwards (their cost per transition).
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

warnings.filterwarnings("ignore")


def measure(name: str, steps: int, seed: int = 0) -> tuple[float, float]:
    task = mbpge.make_task(name)
    env = task.make_env(seed=seed)
    rng = np.random.default_rng(seed)
    actions = rng.uniform(task.action_low, task.action_high, size=(steps, task.act_dim))
    obs, _ = env.reset(seed=seed)
    o, no = np.empty((steps, task.obs_dim)), np.empty((steps, task.obs_dim))
    t0 = time.perf_counter()
    for i in range(steps):
        o[i] = obs
        obs, _, term, trunc, _ = env.step(actions[i])
        no[i] = obs
        if term or trunc:
            obs, _ = env.reset()
    sim = time.perf_counter() - t0
    t0 = time.perf_counter()
    batch = 1000
    for i in range(0, steps, batch):
        task.reward_fn(o[i : i + batch], actions[i : i + batch], no[i : i + batch])
        task.termination_fn(no[i : i + batch])
    fn = time.perf_counter() - t0
    env.close()
    return steps / sim, steps / fn


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--steps", type=int, default=5000)
    parser.add_argument("--out", type=Path, default=Path("results/speed/sim_speed/sim_speed.md"))
    args = parser.parse_args()
    torch.set_num_threads(1)  # as the training runs use it (named in the stamp)
    stamp = measured_on()  # before any work: the load average is that of other processes
    lines = [
        "# Simulator speed (single env, random actions)",
        "",
        f"Command: `python benchmarks/sim_speed.py --steps {args.steps}`  ",
        stamp,
        "",
        "| task | env steps/s (random actions, incl. resets) "
        "| reward+termination fn, transitions/s (batches of 1000) |",
        "|---|---|---|",
    ]
    print("\n".join(lines), flush=True)
    for name in ["Hopper", "Walker2d", "HalfCheetah", "Swimmer", "Ant"]:
        sim, fn = measure(name, args.steps)
        lines.append(f"| {name} | {sim:,.0f} | {fn:,.0f} |")
        print(lines[-1], flush=True)
    write_report(lines, args.out)


if __name__ == "__main__":
    main()
