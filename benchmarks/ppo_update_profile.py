"""Where one PPO update goes (Hopper, default PPO config: 10 epochs of minibatches of 64 over one
iteration's ~2k real steps): seconds per update and per minibatch, and torch.profiler's
self-CPU time grouped by kind of operator. What bounds the update: the arithmetic of the two
small networks (matmuls, tanh) against the fixed per-operator cost of ~100 small ops per
minibatch (autograd, the optimizer, the loss terms).

The batch is one iteration collected by a PPO policy trained for ``--ppo-steps``; every timed
update starts from the same weights, optimizer state and generator state.

Run: python benchmarks/ppo_update_profile.py [--ppo-steps 6000] [--reps 5]
Writes results/speed/ppo_update_profile/ppo_update_profile.md.
"""

from __future__ import annotations

import argparse
import copy
import statistics
import time
import warnings
from pathlib import Path

import torch
from torch.profiler import profile

import mbpge
from benchlib import measured_on, write_report
from mbpge.collect import collect_real

warnings.filterwarnings("ignore")

KINDS = {
    "matmul (forward and backward)": ("aten::mm", "aten::addmm", "aten::bmm", "aten::baddbmm"),
    "activations": ("aten::tanh", "aten::tanh_backward"),
    "optimizer (fused Adam, zero_grad)": ("Optimizer.", "aten::_fused_adam_"),
    "gradient clipping": ("aten::linalg_vector_norm", "aten::_foreach_norm", "aten::stack"),
}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--ppo-steps", type=int, default=6000)
    p.add_argument("--reps", type=int, default=5)
    p.add_argument(
        "--out", type=Path, default=Path("results/speed/ppo_update_profile/ppo_update_profile.md")
    )
    args = p.parse_args()
    torch.set_num_threads(1)
    stamp = measured_on("cpu")
    print(stamp)
    agent = mbpge.PPO("Hopper", seed=0).learn(args.ppo_steps)
    trajs = collect_real(agent.env, agent.policy, agent.np_rng, min_steps=agent.config.t_min)
    learner, cfg = agent.learner, agent.config
    flat = learner.flatten(trajs)[:5]  # no value weights
    start = copy.deepcopy(
        (learner.policy.state_dict(), learner.value.state_dict(), learner.optimizer.state_dict())
    )
    gen_state = learner.generator.get_state()

    def update() -> float:
        learner.policy.load_state_dict(start[0])
        learner.value.load_state_dict(start[1])
        learner.optimizer.load_state_dict(start[2])
        learner.generator.set_state(gen_state)
        t = time.perf_counter()
        learner.update_flat(*flat)
        return time.perf_counter() - t

    update()  # warm-up
    seconds = statistics.median(update() for _ in range(args.reps))
    n = flat[0].shape[0]
    minibatches = cfg.n_epochs * -(-n // cfg.minibatch_size)
    with profile() as prof:
        update()
    events = prof.key_averages()
    total = sum(e.self_cpu_time_total for e in events)
    share = {k: 0.0 for k in KINDS}
    for e in events:
        for kind, names in KINDS.items():
            if e.key.startswith(names):
                share[kind] += e.self_cpu_time_total / total
                break
    n_ops = sum(e.count for e in events if e.key.startswith("aten::"))
    lines = [
        "# One PPO update, piece by piece (Hopper)",
        "",
        stamp,
        "",
        f"Command: `python benchmarks/ppo_update_profile.py --ppo-steps {args.ppo_steps} "
        f"--reps {args.reps}`. {n} samples, {cfg.n_epochs} epochs of minibatches of "
        f"{cfg.minibatch_size}: {minibatches} minibatches; policy and value nets "
        f"{cfg.hidden} tanh. Median of {args.reps} updates from the same state.",
        "",
        f"- one update: {seconds:.3f} s; one minibatch: {seconds / minibatches * 1e3:.2f} ms",
        f"- aten operator calls per minibatch: {n_ops / minibatches:.0f}",
        "",
        "| kind | share of the update's self-CPU time (profiled) |",
        "|---|---|",
    ]
    for kind, s in share.items():
        lines.append(f"| {kind} | {s:.0%} |")
    lines.append(
        f"| everything else (autograd bookkeeping, loss terms, copies, views) | "
        f"{1 - sum(share.values()):.0%} |"
    )
    write_report(lines, args.out)


if __name__ == "__main__":
    main()
