"""Where one MB-MPO meta step spends its time, at steady state on Hopper (one torch thread).

Same steady state as ``iteration_speed.py``: a PPO policy trained for ``--ppo-steps`` starts the
agent, D holds ``--prefill`` real transitions and the model is pre-fitted. Then ``--reps`` meta
steps are timed piece by piece (the same calls ``MBMPO.meta_step`` makes) and once whole.

Run: python benchmarks/mbmpo_profile.py [--reps 3]
Writes results/speed/mbmpo_profile/mbmpo_profile.md.
"""

from __future__ import annotations

import argparse
import statistics
import time
import warnings
from pathlib import Path

import numpy as np
import torch
from torch.func import functional_call

import mbpge
from benchlib import measured_on, write_report
from mbpge.algorithms import mbmpo as M
from mbpge.collect import collect_real

warnings.filterwarnings("ignore")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--ppo-steps", type=int, default=30_000)
    p.add_argument("--prefill", type=int, default=20_000)
    p.add_argument("--pretrain-steps", type=int, default=1500)
    p.add_argument("--reps", type=int, default=3)
    p.add_argument("--out", type=Path, default=Path("results/speed/mbmpo_profile/mbmpo_profile.md"))
    args = p.parse_args()
    torch.set_num_threads(1)
    stamp = measured_on()  # before any work: the load average is that of other processes
    task = mbpge.make_task("Hopper")
    ppo = mbpge.PPO(task, seed=0).learn(args.ppo_steps)
    agent = mbpge.MBMPO(task, seed=0)
    agent.policy.load_state_dict(ppo.policy.state_dict())
    agent.add_real(
        collect_real(agent.env, agent.policy, np.random.default_rng(1), min_steps=args.prefill)
    )
    cfg = agent.config
    agent.model.fit(agent.dataset, args.pretrain_steps)
    agent.meta_step()  # warm-up
    times: dict[str, list[float]] = {}

    def timed(name, fn, *fn_args):
        t0 = time.perf_counter()
        out = fn(*fn_args)
        times.setdefault(name, []).append(time.perf_counter() - t0)
        return out

    def adapted_params(theta, pre):
        return {k: v.detach() for k, v in M.adapt(agent.policy, theta, pre, cfg.inner_lr).items()}

    def meta_grad(theta, pre, post):
        return M.flat(M.meta_gradient(agent.policy, theta, pre, post, cfg.inner_lr))

    states = 0
    for _ in range(args.reps):
        theta = agent.params()
        pre = timed("imagine, pre-update policy", agent.imagine_members, None)
        adapted = timed("inner step (adapt)", adapted_params, theta, pre)
        post = timed("imagine, adapted policies", agent.imagine_members, adapted)
        with torch.no_grad():
            post["logp_old"] = M.post_logp(agent.policy, adapted, post)
        g = timed("meta-gradient", meta_grad, theta, pre, post)
        w = post["w"].reshape(-1)
        obs = post["obs"].reshape(-1, post["obs"].shape[-1])[w > 0]
        states = obs.shape[0]
        fvp = M.gaussian_fvp(agent.policy, theta, obs, cfg.cg_damping)
        timed(
            f"natural step ({cfg.cg_iters} CG iterations)",
            M.natural_step,
            fvp,
            g,
            cfg.max_kl,
            cfg.cg_iters,
        )
        timed(
            "one policy forward pass over those states",
            functional_call,
            agent.policy,
            theta,
            (obs,),
        )
        timed("whole meta step (incl. line search)", agent.meta_step)
    rows = [f"| {k} | {statistics.median(v):.3f} |" for k, v in times.items()]
    write_report(
        [
            "# MB-MPO: one meta step, piece by piece (Hopper, steady state)",
            "",
            f"{stamp} Command: `python benchmarks/mbmpo_profile.py"
            f" --reps {args.reps}`. {cfg.n_imagined} imagined trajectories per member, K = "
            f"{agent.K}, horizon {task.horizon}; the Fisher runs over {states} post-update states. "
            "Medians of the timed meta steps; the pieces are the calls `MBMPO.meta_step` makes, "
            "timed one by one, so they add up to about the whole step minus the line search.",
            "",
            "| piece | s |",
            "|---|---|",
            *rows,
        ],
        args.out,
    )


if __name__ == "__main__":
    main()
