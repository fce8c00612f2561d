"""Our PPO / TRPO against Stable-Baselines3 PPO / sb3-contrib TRPO, side by side in one process.

Same task (our Hopper: x in the observation, 200-step horizon), same hyperparameters, same
network shape (2 x 128 tanh, state-independent log-std starting at 0), same real-step budget,
one torch thread each, runs interleaved seed by seed so machine noise hits both alike.

Differences that remain, by design of each library: SB3 collects exactly ``n_steps = 2048`` steps
per update (episodes cut and bootstrapped), ours collects whole episodes until >= 2048 steps
(T_min of the paper); SB3 initialises with orthogonal weights, ours with Xavier (Appendix A.2);
SB3 normalises advantages per minibatch, ours over the batch.

TRPO's trust region is not the same by default: sb3-contrib averages the KL of its diagonal
Gaussian over the action dimensions as well as the states (torch's Normal gives one KL per
dimension), so its ``target_kl = 0.01`` bounds KL / act_dim, i.e. the true mean KL at
``0.01 * act_dim``, and its CG damping acts like ``0.1 * act_dim`` on the true Fisher. Ours bounds
the true KL at 0.01 (eq. 4). ``--match-sb3-kl`` runs ours with ``max_kl = 0.01 * act_dim`` and
``cg_damping = 0.1 * act_dim``, which makes one update identical to sb3-contrib's on the same
batch and weights (``benchmarks/trpo_step_vs_sb3.py``).

Run (needs the bench extra: pip install -e .[bench]):
    python benchmarks/ppo_vs_sb3.py --algo ppo --seeds 0 1 2 --steps 100000
    python benchmarks/ppo_vs_sb3.py --algo trpo --seeds 0 1 2 --steps 100000 [--match-sb3-kl]
Writes results/{algo}_vs_sb3[_matched_kl].md and .csv and prints the table.
"""

from __future__ import annotations

import argparse
import csv
import sys
import time
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

import mbpge
from benchlib import measured_on

warnings.filterwarnings("ignore")

EVAL_EPISODES = 10


def eval_sb3(model, task, seed: int) -> float:
    env = task.make_env(seed=seed)
    returns = []
    for _ in range(EVAL_EPISODES):
        obs, _ = env.reset()
        done, ret = False, 0.0
        while not done:
            act, _ = model.predict(obs, deterministic=True)
            obs, r, term, trunc, _ = env.step(act)
            ret, done = ret + float(r), term or trunc
        returns.append(ret)
    return float(np.mean(returns))


def make_sb3(algo: str, env, seed: int):
    """The peer model with this benchmark's settings (same as ours, see the module docstring)."""
    policy_kwargs = dict(
        net_arch=dict(pi=[128, 128], vf=[128, 128]), activation_fn=torch.nn.Tanh, log_std_init=0.0
    )
    common = dict(
        gamma=0.99,
        gae_lambda=0.95,
        n_steps=2048,
        seed=seed,
        device="cpu",
        policy_kwargs=policy_kwargs,
        verbose=0,
    )
    if algo == "ppo":
        from stable_baselines3 import PPO

        return PPO(
            "MlpPolicy",
            env,
            learning_rate=3e-4,
            batch_size=64,
            n_epochs=10,
            clip_range=0.2,
            ent_coef=0.0,
            vf_coef=0.5,
            max_grad_norm=0.5,
            **common,
        )
    from sb3_contrib import TRPO

    return TRPO(
        "MlpPolicy",
        env,
        learning_rate=1e-3,
        batch_size=128,
        target_kl=0.01,
        cg_max_steps=15,
        cg_damping=0.1,
        line_search_shrinking_factor=0.8,
        line_search_max_iter=10,
        n_critic_updates=10,
        **common,
    )


