"""One TRPO update, ours vs sb3-contrib's, from the same weights on the same batch.

sb3-contrib TRPO collects 2048 Hopper steps; just before its ``train()`` the weights and the
rollout buffer are copied. The buffer is cut into trajectories at its episode starts (SB3 already
folded ``gamma * V(s_T)`` into the reward of a time-limit step, so those are given to us as
terminated; the last, cut piece bootstraps ``V`` of the next observation), our policy and value
nets get SB3's weights, and our ``TRPO.update`` runs on it. Printed: whether values and GAE agree,
and how far our policy step is from SB3's, per parameter group, for our default trust region and
for sb3-contrib's effective one (``max_kl = 0.01 * act_dim``, ``cg_damping = 0.1 * act_dim``:
sb3-contrib averages its KL over the action dimensions, see ``benchmarks/ppo_vs_sb3.py``).

Run (needs the bench extra): python benchmarks/trpo_step_vs_sb3.py [--seed 0]
Writes results/speed/trpo_vs_sb3/trpo_step_vs_sb3.md.
"""

from __future__ import annotations

import argparse
import copy
from pathlib import Path

import numpy as np
import torch

import mbpge
from benchlib import measured_on, write_report
from mbpge.algorithms.trpo import gaussian_kl
from mbpge.data import Trajectory, TrajectoryBatch, gae

POLICY = ["mlp_extractor.policy_net.0", "mlp_extractor.policy_net.2", "action_net"]
VALUE = ["mlp_extractor.value_net.0", "mlp_extractor.value_net.2", "value_net"]


def sb3_one_update(task, seed: int):
    """Weights before/after one sb3-contrib TRPO update and the buffer it was computed on."""
    from stable_baselines3.common.monitor import Monitor

    from ppo_vs_sb3 import make_sb3  # this folder is on sys.path when run as a script

    model = make_sb3("trpo", Monitor(task.make_env(seed=seed)), seed)
    snap: dict = {}
    train = model.train

    def spy() -> None:
        rb = model.rollout_buffer
        snap["before"] = copy.deepcopy(model.policy.state_dict())
        snap["buffer"] = {
            k: getattr(rb, k)[:, 0].copy()
            for k in ("observations", "actions", "rewards", "episode_starts", "values", "log_probs")
        }
        snap["advantages"] = rb.advantages[:, 0].copy()
        snap["next_obs"], snap["next_start"] = (
            model._last_obs[0].copy(),
            model._last_episode_starts[0],
        )
        train()
        snap["after"] = copy.deepcopy(model.policy.state_dict())

    model.train = spy
    model.learn(model.n_steps)
    return snap


def buffer_to_trajectories(snap) -> list[Trajectory]:
    b = snap["buffer"]
    n = len(b["rewards"])
    cuts = sorted(set([0, *np.flatnonzero(b["episode_starts"]).tolist(), n]))
    trajs = []
    for a, e in zip(cuts[:-1], cuts[1:], strict=True):
        open_end = e == n and not snap["next_start"]
        final = snap["next_obs"] if open_end else np.zeros_like(b["observations"][0])
        trajs.append(
            Trajectory(
                observations=np.concatenate([b["observations"][a:e], final[None]]).astype(float),
                actions=b["actions"][a:e].astype(float),
                rewards=b["rewards"][a:e].astype(float),
                log_probs=b["log_probs"][a:e].astype(float),
                terminated=not open_end,
                truncated=open_end,
                source="real",
            )
        )
    return trajs


