"""Record the bit-for-bit guard: the first iterations of every algorithm and named variant on
every paper task (and the learned heads), on this CPU, as run folders that
``tests/test_reproduction.py`` replays and compares value for value (issue 33).

Each case is a run made as ``mbpge train`` would make it (the same config resolution and
record), stopped after ``--iterations`` iterations; only its ``config.yaml`` (with provenance:
commit, CPU, versions, threads, and under ``guard`` the initial policy's first action) and
``progress.csv`` are kept. Record it from a clean tree, before a refactor, with the versions of
``constraints.txt``; each CPU kind gets its own folder ``results/guard/<cpu kind>/``, and a CPU
with no recording of its own runs the cross-CPU check and skips the exact one.

Run: python -m project.record_guard [--out results/guard/<this CPU's kind>] [--iterations 3]
     python -m project.record_guard --fingerprint FOLDER...  (add ``guard.first_action``)
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

import torch
import yaml

from mbpge.callbacks import CSVLogger
from mbpge.hardware import cpu_kind, describe
from mbpge.running.provenance import provenance
from mbpge.running.run_folder import RunFolder
from mbpge.running.spec import RunSpec, plain, resolve_run
from project.replay import first_action, rebuild

TASKS = ("Hopper", "Walker2d", "HalfCheetah", "Swimmer", "Ant")
ALGOS = ("ppo", "trpo", "mbmpo", "mbpge", "mbpge-det", "mbpge-plus", "mbpge-plus-fm4-cap14")
LEARNED = {"model": {"learn_reward": True, "learn_termination": True}}
CASES = [(a, t, None, {}) for t in TASKS for a in ALGOS] + [
    ("mbpge", "Hopper", "mbpge-learned", LEARNED),  # learned reward and termination heads
    ("mbpge", "InvertedDoublePendulum-v5", None, {}),  # a bare id: heads learned, own horizon
]
"""(algo, task, label, overrides) of every guard case."""


def record_case(algo: str, task: str, label: str | None, overrides: dict, out: Path,
                iterations: int) -> Path:  # fmt: skip
    plan = resolve_run(RunSpec(algo, task, seed=0, steps=10**9, label=label, overrides=overrides))
    agent = plan.new_agent()
    action = first_action(agent)
    agent.learn(10**9, callback=lambda a, _: a.iteration < iterations)
    folder = out / task / plan.record["label"] / "seed0"
    folder.mkdir(parents=True, exist_ok=True)
    record = {**plan.record, "steps": agent.real_steps, "provenance": provenance("cpu")}
    record["config"] = plain(dataclasses.asdict(plan.config))
    record["guard"] = {"first_action": action, "first_action_on": describe("cpu")}
    (folder / "config.yaml").write_text(yaml.safe_dump(record, sort_keys=False))
    CSVLogger(folder / "progress.csv", agent.history)
    return folder


def add_fingerprint(folder: Path) -> None:
    """Add ``guard.first_action`` (computed here: it holds on any CPU to rounding) to a
    record made before records carried it."""
    record = RunFolder(folder).read_record()
    record["guard"] = {"first_action": first_action(rebuild(record)),
                       "first_action_on": describe("cpu")}  # fmt: skip
    (folder / "config.yaml").write_text(yaml.safe_dump(record, sort_keys=False))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", default=f"results/guard/{cpu_kind()}")
    p.add_argument("--iterations", type=int, default=3)
    p.add_argument("--fingerprint", nargs="+", metavar="FOLDER", help="only add first actions")
    a = p.parse_args()
    torch.set_num_threads(1)
    if a.fingerprint:
        for folder in a.fingerprint:
            add_fingerprint(Path(folder))
        return
    for algo, task, label, overrides in CASES:
        print(record_case(algo, task, label, overrides, Path(a.out), a.iterations), flush=True)


if __name__ == "__main__":
    main()
