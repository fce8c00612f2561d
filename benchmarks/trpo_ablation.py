"""Why is our TRPO below sb3-contrib's on Hopper? One change at a time, many seeds.

Our TRPO and sb3-contrib's share the surrogate, CG (15 iterations, damping 0.1), the step scale
sqrt(2 delta / s^T F s), the line search and the critic fit (10 epochs, minibatch 128, Adam 1e-3).
What still differs is tried here, each variant on the same seeds, 100k real steps, 1 thread:

* ``episodes``: our TRPO as shipped (whole episodes until >= 2048 steps per batch; paper's T_min);
* ``cut2048``: SB3's batching: exactly 2048 steps per batch, an episode cut at the batch end is
  bootstrapped with V(s) (``truncated``) and continues in the next batch under the new policy;
* ``adam_eps``: SB3's Adam eps = 1e-5 for the critic (torch's default is 1e-8);
* ``matched_kl``: sb3-contrib's effective trust region, ``max_kl = 0.01 * act_dim`` and
  ``cg_damping = 0.1 * act_dim`` (it averages the KL over action dimensions);
* ``matched_kl_eps``: matched_kl + adam_eps;
* ``sb3_like``: all three: cut2048 + adam_eps + matched_kl.

Train return = mean of the last 10 completed episodes (as SB3's Monitor reports);
eval = 10 deterministic episodes on a separate env. All variants use SB3's orthogonal init.

Run: python benchmarks/trpo_ablation.py [--variants ...] [--seeds 0 1 ...] [--steps 100000]
Writes results/speed/trpo_vs_sb3/trpo_ablation.md and .csv (rows appended as they finish).
"""

from __future__ import annotations

import argparse
import csv
import time
from pathlib import Path

import numpy as np
import torch

import mbpge
from benchlib import measured_on
from mbpge.data import Trajectory

VARIANTS = ("episodes", "cut2048", "adam_eps", "matched_kl", "matched_kl_eps", "sb3_like")


class CutBatchTRPO(mbpge.TRPO):
    """TRPO with SB3's fixed-size batches: ``t_min`` steps exactly, episodes cut and resumed."""

    def setup(self) -> None:
        super().setup()
        self._obs = None  # the env's current observation between batches (None: reset next)
        self._ep_return = 0.0
        self.completed: list[float] = []

    def iterate(self) -> dict[str, float]:
        pol = self.policy.numpy_snapshot()
        low, high = self.task.action_low, self.task.action_high
        trajs, steps = [], 0
        while steps < self.config.t_min:
            if self._obs is None:
                self._obs, _ = self.env.reset()
                self._ep_return = 0.0
            obs_l, act_l, rew_l, lp_l = [self._obs], [], [], []
            term = trunc = False
            while steps < self.config.t_min:
                a, lp = pol.sample(self._obs, self.np_rng)
                self._obs, r, term, trunc, _ = self.env.step(np.clip(a, low, high))
                obs_l.append(self._obs), act_l.append(a), rew_l.append(r), lp_l.append(lp)
                self._ep_return += float(r)
                steps += 1
                if term or trunc:
                    self.completed.append(self._ep_return)
                    self._obs = None
                    break
            trajs.append(
                Trajectory(
                    observations=np.asarray(obs_l),
                    actions=np.asarray(act_l),
                    rewards=np.asarray(rew_l),
                    log_probs=np.asarray(lp_l),
                    terminated=bool(term),
                    truncated=not term,  # the horizon or the batch end: bootstrap V(s_T)
                    source="real",
                )
            )
        self.real_steps += steps
        self.total_steps += steps
        stats = self.update(trajs)
        return {"return_real_mean": float(np.mean(self.completed[-10:] or [0.0])), **stats}


def make_agent(variant: str, task, seed: int):
    kw = {}
    if variant in ("matched_kl", "matched_kl_eps", "sb3_like"):
        kw = dict(max_kl=0.01 * task.act_dim, cg_damping=0.1 * task.act_dim)
    cfg = mbpge.TRPOConfig(init="orthogonal", **kw)
    cls = CutBatchTRPO if variant in ("cut2048", "sb3_like") else mbpge.TRPO
    agent = cls(task, cfg, seed=seed)
    if variant in ("adam_eps", "matched_kl_eps", "sb3_like"):
        agent.value_optimizer = torch.optim.Adam(
            agent.value.parameters(), lr=cfg.value_lr, eps=1e-5
        )
    return agent