def load_sb3_weights(agent, state) -> None:
    with torch.no_grad():
        for net, names in ((agent.policy.mu, POLICY), (agent.value.v, VALUE)):
            linears = [m for m in net if isinstance(m, torch.nn.Linear)]
            for lin, name in zip(linears, names, strict=True):
                lin.weight.copy_(state[name + ".weight"])
                lin.bias.copy_(state[name + ".bias"])
        agent.policy.log_std.copy_(state["log_std"])


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--out", type=Path, default=Path("results/speed/trpo_vs_sb3/trpo_step_vs_sb3.md")
    )
    args = p.parse_args()
    torch.set_num_threads(1)
    stamp = measured_on()  # before any work: the load average is that of other processes
    task = mbpge.make_task("Hopper")
    snap = sb3_one_update(task, args.seed)
    trajs = buffer_to_trajectories(snap)
    before, after = snap["before"], snap["after"]
    obs = torch.as_tensor(snap["buffer"]["observations"]).float()
    lines = [
        "# One TRPO update: mbpge vs sb3-contrib, same weights, same 2048-step Hopper batch",
        "",
        f"Command: `python benchmarks/trpo_step_vs_sb3.py --seed {args.seed}`  ",
        stamp,
        "",
    ]
    settings = {
        "ours, paper trust region (max_kl 0.01, damping 0.1)": {},
        f"ours, sb3-contrib's effective one (max_kl {0.01 * task.act_dim:g}, damping "
        f"{0.1 * task.act_dim:g})": dict(max_kl=0.01 * task.act_dim, cg_damping=0.1 * task.act_dim),
    }
    rows = []
    for label, kw in settings.items():
        agent = mbpge.TRPO(task, mbpge.TRPOConfig(init="orthogonal", **kw), seed=args.seed)
        load_sb3_weights(agent, before)
        batch = TrajectoryBatch.from_trajectories(trajs)
        with torch.no_grad():
            values = agent.value(batch.obs)
            adv, _ = gae(
                batch.rewards, values, batch.mask, batch.lengths, batch.bootstrap, 0.99, 0.95
            )
            dv = (values[:, :-1][batch.mask] - torch.as_tensor(snap["buffer"]["values"])).abs()
            da = (adv[batch.mask] - torch.as_tensor(snap["advantages"])).abs()
        agent.update(trajs)
        ours = {
            "log_std": agent.policy.log_std.detach(),
            **{
                f"{n}.weight": m.weight.detach()
                for n, m in zip(
                    POLICY,
                    [m for m in agent.policy.mu if isinstance(m, torch.nn.Linear)],
                    strict=True,
                )
            },
        }
        diffs = {
            k: float((v - after[k]).norm() / (after[k] - before[k]).norm()) for k, v in ours.items()
        }
        with torch.no_grad():
            mean_b = agent.policy.mu(obs)  # ours after the step
            kl_ours = gaussian_kl(
                mean_from(before, obs), before["log_std"], mean_b, agent.policy.log_std
            ).mean()
        rows.append((label, float(dv.max()), float(da.max()), diffs, float(kl_ours)))
    with torch.no_grad():
        kl_sb3 = gaussian_kl(
            mean_from(before, obs), before["log_std"], mean_from(after, obs), after["log_std"]
        ).mean()
    lines += [
        f"sb3-contrib's step has a true mean KL (summed over the {task.act_dim} action "
        f"dimensions) of {float(kl_sb3):.4f} with target_kl = 0.01.",
        "",
        "| our setting | max abs diff V | max abs diff GAE | rel. step diff: log_std "
        "| layer 1 W | layer 2 W | output W | true KL of our step |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for label, dv, da, d, kl in rows:
        lines.append(
            f"| {label} | {dv:.1e} | {da:.1e} | {d['log_std']:.4f} | "
            + " | ".join(f"{d[n + '.weight']:.4f}" for n in POLICY)
            + f" | {kl:.4f} |"
        )
    lines += [
        "",
        "rel. step diff = ||theta_ours - theta_sb3|| / ||theta_sb3 - theta_before|| after the "
        "update (0: the same step; what remains, ~1e-3 or less, comes from sb3-contrib "
        "starting CG at "
        "1e-4 * randn and its KL(new || old) in the line search).",
    ]
    write_report(lines, args.out)


def mean_from(state, obs: torch.Tensor) -> torch.Tensor:
    """The policy mean of an SB3 state dict: tanh MLP then the action head."""
    h = obs
    for name in POLICY[:-1]:
        h = torch.tanh(h @ state[name + ".weight"].T + state[name + ".bias"])
    return h @ state[POLICY[-1] + ".weight"].T + state[POLICY[-1] + ".bias"]


if __name__ == "__main__":
    main()
