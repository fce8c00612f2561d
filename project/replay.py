"""Replaying a committed run: the bit-for-bit guard of ``tests/test_reproduction.py``.

A committed run folder (``config.yaml`` with its provenance, ``progress.csv``) is rebuilt in
this process and trained for its first iterations. Floating-point results are exact only under
the conditions they were recorded in: the same CPU kind (AVX2, AVX-512 and AMX kernels sum in
different orders, and contact-rich simulators amplify the last bits) and the same versions of
the packages that compute (:data:`REPLAY_PACKAGES`). :func:`replay` compares every logged value
exactly where those conditions hold; elsewhere it checks only what holds on any CPU
(:func:`cross_cpu_check`) and says which condition differs.
"""

from __future__ import annotations

import csv
import dataclasses
import math
from pathlib import Path
from typing import Any

import numpy as np
import torch

from mbpge.algorithms import ALGO_VARIANTS, ALGORITHMS
from mbpge.algorithms.base import Algorithm
from mbpge.config import config_from_dict
from mbpge.hardware import describe
from mbpge.running.provenance import versions
from mbpge.running.run_folder import RunFolder
from mbpge.running.spec import plain
from mbpge.tasks import make_task

REPLAY_PACKAGES = ("torch", "numpy", "gymnasium", "mujoco")
"""The packages whose versions an exact replay needs (they compute); ``constraints.txt`` pins
the ones the guard was recorded with."""
UNTIMED = ("time_", "wall_s")
FIRST_ACTION_TOL = 1e-5
"""One forward pass of the initial policy in float32 on another CPU differs from the recorded
one by rounding alone (~1e-7 relative); 1e-5 absolute passes that and fails any other
initialisation, seeding or network."""


class ReplayMismatch(AssertionError):
    """A committed run does not replay: the message names the first differing value."""


@dataclasses.dataclass
class Outcome:
    """What a replay did: ``exact`` (every value compared) or, where the conditions differ,
    the cross-CPU check with ``reasons`` naming each difference."""

    exact: bool
    iterations: int
    reasons: list[str]


def committed_rows(folder: Path, n: int) -> list[dict[str, float]]:
    """The first ``n`` rows of ``progress.csv``, timings left out."""
    with open(RunFolder(folder).progress_path) as f:
        rows = list(csv.DictReader(f))[:n]
    return [
        {k: float(v) for k, v in r.items() if v != "" and not k.startswith(UNTIMED)} for r in rows
    ]


def conditions_here() -> dict[str, Any]:
    """The CPU line and the computing packages' versions of this process."""
    found = versions()
    return {"hardware": describe("cpu"), "versions": {k: found[k] for k in REPLAY_PACKAGES}}


def differing_conditions(record: dict[str, Any], here: dict[str, Any]) -> list[str]:
    """Why an exact replay of ``record`` cannot run ``here`` (empty: it can)."""
    prov = record.get("provenance") or {}
    reasons = []
    if prov.get("hardware") != here["hardware"]:
        reasons.append(f"recorded on {prov.get('hardware')}, this is {here['hardware']}")
    recorded = prov.get("versions") or {}
    for name in REPLAY_PACKAGES:
        if recorded.get(name) != here["versions"].get(name):
            reasons.append(f"{name} {recorded.get(name)} recorded, {here['versions'][name]} here")
    return reasons


def rebuild(record: dict[str, Any]) -> Algorithm:
    """A new agent of the recorded run (a variant runs its algorithm with the recorded
    config)."""
    cls = ALGORITHMS[ALGO_VARIANTS[record["algo"]][0]]
    task = make_task(record["task"], horizon=record["horizon"], profile=record["profile"])
    config = config_from_dict(cls.config_cls, record["config"])
    return cls(task, config, seed=int(record["seed"]), profile=record["profile"])


def first_action(agent: Algorithm) -> list[float]:
    """The initial policy's mean action at the first observation of a fresh env of the run's
    seed: a fingerprint of seeding, initialisation and the network that holds on any CPU to
    float rounding (:data:`FIRST_ACTION_TOL`)."""
    env = agent.task.make_env(seed=agent.seed)
    obs, _ = env.reset()
    env.close()
    return [float(x) for x in np.asarray(agent.predict(obs, deterministic=True)).ravel()]


