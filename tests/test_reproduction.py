"""The committed runs reproduce bit for bit on the machine kind that made them (issues 24, 42).

Each case rebuilds a committed run from its ``config.yaml`` (algorithm, task, profile, seed and
the resolved config it recorded), trains it in this process for its first iterations, and
compares every logged value that is not a timing with the committed ``progress.csv``, exactly
(:func:`project.replay.replay`).

Floating-point results depend on the CPU's kernels and the computing packages' versions. The
guard keeps one recording per CPU kind (``results/guard/<kind>/``); a case replays exactly
where a recording of this CPU and these versions exists. Elsewhere it runs the cross-CPU check
(the config reads back, one iteration logs the committed columns, the initial policy's first
action is the recorded one to rounding) and skips the exact check, naming what differs.
"""

from __future__ import annotations

import os
import shutil
from collections import defaultdict
from pathlib import Path

import pytest
import yaml

from conftest import RESULTS
from mbpge.running.run_folder import RunFolder
from project.replay import (
    ReplayMismatch,
    conditions_here,
    differing_conditions,
    replay,
)

GUARD = RESULTS / "guard"
SINGLE = [  # (run folder under results/, iterations compared): one recording each
    ("paper/figure1/runs/Hopper/ppo/seed0", 24),
    ("paper/figure1/runs/Hopper/trpo/seed0", 10),
    ("paper/figure1/runs/Hopper/mbpge/seed0", 11),
    ("paper/figure1/runs/Hopper/mbmpo/seed0", 5),
    ("beyond/learned_heads/runs/Hopper/mbpge-learned/seed0", 5),
    ("beyond/screen_switches/runs/HalfCheetah/mbpge-rs/seed0", 5),
]


def record_of(folder: Path) -> dict:
    return RunFolder(folder).read_record()


def guard_cases() -> dict[str, list[Path]]:
    """``task/label`` -> its recordings, one per CPU kind (project/record_guard.py)."""
    cases: dict[str, list[Path]] = defaultdict(list)
    for f in sorted(GUARD.glob("*/*/*/seed0/config.yaml")):
        cases[f"{f.parts[-4]}/{f.parts[-3]}"].append(f.parent)
    return dict(cases)


def choose(folders: list[Path], here: dict) -> Path:
    """The recording made under this process's conditions, else the first."""
    return next((f for f in folders if not differing_conditions(record_of(f), here)), folders[0])


FULL = os.environ.get("MBPGE_GUARD") == "full"
"""``make guard`` (MBPGE_GUARD=full) replays every recorded case; ``make test`` the
representative subset of :func:`representative` (the suite's 10 minutes)."""


def representative(cases: list[str]) -> list[str]:
    """One ``task/label`` case per label, each label on the task used least so far (ties: the
    first in sorted order), so that every algorithm and variant replays and the tasks rotate."""
    by_label: dict[str, list[str]] = defaultdict(list)
    for case in sorted(cases):
        task, label = case.split("/", 1)
        by_label[label].append(task)
    used: dict[str, int] = defaultdict(int)
    chosen = []
    for label, tasks in sorted(by_label.items()):
        task = min(tasks, key=lambda t: (used[t], t))
        used[task] += 1
        chosen.append(f"{task}/{label}")
    return chosen


GUARD_CASES = guard_cases()
REPLAYED = list(GUARD_CASES) if FULL else representative(list(GUARD_CASES))
CASES = [(RESULTS / run, n, run.rsplit("/seed", 1)[0]) for run, n in SINGLE] + [
    # compared for 2 of their 3 recorded iterations (MB-MPO's cost most: 1), to keep it short
    (GUARD_CASES[case], 1 if case.endswith("/mbmpo") else 2, f"guard/{case}")
    for case in REPLAYED
]


def test_the_representative_subset_replays_every_label_and_rotates_the_tasks():
    cases = ["A/x", "B/x", "A/y", "B/y", "C/y", "A/z"]
    assert representative(cases) == ["A/x", "B/y", "A/z"]
    chosen = representative(list(GUARD_CASES))
    labels = {c.split("/", 1)[1] for c in GUARD_CASES}
    assert sorted(c.split("/", 1)[1] for c in chosen) == sorted(labels)
    tasks = [c.split("/", 1)[0] for c in chosen]
    assert max(tasks.count(t) for t in tasks) - min(tasks.count(t) for t in set(tasks)) <= 1


