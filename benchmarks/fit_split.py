"""Where one refit of a dynamics model with learned reward and termination goes, ensemble by
ensemble, fp32 and bf16 side by side, and the fixed cost of one gradient step (what fitting
several ensembles in one step could save at most).

Data: InvertedDoublePendulum-v5 (no hand-written reward or termination: MBPGE learns both)
real transitions of a random Gaussian policy, ``--size`` of them. For each precision a model
with MBPGE's default config (``model.max_steps`` = 100, learned heads on) is fitted once, then
``--reps`` ordinary refits are timed; each refit is split into its ensembles by timing their
fits one after another on the same split (f0, the main second-order ensemble, the two heads).
The fixed cost of a step: the same trainer on an ensemble of one hidden unit layer of 8
(compute ~0), per step.

Run: python benchmarks/fit_split.py [--size 20000] [--reps 3]
Writes results/speed/fit_split/fit_split.md.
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
from mbpge.hardware import resolve_bf16
from mbpge.models import AnchoredEnsemble, DynamicsConfig, DynamicsModel
from mbpge.nets import GaussianPolicy

warnings.filterwarnings("ignore")


def dataset(task, size: int) -> TransitionDataset:
    env = task.make_env(seed=0)
    pol = GaussianPolicy(task.obs_dim, task.act_dim, generator=torch.Generator().manual_seed(0))
    D = TransitionDataset()
    D.add(
        collect_real(env, pol, np.random.default_rng(0), min_steps=size),
        task.action_low,
        task.action_high,
    )
    return D


def split_times(model: DynamicsModel, D: TransitionDataset) -> dict[str, float]:
    cfg, g = model.config, model.generator
    train, val = D.split(model.config.holdout_every)
    out = {}
    t = time.perf_counter()
    model.first.fit(*model.first_step_data(train), *model.first_step_data(val), cfg, g)
    out["f0"] = time.perf_counter() - t
    t = time.perf_counter()
    model.main.fit(*model.second_order_data(train), *model.second_order_data(val), cfg, g)
    out["main"] = time.perf_counter() - t
    t = time.perf_counter()
    model._fit_heads(train, val, None)
    out["heads (reward + termination)"] = time.perf_counter() - t
    t = time.perf_counter()
    model.fit(D)
    out["whole refit"] = time.perf_counter() - t
    return out


def step_overhead(bf16: bool, steps: int = 100) -> float:
    g = torch.Generator().manual_seed(0)
    ens = AnchoredEnsemble(19, 1, (8,), 5, 1e-5, "relu", g, "cpu", bf16=bf16)
    X, Y = torch.randn(20_000, 19, generator=g), torch.randn(20_000, 1, generator=g)
    opt = ens.make_optimizer(1e-3)
    ens.fit(X, Y, epochs=1, batch_size=256, generator=g, optimizer=opt, max_steps=20)
    t = time.perf_counter()
    ens.fit(X, Y, epochs=5, batch_size=256, generator=g, optimizer=opt, max_steps=steps)
    return (time.perf_counter() - t) / steps


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--size", type=int, default=20_000, help="real transitions in D")
    p.add_argument("--reps", type=int, default=3)
    p.add_argument("--out", type=Path, default=Path("results/speed/fit_split/fit_split.md"))
    p.add_argument(
        "--fp32-only",
        action="store_true",
        help="no bf16 column (on an AVX2-only CPU bf16 is ~12x slower and never the default)",
    )
    args = p.parse_args()
    torch.set_num_threads(1)
    stamp = measured_on("cpu")
    print(stamp)
    task = mbpge.make_task("InvertedDoublePendulum-v5")
    D = dataset(task, args.size)
    precisions = (False,) if args.fp32_only else (False, True)
    models = {}
    for bf16 in precisions:
        cfg = DynamicsConfig(max_steps=100, learn_reward=True, learn_termination=True, bf16=bf16)
        gen = torch.Generator().manual_seed(0)
        models[bf16] = DynamicsModel(task.obs_dim, task.act_dim, cfg, task.position_dims, gen)
        models[bf16].fit(D)  # the first fit, to early stopping: later fits are warm refits
    times: dict[bool, list[dict[str, float]]] = {b: [] for b in precisions}
    for _ in range(args.reps):  # precisions take turns: noise hits both alike
        for bf16, model in models.items():
            times[bf16].append(split_times(model, D))
    keys = list(times[False][0])
    med = {b: {k: statistics.median(r[k] for r in times[b]) for k in keys} for b in times}
    over = {b: step_overhead(b) for b in precisions}
    both = len(precisions) == 2
    lines = [
        "# One refit of a model with learned reward and termination, by ensemble",
        "",
        stamp,
        "",
        f"Command: `python benchmarks/fit_split.py --size {args.size} --reps {args.reps}"
        f"{'' if both else ' --fp32-only'}`. "
        f"InvertedDoublePendulum-v5, {len(D.transitions()[0])} real transitions of a random "
        "policy; MBPGE's default model (fast preset, heads 2 x 200, K = 5, 100 gradient steps "
        "per ensemble per refit). Medians of the timed refits, seconds.",
        "",
        "| part | fp32 | bf16 training | bf16 / fp32 |" if both else "| part | fp32 |",
        "|---|---|---|---|" if both else "|---|---|",
    ]
    for k in keys:
        row = f"| {k} | {med[False][k]:.3f} |"
        if both:
            row += f" {med[True][k]:.3f} | {med[True][k] / med[False][k]:.2f} |"
        lines.append(row)
    n_steps = 4 * 100
    default = resolve_bf16("auto") if both else False  # the precision 'auto' runs here
    name = "bf16" if default else "fp32"
    fixed = ", ".join(f"{'bf16' if b else 'fp32'} {over[b] * 1e3:.2f} ms" for b in precisions)
    lines += [
        "",
        f"Fixed cost of one gradient step (an ensemble of one hidden layer of 8): {fixed}. A "
        f"refit takes {n_steps} steps over its four ensembles; stepping them together could save "
        f"at most 3 of 4 fixed costs per step: {0.75 * n_steps * over[default]:.2f} s of a "
        f"{med[default]['whole refit']:.2f} s {name} refit (the precision `model.bf16=auto` "
        "picks here).",
    ]
    write_report(lines, args.out)


if __name__ == "__main__":
    main()