def train_iterations(record: dict[str, Any], n: int) -> tuple[Algorithm, list[float]]:
    """The rebuilt agent after ``n`` iterations on the recorded thread count, and its
    :func:`first_action` before training."""
    threads = torch.get_num_threads()
    torch.set_num_threads(int(record["provenance"]["threads"]))
    try:
        agent = rebuild(record)
        action = first_action(agent)
        agent.learn(10**9, callback=lambda a, _: a.iteration < n)
    finally:
        torch.set_num_threads(threads)
    if len(agent.history) != n:
        raise ReplayMismatch(f"{len(agent.history)} iterations ran, {n} were asked")
    return agent, action


def flat(d: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """A nested config as dotted keys."""
    out: dict[str, Any] = {}
    for k, v in d.items():
        out.update(flat(v, f"{prefix}{k}.") if isinstance(v, dict) else {f"{prefix}{k}": v})
    return out


def same(a: float, b: float) -> bool:
    return (math.isnan(a) and math.isnan(b)) or a == b


def exact_check(expected: list[dict[str, float]], got: list[dict[str, float]]) -> None:
    mismatches = [
        (i + 1, k, want[k], row[k])
        for i, (want, row) in enumerate(zip(expected, got, strict=True))
        for k in want
        if k in row and not same(float(row[k]), want[k])
    ]
    if mismatches:
        i, k, want, now = mismatches[0]
        raise ReplayMismatch(
            f"{len(mismatches)} values differ, the first at iteration {i}: {k} committed "
            f"{want!r}, now {now!r}"
        )


def cross_cpu_check(
    record: dict[str, Any], expected: list[dict[str, float]], got: list[dict[str, float]],
    action: list[float],
) -> None:  # fmt: skip
    """What a replay shows on any CPU: the record's config reads back as it was written, the
    first iteration logs the committed columns, and the initial policy's first action is the
    recorded one to rounding (where the record holds it). Returns, or raises
    :class:`ReplayMismatch`."""
    cls = ALGORITHMS[ALGO_VARIANTS[record["algo"]][0]]
    config = flat(plain(dataclasses.asdict(config_from_dict(cls.config_cls, record["config"]))))
    # keys added since read back at their defaults, removed ones are gone (config.REMOVED)
    changed = [k for k, v in flat(record["config"]).items() if k in config and config[k] != v]
    if changed:
        raise ReplayMismatch(f"the recorded config does not read back as written: {changed}")
    logged = {k for k in got[0] if not k.startswith(UNTIMED)}
    if set(expected[0]) != logged:
        missing, extra = set(expected[0]) - logged, logged - set(expected[0])
        raise ReplayMismatch(
            f"logged columns differ: missing {sorted(missing)}, new {sorted(extra)}"
        )
    recorded = (record.get("guard") or {}).get("first_action")
    if recorded is not None:
        diff = float(np.max(np.abs(np.asarray(recorded) - np.asarray(action))))
        if len(recorded) != len(action) or diff > FIRST_ACTION_TOL:
            raise ReplayMismatch(
                f"the initial policy's first action differs from the recorded one by {diff:.3g} "
                f"(> {FIRST_ACTION_TOL}): another initialisation, seeding or network"
            )


def replay(folder: str | Path, iterations: int, here: dict[str, Any] | None = None) -> Outcome:
    """Replay the committed run in ``folder``: exactly for ``iterations`` iterations where the
    recorded CPU and :data:`REPLAY_PACKAGES` versions are ``here`` (default: this process's),
    else one iteration with :func:`cross_cpu_check`. Raises :class:`ReplayMismatch`."""
    folder = Path(folder)
    record = RunFolder(folder).read_record()
    expected = committed_rows(folder, iterations)
    if len(expected) != iterations:
        raise ReplayMismatch(f"{folder} has {len(expected)} rows, fewer than {iterations}")
    reasons = differing_conditions(record, here or conditions_here())
    n = 1 if reasons else iterations
    agent, action = train_iterations(record, n)
    got = agent.history
    # the columns compared are the algorithm's own statistics, not only the counters
    if len(set(expected[0]) & set(got[0])) < 8:
        raise ReplayMismatch(f"only {sorted(set(expected[0]) & set(got[0]))} are compared")
    if reasons:
        cross_cpu_check(record, expected, got, action)
    else:
        exact_check(expected, got)
    return Outcome(exact=not reasons, iterations=n, reasons=reasons)