def run_sb3(algo: str, task, seed: int, steps: int) -> dict:
    from stable_baselines3.common.monitor import Monitor

    env = Monitor(task.make_env(seed=seed))
    model = make_sb3(algo, env, seed)
    t0 = time.perf_counter()
    model.learn(total_timesteps=steps)
    wall = time.perf_counter() - t0
    rets = env.get_episode_rewards()
    return {
        "wall_s": wall,
        "steps": model.num_timesteps,
        "train_return_last10": float(np.mean(rets[-10:])),
        "eval_return": eval_sb3(model, task, seed + 1_000_003),
    }


def run_ours(
    algo: str,
    task,
    seed: int,
    steps: int,
    init: str = "xavier",
    match_sb3_kl: bool = False,
    compile_loss: bool = False,
) -> dict:
    if algo == "ppo":
        agent = mbpge.PPO(task, mbpge.PPOConfig(init=init, compile_loss=compile_loss), seed=seed)
    else:
        kw = dict(max_kl=0.01 * task.act_dim, cg_damping=0.1 * task.act_dim) if match_sb3_kl else {}
        agent = mbpge.TRPO(task, mbpge.TRPOConfig(init=init, **kw), seed=seed)
    # the same quantity as SB3's Monitor gives: the returns of the last 10 training episodes
    # (records only; the env's random streams are those of the unwrapped env)
    agent.env = gym.wrappers.RecordEpisodeStatistics(agent.env, buffer_length=10)
    t0 = time.perf_counter()
    agent.learn(steps)
    wall = time.perf_counter() - t0
    return {
        "wall_s": wall,
        "steps": agent.real_steps,
        "train_return_last10": float(np.mean(agent.env.return_queue)),
        "eval_return": agent.evaluate(EVAL_EPISODES)["return_mean"],
    }


def _sd(x: np.ndarray) -> str:
    return f" (sd {x.std(ddof=1):.1f})" if len(x) > 1 else ""


def summary(rows: list[dict], ours: str = "mbpge") -> list[str]:
    """Markdown summary of ``ours`` (a lib label) against the peer: speed ratio and returns,
    mean (sd) [min, max] over seeds per library."""

    def col(lib, key):
        return np.array([float(r[key]) for r in rows if r["lib"] == lib])

    ours_t, sb3_t = col(ours, "s_per_10k").mean(), col("sb3", "s_per_10k").mean()
    lines = [
        f"| summary ({len(col(ours, 'seed'))} seeds) | {ours} | peer |",
        "|---|---|---|",
        f"| mean s per 10k real steps | {ours_t:.2f} | {sb3_t:.2f} |",
        f"| speed-up (peer time / our time) | {sb3_t / ours_t:.2f}x | |",
    ]
    for key, label in (("eval_return", "eval return"), ("train_return_last10", "train return")):
        o, s = col(ours, key), col("sb3", key)
        verdict = "within or above peer's seed range" if o.mean() >= s.min() else "BELOW peer range"
        lines.append(
            f"| {label}: mean [min, max] | {o.mean():.1f}{_sd(o)} "
            f"[{o.min():.1f}, {o.max():.1f}] | {s.mean():.1f}{_sd(s)} [{s.min():.1f}, "
            f"{s.max():.1f}] ({verdict}) |"
        )
        if len(o) > 1 and len(s) > 1:
            se = np.sqrt(o.var(ddof=1) / len(o) + s.var(ddof=1) / len(s))
            lines.append(
                f"| {label}: ours - peer (Welch se) | {o.mean() - s.mean():+.1f} ({se:.1f}) | |"
            )
    return lines