def run(variant: str, task, seed: int, steps: int) -> dict:
    agent = make_agent(variant, task, seed)
    episodes: list[float] = []

    def keep(a, stats):
        if not isinstance(a, CutBatchTRPO):
            episodes.extend([stats["return_real_mean"]] * int(stats["n_real"]))

    t0 = time.perf_counter()
    agent.learn(steps, callback=keep)
    wall = time.perf_counter() - t0
    train = agent.completed[-10:] if isinstance(agent, CutBatchTRPO) else episodes[-10:]
    return {
        "variant": variant,
        "seed": seed,
        "real_steps": agent.real_steps,
        "iterations": agent.iteration,
        "wall_s": round(wall, 1),
        "train_return": float(np.mean(train)),
        "eval_return": agent.evaluate(10)["return_mean"],
    }


def read_rows(label: str, paths: list[str]) -> list[dict]:
    """Rows of earlier runs: this script's CSVs, or ``ppo_vs_sb3.py`` CSVs (its mbpge rows,
    whose ``train_return_last10`` is the last batch's mean), all labelled ``label``."""
    rows = []
    for path in paths:
        with open(path, newline="") as f:
            for r in csv.DictReader(f):
                if r.get("lib", "mbpge") != "mbpge":
                    continue
                rows.append(
                    {
                        "variant": label,
                        "seed": int(r["seed"]),
                        "iterations": float(r.get("iterations", "nan")),
                        "train_return": float(r.get("train_return", r.get("train_return_last10"))),
                        "eval_return": float(r["eval_return"]),
                    }
                )
    return rows


def sd(x: np.ndarray) -> float:
    return float(x.std(ddof=1)) if len(x) > 1 else 0.0


def summary(rows: list[dict], variants: list[str]) -> list[str]:
    lines = [
        "| variant | seeds | iterations | train return mean (sd) [min, max] "
        "| eval return mean (sd) [min, max] |",
        "|---|---|---|---|---|",
    ]
    for v in variants:
        rs = [r for r in rows if r["variant"] == v]
        tr, ev = np.array([r["train_return"] for r in rs]), np.array([r["eval_return"] for r in rs])
        its = [r["iterations"] for r in rs if not np.isnan(r["iterations"])]
        lines.append(
            f"| {v} | {len(rs)} | {f'{np.mean(its):.1f}' if its else '-'} "
            f"| {tr.mean():.1f} ({sd(tr):.1f}) [{tr.min():.1f}, {tr.max():.1f}] "
            f"| {ev.mean():.1f} ({sd(ev):.1f}) [{ev.min():.1f}, {ev.max():.1f}] |"
        )
    return lines


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--variants", nargs="+", choices=VARIANTS, default=list(VARIANTS))
    p.add_argument("--seeds", type=int, nargs="+", default=list(range(10)))
    p.add_argument("--steps", type=int, default=100_000)
    p.add_argument("--out", type=Path, default=Path("results"))
    p.add_argument(
        "--combine",
        nargs="+",
        metavar="LABEL=CSV[,CSV...]",
        help="only summarise earlier runs' CSVs (this script's or ppo_vs_sb3.py's) and exit",
    )
    args = p.parse_args()
    if args.combine:
        rows, labels = [], []
        for item in args.combine:
            label, _, paths = item.partition("=")
            if not paths:
                p.error(f"--combine takes LABEL=CSV[,CSV...], got {item!r}")
            rows += read_rows(label, paths.split(","))
            labels.append(label)
        print(f"Command: `python benchmarks/trpo_ablation.py --combine {' '.join(args.combine)}`\n")
        print("\n".join(summary(rows, labels)))
        return
    torch.set_num_threads(1)
    stamp = measured_on()  # before any work: the load average is that of other processes
    task = mbpge.make_task("Hopper")
    args.out.mkdir(parents=True, exist_ok=True)
    csv_path = args.out / "trpo_ablation.csv"
    rows = []
    for seed in args.seeds:
        for variant in args.variants:
            r = run(variant, task, seed, args.steps)
            rows.append(r)
            print(r, flush=True)
            new = not csv_path.exists()
            with open(csv_path, "a", newline="") as f:
                w = csv.DictWriter(f, fieldnames=list(r))
                if new:
                    w.writeheader()
                w.writerow(r)
    lines = [
        "# TRPO ablation on Hopper (orthogonal init, 100k real steps)",
        "",
        f"Command: `python benchmarks/trpo_ablation.py --variants {' '.join(args.variants)} "
        f"--seeds {' '.join(map(str, args.seeds))} --steps {args.steps}`  ",
        stamp,
        "",
        *summary(rows, args.variants),
    ]
    text = "\n".join(lines) + "\n"
    print(text)
    (args.out / "trpo_ablation.md").write_text(text)


if __name__ == "__main__":
    main()
