"""What one warm-started, step-capped refit of MBPGE's dynamics model costs as D grows, piece by
piece: the gradient steps (constant: ``model.max_steps`` per ensemble), and the passes over
all of D or its hold-out split (which grow with |D|).

Data: Hopper trajectories from a PPO policy trained for ``--ppo-steps`` real steps (episodes
of a learning agent's length, so |D| / trajectories is realistic), up to the largest
``--sizes``. For each size, a fresh model with the task's default MBPGE model config is fitted
once (capped at ``--first-steps``, to start from trained weights). Then ``--reps`` ordinary
refits are timed per size, the sizes taking turns (one refit each per round); each is the call
``MBPGE`` makes every iteration, ``model.fit(D)``. The pieces come from one more refit under
cProfile (cumulative time of the named functions; profiling adds a little overhead, so the
pieces are shown as shares of that profiled refit).

Run: python benchmarks/refit_cost.py [--sizes 25000 100000 200000 400000] [--reps 3]
Writes results/speed/refit_cost/refit_cost.md.
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import statistics
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import torch

import mbpge
from benchlib import measured_on, write_report
from mbpge.collect import collect_real
from mbpge.data import TransitionDataset
from mbpge.hardware import resolve_bf16
from mbpge.models import DynamicsModel

warnings.filterwarnings("ignore")

# (label, file suffix, function name, only when called by): cumulative times from the profile
PIECES = [
    ("gradient steps (forward, backward, Adam)", "ensemble.py", "fit", None),
    ("hold-out MSE (GL start + end of fit)", "ensemble.py", "member_mse", None),
    ("calibration on the hold-out (incl. its inputs)", "dynamics.py", "calibration", None),
    ("normaliser mean/std over D", "dynamics.py", "update", None),
    # calibration assembles the hold-out's inputs again: counted there, not here
    ("assemble inputs from D (concat + tensors)", "dynamics.py", "second_order_data", "fit"),
    ("assemble f0 inputs from D", "dynamics.py", "first_step_data", None),
    ("hold-out split", "dynamics.py", "_split", None),
    ("per-member shuffles (argsort)", "~", "<built-in method torch.argsort>", None),
]


def cumulative(stats: pstats.Stats, suffix: str, name: str, caller: str | None = None) -> float:
    """Cumulative seconds of the outermost function ``name`` defined in a file ending in
    ``suffix`` (dynamics.py has two ``fit``: the model's, which calls each head's); with
    ``caller``, only the calls made by functions of that name."""
    times = []
    for (file, _, func), (_, _, _, ct, callers) in stats.stats.items():
        if func == name and file.endswith(suffix):
            if caller is not None:
                ct = sum(c[3] for (_, _, f), c in callers.items() if f == caller)
            times.append(ct)
    return max(times, default=0.0)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--task", default="Hopper")
    p.add_argument("--sizes", type=int, nargs="+", default=[25_000, 100_000, 200_000, 400_000])
    p.add_argument("--ppo-steps", type=int, default=20_000)
    p.add_argument("--first-steps", type=int, default=300)
    p.add_argument("--reps", type=int, default=3)
    p.add_argument("--out", type=Path, default=Path("results/speed/refit_cost/refit_cost.md"))
    args = p.parse_args()
    if sorted(args.sizes) != args.sizes or args.sizes[0] < 1000:
        p.error("--sizes must be increasing and each >= 1000 real transitions")
    torch.set_num_threads(1)
    stamp = measured_on()  # before any work: the load average is that of other processes
    task = mbpge.make_task(args.task)
    cfg = mbpge.MBPGE.default_config(args.task).model
    cfg.bf16 = resolve_bf16(cfg.bf16)
    agent = mbpge.PPO(task, seed=0).learn(args.ppo_steps)
    trajs = collect_real(
        agent.env, agent.policy, np.random.default_rng(0), min_steps=args.sizes[-1]
    )
    lengths = np.cumsum([len(t) for t in trajs])
    print(f"{stamp}\ncollected {lengths[-1]} transitions in {len(trajs)} episodes", flush=True)

    setups = []  # (D, model) per size, each model fitted once from scratch
    for n in args.sizes:
        D = TransitionDataset()
        D.add(trajs[: int(np.searchsorted(lengths, n)) + 1], task.action_low, task.action_high)
        model = DynamicsModel(
            task.obs_dim,
            task.act_dim,
            cfg,
            task.position_dims,
            torch.Generator().manual_seed(0),
            obs_bounds=(task.obs_low, task.obs_high),
        )
        model.fit(D, max_steps=args.first_steps)
        setups.append((D, model))
    # sizes take turns, one refit each per round, so that machine noise hits them alike
    times: list[list[float]] = [[] for _ in setups]
    for _ in range(args.reps):
        for (D, model), ts in zip(setups, times, strict=True):
            t0 = time.perf_counter()
            model.fit(D)
            ts.append(time.perf_counter() - t0)
    rows = []
    for (D, model), ts in zip(setups, times, strict=True):
        prof = cProfile.Profile()
        prof.enable()
        model.fit(D)
        prof.disable()
        stats = pstats.Stats(prof)
        whole = cumulative(stats, "dynamics.py", "fit")
        shares = {piece[0]: cumulative(stats, *piece[1:]) / whole for piece in PIECES}
        # the trainer's own time includes its hold-out passes and shuffles: report them apart
        shares[PIECES[0][0]] -= shares[PIECES[1][0]] + shares[PIECES[-1][0]]
        rows.append((len(D), D.n_trajectories, statistics.median(ts), shares))
        print(f"|D| = {len(D)}: refit {rows[-1][2]:.2f} s", flush=True)

    base = rows[0][2]
    lines = [
        f"# One model refit as D grows ({args.task}, default MBPGE model)",
        "",
        f"Command: `python benchmarks/refit_cost.py {' '.join(sys.argv[1:])}`  ",
        stamp,
        "",
        f"Model: preset {cfg.preset}, K = {cfg.ensemble_size}, bf16 {cfg.bf16}, refits capped "
        f"at {cfg.max_steps} gradient steps per ensemble (main and f0), every "
        f"{cfg.holdout_every}th trajectory held out. Refit s: median of {args.reps} timed refits;"
        " sizes interleaved; the pieces are shares of one more, profiled refit.",
        "",
        "| real transitions in D | trajectories | refit s | x smallest D | "
        + " | ".join(piece[0] for piece in PIECES)
        + " | the rest |",
        "|---" * (5 + len(PIECES)) + "|",
    ]
    for n, k, s, shares in rows:
        lines.append(
            f"| {n:,} | {k:,} | {s:.2f} | {s / base:.2f} | "
            + " | ".join(f"{100 * shares[piece[0]]:.0f}%" for piece in PIECES)
            + f" | {100 * (1 - sum(shares.values())):.0f}% |"
        )
    write_report(lines, args.out)


if __name__ == "__main__":
    main()
