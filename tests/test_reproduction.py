"""The committed runs reproduce bit for bit on the machine that made them (issue 24).

Each case rebuilds a committed run from its ``config.yaml`` (algorithm, task, profile, seed and
the resolved config it recorded), trains it in this process for its first iterations, and
compares every logged value that is not a timing with the committed ``progress.csv``, exactly.

Floating-point results depend on the CPU's instruction set (AVX2 and AVX-512 kernels sum in
different orders). On a CPU other than the recorded one the test runs one iteration, checks
that its real batch (from the initial policy) matches to 1e-12, and skips naming both CPUs.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

import pytest
import torch
import yaml

from mbpge.algorithms import ALGORITHMS
from mbpge.config import config_from_dict
from mbpge.experiments.runs import ALGO_VARIANTS
from mbpge.hardware import describe
from mbpge.tasks import make_task

RESULTS = Path(__file__).resolve().parents[1] / "results"
CASES = [  # (run folder under results/, iterations compared)
    ("paper/figure1/runs/Hopper/ppo/seed0", 24),
    ("paper/figure1/runs/Hopper/trpo/seed0", 10),
    ("paper/figure1/runs/Hopper/mbpge/seed0", 11),
    ("paper/figure1/runs/Hopper/mbmpo/seed0", 5),
    ("beyond/learned_heads/runs/Hopper/mbpge-learned/seed0", 5),
    # made on an AMD EPYC (AVX2): the exact check where those above are skipped
    ("beyond/screen_switches/runs/HalfCheetah/mbpge-rs/seed0", 5),
] + [  # the guard (benchmarks/record_guard.py): every algorithm and variant on every task,
    # compared for 2 of its 3 recorded iterations (MB-MPO's cost most: 1), to keep the suite short
    (str(f.parent.relative_to(RESULTS)), 1 if f.parts[-3] == "mbmpo" else 2)
    for f in sorted((RESULTS / "guard").glob("*/*/seed0/config.yaml"))
]
UNTIMED = ("time_", "wall_s")


def committed_rows(folder: Path, n: int) -> list[dict[str, float]]:
    with open(folder / "progress.csv") as f:
        rows = list(csv.DictReader(f))[:n]
    return [
        {k: float(v) for k, v in r.items() if v != "" and not k.startswith(UNTIMED)} for r in rows
    ]


def same(a: float, b: float) -> bool:
    return (math.isnan(a) and math.isnan(b)) or a == b


@pytest.mark.slow
@pytest.mark.parametrize(
    ("run", "iterations"),
    CASES,
    ids=[c[0].rsplit("/seed", 1)[0] for c in CASES],
)
def test_committed_run_reproduces_bit_for_bit(run: str, iterations: int):
    folder = RESULTS / run
    record = yaml.safe_load((folder / "config.yaml").read_text())
    expected = committed_rows(folder, iterations)
    assert len(expected) == iterations, f"{run} has fewer than {iterations} rows"
    cls = ALGORITHMS[ALGO_VARIANTS[record["algo"]][0]]  # a variant runs its algorithm
    task = make_task(record["task"], horizon=record["horizon"], profile=record["profile"])
    config = config_from_dict(cls.config_cls, record["config"])
    recorded, here = record["provenance"]["hardware"], describe(torch.device("cpu"))
    # elsewhere one iteration shows the same algorithm ran; the exact check needs the CPU
    n = iterations if recorded == here else 1
    threads = torch.get_num_threads()
    torch.set_num_threads(int(record["provenance"]["threads"]))
    try:
        agent = cls(task, config, seed=int(record["seed"]), profile=record["profile"])
        agent.learn(10**9, callback=lambda a, _: a.iteration < n)
    finally:
        torch.set_num_threads(threads)
    got = agent.history
    assert len(got) == n
    # the columns compared are the algorithm's own statistics, not only the counters
    assert len(set(expected[0]) & set(got[0])) >= 8
    if recorded != here:
        # the first real batch comes from the initial policy: equal but for the last bits
        for k in ("real_steps", "n_real", "return_real_mean", "length_real_mean"):
            if k in expected[0]:
                assert got[0][k] == pytest.approx(expected[0][k], rel=1e-12), k
        pytest.skip(f"recorded on {recorded}, this is {here}: the exact check needs that CPU")
    mismatches = [
        (i + 1, k, want[k], row[k])
        for i, (want, row) in enumerate(zip(expected, got, strict=True))
        for k in want
        if k in row and not same(float(row[k]), want[k])
    ]
    assert not mismatches, (
        f"{len(mismatches)} values differ, the first at iteration {mismatches[0][0]}: "
        f"{mismatches[0][1]} committed {mismatches[0][2]!r}, now {mismatches[0][3]!r}"
    )
