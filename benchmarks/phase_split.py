"""Where an MBPGE iteration's time goes at 1000-step episodes, beside SB3 SAC on the same CPU.

For each form: ``--warmup`` iterations (so that D and the policy are past their first steps),
then ``--iterations`` timed ones; the median seconds of collect / model fit / imagine / update
per iteration and the seconds per 10k real steps of the timed ones (one torch thread). SB3 SAC
(the zoo's values) is timed on the same task after its ``learning_starts``: seconds per 10k real
steps of ``--sac-steps`` steps, one gradient step each. One process, one after another: the
ratios compare; the seconds are this machine's.

    python benchmarks/phase_split.py --task Hopper --forms mbpge-plus-nr5 \
        mbpge-plus-nr5:updates_per_iteration=4,imagined_steps=20000,model_refit_every=2000
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

import mbpge
from mbpge.algorithms import ALGO_VARIANTS
from mbpge.cli import parse_set
from mbpge.hardware import describe
from mbpge.reporting.tables import markdown_table
from mbpge.running.spec import run_config

PHASES = ("collect", "model_fit", "imagine", "update")


def time_form(form: str, task: str, warmup: int, iterations: int, seed: int) -> list[str]:
    algo, _, sets = form.partition(":")
    overrides = parse_set(sets.split(",")) if sets else {}
    cls, config = run_config(algo, overrides, task, horizon=1000)
    agent = cls(mbpge.make_task(task, horizon=1000), config, seed=seed)
    for _ in range(warmup):
        agent.iterate()
    rows, t0, steps0 = [], time.perf_counter(), agent.real_steps
    for _ in range(iterations):
        rows.append(agent.iterate())
    wall, steps = time.perf_counter() - t0, agent.real_steps - steps0
    med = [np.median([r[f"time_{p}_s"] for r in rows]) for p in PHASES]
    per_10k = f"{wall / steps * 1e4:.0f}"
    return [form, *(f"{m:.2f}" for m in med), f"{steps / iterations:.0f}", per_10k]


def time_sac(task: str, steps: int, seed: int) -> list[str]:
    from stable_baselines3 import SAC

    from mbpge.running.peers import ZOO

    env = mbpge.make_task(task, horizon=1000).make_env(seed=seed)
    hp = dict(ZOO["sb3-sac"][task])
    model = SAC("MlpPolicy", env, seed=seed, **hp)
    model.learn(hp.get("learning_starts", 100) + 100)  # past learning_starts: every step trains
    t0 = time.perf_counter()
    model.learn(steps, reset_num_timesteps=False)
    wall = time.perf_counter() - t0
    return ["sb3-sac", "-", "-", "-", "-", "-", f"{wall / steps * 1e4:.0f}"]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--task", default="Hopper")
    p.add_argument("--forms", nargs="+", default=["mbpge-plus-nr5"],
                   help="ALGO or ALGO:key=value,key=value")  # fmt: skip
    p.add_argument("--warmup", type=int, default=5)
    p.add_argument("--iterations", type=int, default=5)
    p.add_argument("--sac-steps", type=int, default=2000, help="0: leave SB3 SAC out")
    p.add_argument("--seed", type=int, default=10)
    a = p.parse_args(argv)
    torch.set_num_threads(1)
    for form in a.forms:
        if form.partition(":")[0] not in ALGO_VARIANTS or form.startswith("sb3"):
            p.error(f"unknown form {form!r}; allowed: {', '.join(ALGO_VARIANTS)}")
    rows = [time_form(f, a.task, a.warmup, a.iterations, a.seed) for f in a.forms]
    if a.sac_steps:
        rows.append(time_sac(a.task, a.sac_steps, a.seed))
    header = ["form", *(f"{ph} s (median)" for ph in PHASES), "real steps / iteration"]
    header.append("s per 10k real steps")
    print(f"{a.task}, 1000-step episodes; {describe()}; one torch thread; warmup {a.warmup}, "
          f"timed {a.iterations} iterations; SB3 SAC {a.sac_steps} steps\n")  # fmt: skip
    print(markdown_table(header, rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
