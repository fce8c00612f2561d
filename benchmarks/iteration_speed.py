"""Seconds per steady-state iteration of PPO, MBPGE (fast and paper model presets, fp32 and bf16)
and MB-MPO, side by side in one process, each as a ratio to a PPO iteration of the same run,
with and without learned reward and termination heads, and as seconds per 10k real steps.

Steady state means what a long run spends its time on, not the first iterations:

* one PPO agent is trained for ``--ppo-steps`` real steps, so that episodes last (its policy and
  value net start every model-based agent below);
* ``--prefill`` real transitions (>= 20k) collected with that policy are put into each
  model-based agent's dataset D, and its ensembles are fitted on them with ``--pretrain-steps``
  gradient steps (``--pretrain-steps-paper`` for the paper preset); after that every refit is
  an ordinary warm-started, step-capped refit of the run's config;
* MBPGE starts from the schedule it settles at on Hopper (n_real = 1, n_fict = 14: in the
  Hopper evidence runs n_real fell to 1 within ~30 iterations);
* agents take turns, one iteration each per round (interleaved, so machine noise hits all of
  them alike); ``--warmup`` rounds are dropped, then ``--reps`` rounds are timed; the table
  shows medians.

One torch thread. The output names the CPU (model and AVX2 / AVX-512 / AVX512-BF16 / AMX) or
GPU, the torch version and the commit, and is written to
``results/speed/iteration_speed/iteration_speed.md``.

Run: python benchmarks/iteration_speed.py [--device cuda] [--reps 3] [--skip-paper-fp32]
"""

from __future__ import annotations

import argparse
import copy
import statistics
import time
import warnings
from pathlib import Path

import numpy as np
import torch

import mbpge
from benchlib import measured_on, write_report
from mbpge.collect import collect_real
from mbpge.hardware import resolve_bf16

warnings.filterwarnings("ignore")