def combine(paths: list[Path]) -> None:
    """Print the summary over the rows of several CSVs written by earlier runs."""
    rows = []
    for path in paths:
        with open(path, newline="") as f:
            rows += list(csv.DictReader(f))
    print(f"Command: `python benchmarks/ppo_vs_sb3.py --combine {' '.join(map(str, paths))}`\n")
    print("\n".join(summary(rows)))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--algo", choices=["ppo", "trpo"], default="ppo")
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--steps", type=int, default=100_000)
    p.add_argument("--task", default="Hopper")
    p.add_argument("--out", type=Path, default=Path("results"))
    p.add_argument(
        "--init",
        choices=["xavier", "orthogonal"],
        default="xavier",
        help="our weight init: xavier (paper, our default) or orthogonal (SB3's)",
    )
    p.add_argument(
        "--match-sb3-kl",
        action="store_true",
        help="TRPO: bound the true KL at 0.01 * act_dim as sb3-contrib's target_kl=0.01 does",
    )
    p.add_argument(
        "--compile-loss",
        action="store_true",
        help="PPO: also run ours with ppo.compile_loss=true (lib 'mbpge-compiled'), its compile "
        "time included in its wall time",
    )
    p.add_argument("--suffix", default="", help="appended to the output files' names")
    p.add_argument(
        "--combine",
        type=Path,
        nargs="+",
        metavar="CSV",
        help="only print the summary over the rows of these CSVs (earlier runs) and exit",
    )
    args = p.parse_args()
    if args.combine:
        combine(args.combine)
        return
    if args.match_sb3_kl and args.algo != "trpo":
        p.error("--match-sb3-kl applies to --algo trpo only")
    if args.compile_loss and args.algo != "ppo":
        p.error("--compile-loss applies to --algo ppo only")
    torch.set_num_threads(1)
    stamp = measured_on()  # before any work: the load average is that of other processes
    task = mbpge.make_task(args.task)
    rows = []
    ours = ["mbpge"] + (["mbpge-compiled"] if args.compile_loss else [])
    for seed in args.seeds:
        for lib in (*ours, "sb3"):
            if lib != "sb3":
                r = run_ours(
                    args.algo,
                    task,
                    seed,
                    args.steps,
                    args.init,
                    args.match_sb3_kl,
                    compile_loss=lib == "mbpge-compiled",
                )
            else:
                r = run_sb3(args.algo, task, seed, args.steps)
            r.update(lib=lib, seed=seed, s_per_10k=r["wall_s"] / r["steps"] * 1e4)
            rows.append(r)
            print(f"{lib:6s} seed {seed}: {r}", flush=True)

    peer = "Stable-Baselines3 PPO" if args.algo == "ppo" else "sb3-contrib TRPO"
    lines = [
        f"# {args.algo.upper()}: mbpge vs {peer} on {args.task}",
        "",
        f"Command: `python benchmarks/ppo_vs_sb3.py --algo {args.algo} --seeds "
        f"{' '.join(map(str, args.seeds))} --steps {args.steps} --init {args.init}"
        f"{' --match-sb3-kl' if args.match_sb3_kl else ''}"
        f"{' --compile-loss' if args.compile_loss else ''}"
        f"{f' --suffix {args.suffix}' if args.suffix else ''}`  ",
        f"Our weight init: {args.init} (SB3's is orthogonal; the paper's, our default, xavier).  ",
        *(
            [
                f"Our trust region: max_kl = {0.01 * task.act_dim:g}, cg_damping = "
                f"{0.1 * task.act_dim:g} (sb3-contrib's effective values, see the docstring).  "
            ]
            if args.match_sb3_kl
            else []
        ),
        f"{stamp} Python {sys.version.split()[0]}; runs interleaved in one process.",
        "",
        "| lib | seed | real steps | wall s | s per 10k steps | train return (last 10 episodes) "
        f"| eval return ({EVAL_EPISODES} det. episodes) |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['lib']} | {r['seed']} | {r['steps']} | {r['wall_s']:.1f} | {r['s_per_10k']:.2f} "
            f"| {r['train_return_last10']:.1f} | {r['eval_return']:.1f} |"
        )
    for lib in ours:
        lines += [""] + summary(rows, lib)
    text = "\n".join(lines) + "\n"
    print(text)
    args.out.mkdir(parents=True, exist_ok=True)
    stem = f"{args.algo}_vs_sb3" + ("_matched_kl" if args.match_sb3_kl else "") + args.suffix
    (args.out / f"{stem}.md").write_text(text)
    with open(args.out / f"{stem}.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)


if __name__ == "__main__":
    main()