@pytest.mark.slow
@pytest.mark.parametrize(("where", "iterations"), [c[:2] for c in CASES], ids=[c[2] for c in CASES])
def test_committed_run_reproduces_bit_for_bit(where, iterations: int):
    folder = choose(where, conditions_here()) if isinstance(where, list) else where
    outcome = replay(folder, iterations)
    if not outcome.exact:
        pytest.skip(f"cross-CPU check passed; exact check skipped: {'; '.join(outcome.reasons)}")
    assert outcome.iterations == iterations


def test_the_guard_holds_a_recording_per_cpu_kind_with_fingerprints():
    cases = guard_cases()
    kinds = {f.parts[-4] for folders in cases.values() for f in folders}
    assert len(kinds) >= 2, f"recordings of {sorted(kinds)} only"
    for case, folders in cases.items():
        assert len(folders) == len(kinds), f"{case} lacks a recording on some kind"
        for f in folders:
            record = record_of(f)
            assert record["guard"]["first_action"], f
            assert set(record["provenance"]["versions"]) >= {"torch", "numpy", "mujoco"}


def copy_case(folder: Path, tmp_path: Path, change) -> Path:
    """A copy of a committed case whose ``config.yaml`` ``change(record)`` edited."""
    dst = tmp_path / "case"
    shutil.copytree(folder, dst)
    record = record_of(dst)
    change(record)
    (dst / "config.yaml").write_text(yaml.safe_dump(record, sort_keys=False))
    return dst


SMALL = GUARD / "amd-epyc-avx2" / "Swimmer" / "ppo" / "seed0"  # one cheap iteration


@pytest.mark.slow
def test_another_cpu_runs_the_cross_cpu_check_and_says_why_it_skips(tmp_path):
    record = record_of(SMALL)
    other = {**conditions_here(), "hardware": "Some Other CPU (AVX2; torch 2.13.0+cpu)"}
    outcome = replay(SMALL, 2, here=other)
    assert not outcome.exact and outcome.iterations == 1
    assert outcome.reasons[0] == (
        f"recorded on {record['provenance']['hardware']}, this is Some Other CPU (AVX2; torch "
        "2.13.0+cpu)"
    )

    # the cross-CPU check can fail: a first action off by more than rounding
    def nudge(r):
        r["guard"]["first_action"][0] += 1e-3

    with pytest.raises(ReplayMismatch, match="first action differs"):
        replay(copy_case(SMALL, tmp_path, nudge), 2, here=other)


def test_a_version_difference_is_named():
    record = record_of(SMALL)
    here = conditions_here()
    mine = {"hardware": record["provenance"]["hardware"],
            "versions": {**record["provenance"]["versions"], "mujoco": "9.9.9"}}  # fmt: skip
    assert differing_conditions(record, mine) == [
        f"mujoco {record['provenance']['versions']['mujoco']} recorded, 9.9.9 here"
    ]
    assert set(here["versions"]) == {"torch", "numpy", "gymnasium", "mujoco"}


@pytest.mark.slow
def test_the_exact_check_fails_on_a_changed_value(tmp_path):
    folders = guard_cases()["Swimmer/ppo"]
    folder = choose(folders, conditions_here())
    if differing_conditions(record_of(folder), conditions_here()):
        pytest.skip("no recording of this CPU and these versions: the exact check cannot run")
    dst = copy_case(folder, tmp_path, lambda r: None)
    lines = (dst / "progress.csv").read_text().splitlines()
    header = lines[0].split(",")
    row = lines[1].split(",")
    i = header.index("return_real_mean")
    row[i] = repr(float(row[i]) + 1e-9)
    (dst / "progress.csv").write_text("\n".join([lines[0], ",".join(row), *lines[2:]]) + "\n")
    with pytest.raises(ReplayMismatch, match="return_real_mean"):
        replay(dst, 2)