PHASES = {
    "ppo": ("time_collect_s", "time_update_s"),
    "mbpge": ("time_collect_s", "time_model_fit_s", "time_imagine_s", "time_update_s"),
    "mbmpo": ("time_collect_s", "time_model_fit_s", "time_meta_s"),
}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--task", default="Hopper")
    p.add_argument("--device", default="cpu")
    p.add_argument("--ppo-steps", type=int, default=30_000)
    p.add_argument("--prefill", type=int, default=20_000)
    p.add_argument("--pretrain-steps", type=int, default=1500)
    p.add_argument("--pretrain-steps-paper", type=int, default=300)
    p.add_argument("--warmup", type=int, default=1)
    p.add_argument("--reps", type=int, default=3)
    p.add_argument("--skip-paper-fp32", action="store_true", help="the slowest configuration")
    p.add_argument("--skip-paper", action="store_true", help="no paper-preset rows at all")
    p.add_argument(
        "--fp32-only",
        action="store_true",
        help="no bf16 rows (on an AVX2-only CPU bf16 is ~12x slower and never the default)",
    )
    p.add_argument(
        "--budgets",
        type=int,
        nargs="*",
        default=[25, 50, 200],
        help="extra rows: the default MBPGE with these refit budgets (model.max_steps)",
    )
    p.add_argument(
        "--out", type=Path, default=Path("results/speed/iteration_speed/iteration_speed.md")
    )
    args = p.parse_args()
    torch.set_num_threads(1)
    dev = args.device
    stamp = measured_on(dev)  # before any work: the load average is that of other processes
    print(stamp)
    task = mbpge.make_task(args.task)

    t0 = time.perf_counter()
    ppo = mbpge.PPO(task, seed=0, device=dev).learn(args.ppo_steps)
    print(f"PPO trained to {ppo.real_steps} real steps in {time.perf_counter() - t0:.0f} s")
    prefill = collect_real(ppo.env, ppo.policy, np.random.default_rng(1), min_steps=args.prefill)
    print(f"prefill: {sum(len(t) for t in prefill)} real transitions, {len(prefill)} episodes")

    agents: dict[str, tuple[str, object]] = {"PPO (default)": ("ppo", ppo)}
    variants = [
        ("fast", False),
        ("fast", True),
        ("paper", True),
        ("paper", False),
    ]
    default_model = mbpge.MBPGE.default_config(args.task).model
    default_bf16 = resolve_bf16(default_model.bf16, dev)
    for preset, bf16 in variants:
        if preset == "paper" and (args.skip_paper or (not bf16 and args.skip_paper_fp32)):
            continue
        if bf16 and args.fp32_only:
            continue
        cfg = mbpge.MBPGE.default_config(args.task)
        cfg.model.preset, cfg.model.bf16 = preset, bf16
        default = preset == default_model.preset and bf16 == default_bf16
        name = f"MBPGE {preset} {'bf16' if bf16 else 'fp32'}" + (" (default)" if default else "")
        agents[name] = ("mbpge", mbpge.MBPGE(task, cfg, seed=0, device=dev))
    precisions = (False,) if args.fp32_only else (False, True)
    for bf16 in precisions:  # the learned heads' extra cost, next to the exact functions
        cfg = mbpge.MBPGE.default_config(args.task)
        cfg.model.bf16 = bf16
        cfg.model.learn_reward = cfg.model.learn_termination = True
        name = f"MBPGE fast {'bf16' if bf16 else 'fp32'}, learned reward + termination"
        agents[name] = ("mbpge", mbpge.MBPGE(task, cfg, seed=0, device=dev))
    for budget in args.budgets:
        cfg = mbpge.MBPGE.default_config(args.task)
        cfg.model.max_steps = budget
        name = f"MBPGE default, refit budget {budget}"
        agents[name] = ("mbpge", mbpge.MBPGE(task, cfg, seed=0, device=dev))
    agents["MB-MPO (default)"] = ("mbmpo", mbpge.MBMPO(task, seed=0, device=dev))
    for name, (kind, agent) in agents.items():
        if kind == "ppo":
            continue
        agent.policy.load_state_dict(ppo.policy.state_dict())
        agent.value.load_state_dict(ppo.value.state_dict())
        agent.add_real(copy.deepcopy(prefill))
        paper = agent.config.model.preset == "paper"
        t0 = time.perf_counter()
        agent.model.fit(agent.dataset, args.pretrain_steps_paper if paper else args.pretrain_steps)
        s = time.perf_counter() - t0
        fit = agent.model.last_fit
        print(
            f"{name}: pre-fit {s:.0f} s, hold-out rmse {fit['model_rmse']:.3f} "
            f"(no-change {fit['model_rmse_no_change']:.3f})"
        )
        if kind == "mbpge":
            agent.n_real, agent.n_fict = 1, 14

    rows: dict[str, list[dict]] = {name: [] for name in agents}
    for r in range(args.warmup + args.reps):
        for name, (_, agent) in agents.items():
            before = agent.real_steps
            agent.learn(agent.real_steps + 1)  # exactly one iteration
            if r >= args.warmup:
                rows[name].append({**agent.history[-1], "real_in_iter": agent.real_steps - before})
        print(f"round {r + 1}/{args.warmup + args.reps} done")

    def med(name: str, key: str) -> float:
        vals = [h[key] for h in rows[name] if key in h]
        return statistics.median(vals) if vals else float("nan")

    ppo_s = med("PPO (default)", "time_iteration_s")
    lines = [
        f"# Iteration speed, {args.task}",
        "",
        f"{stamp} Device `{dev}`.",
        "",
        f"Command: `python benchmarks/iteration_speed.py {' '.join(_argv())}`. Steady state: "
        f"model-based agents start from the PPO policy trained to {args.ppo_steps} steps, with "
        f"D prefilled to {sum(len(t) for t in prefill)}+ real transitions and a pre-fitted "
        f"model; MBPGE at n_real = 1, n_fict = 14. Medians of {args.reps} interleaved "
        f"iterations after {args.warmup} warm-up round(s).",
        "",
        "| iteration | s | x PPO | split (s) | update samples | model refit steps (main/f0) "
        "| real steps per iteration | s per 10k real steps |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name, (kind, _) in agents.items():
        s = med(name, "time_iteration_s")
        split = ", ".join(
            f"{k.removeprefix('time_').removesuffix('_s')} {med(name, k):.2f}" for k in PHASES[kind]
        )
        samples = med(name, "update_samples") if kind != "mbmpo" else float("nan")
        steps = (
            f"{med(name, 'model_steps'):.0f} / {med(name, 'model_first_steps'):.0f}"
            if kind != "ppo"
            else ""
        )
        real = med(name, "real_in_iter")
        lines.append(
            f"| {name} | {s:.2f} | {s / ppo_s:.2f} | {split} | "
            f"{'' if np.isnan(samples) else f'{samples:.0f}'} | {steps} | {real:.0f} | "
            f"{s / real * 1e4:.1f} |"
        )
    lines += ["", "Learned reward + termination over the exact functions, per iteration:"]
    for prec in ("fp32",) if args.fp32_only else ("fp32", "bf16"):
        exact = next(n for n in agents if n.startswith(f"MBPGE fast {prec}") and "," not in n)
        learned = f"MBPGE fast {prec}, learned reward + termination"
        ratio = med(learned, "time_iteration_s") / med(exact, "time_iteration_s")
        lines.append(f"- {prec}: {ratio:.2f}x")
    write_report(lines, args.out)
    print(f"wrote {args.out}")


def _argv() -> list[str]:
    import sys

    return sys.argv[1:]


if __name__ == "__main__":
    main()
