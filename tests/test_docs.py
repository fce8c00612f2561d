"""Every code block of the README and docs/ runs, at small sizes, so that a documented call
cannot break (issue 52 item 26): the Python blocks are executed (with the names they take as
given defined first, and their step counts cut), the YAML blocks are read by what reads them
(a plan by ``read_plan``, a space by ``read_space``), and every ``mbpge`` command line is parsed
by the real parser; the cheap commands of docs/usage.md then run in order on a tiny run. The
expensive ones (``tune``, ``reproduce``, ``confirm``, Ray) are parsed here and run end to end
in their own tests (test_tune.py, test_launch.py, test_confirm.py)."""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
FENCE = re.compile(r"^```(\w*)\n(.*?)^```", re.S | re.M)

SMALL = {
    'profile="paper")': 'profile="paper", config=TINY_MBPGE)',
    "MBPGE(task, seed=0)": "MBPGE(task, TINY_MBPGE, seed=0)",
    "100_000": "300",
    "20_000": "300",
    "epochs=50": "epochs=2",
    "--steps 100000": "--steps 300",
    "--steps 20000": "--steps 300",
}
"""What is cut to run a block in seconds: real-step budgets, training epochs, and the agent a
block trains (a tiny config in place of the paper's, whose model fits take half a minute)."""

PRELUDE = """
import numpy as np, torch, mbpge
_task = mbpge.make_task("Hopper")
obs = _task.make_env(seed=0).reset(seed=0)[0]
action = np.zeros(_task.act_dim, dtype=np.float32)
next_obs = obs.copy()
in_dim, out_dim = 4, 2
X = np.random.default_rng(0).normal(size=(64, in_dim)).astype(np.float32)
Y = X[:, :out_dim] * 2.0
X_new = X[:5]
start_states = np.stack([obs] * 3).astype(np.float32)
TINY_MBPGE = mbpge.MBPGE.config_cls(
    n_r=3, ppo=mbpge.PPOConfig(hidden=(16,)),
    model=mbpge.models.DynamicsConfig(hidden=(16,), first_hidden=(8,), max_epochs=2),
)
"""
"""The names the blocks take as given (an observation, arrays to fit, start states)."""

NOT_MBPGE = ("make ", "ray start")
"""Shell lines that are not the library's commands (the Makefile's targets, Ray's own CLI)."""


def blocks(kind: str) -> list[tuple[str, str]]:
    """(``file:line``, text) of every fenced block of language ``kind`` in the docs."""
    out = []
    for doc in DOCS:
        text = doc.read_text()
        for m in FENCE.finditer(text):
            if m.group(1) == kind:
                line = text[: m.start()].count("\n") + 1
                out.append((f"{doc.relative_to(ROOT)}:{line}", m.group(2)))
    return out


def small(text: str) -> str:
    for big, cut in SMALL.items():
        text = text.replace(big, cut)
    return text


def command_lines() -> list[tuple[str, str]]:
    """Every shell line of the docs' ``bash`` (and unlabelled) blocks, continuations joined,
    comments and ``[optional]`` parts dropped."""
    out = []
    for where, text in blocks("bash") + blocks(""):
        for line in text.replace("\\\n", " ").splitlines():
            line = re.sub(r"\s+#.*$", "", line).strip()
            if line.startswith("mbpge ") or line.startswith(NOT_MBPGE):
                out.append((where, re.sub(r"\[[^\]]*\]", "", line).strip()))
    return out


def test_the_docs_have_the_blocks_this_test_runs():
    """The test reads what is there: a renamed fence or a new page still comes through."""
    assert len(blocks("python")) >= 4 and len(blocks("yaml")) >= 2
    assert sum(line.startswith("mbpge ") for _, line in command_lines()) >= 15


@pytest.mark.parametrize(("where", "code"), blocks("python"), ids=lambda x: str(x)[:40])
def test_every_python_block_runs(tmp_path, monkeypatch, where, code):
    monkeypatch.chdir(tmp_path)  # a block may save files (agent.save)
    namespace: dict = {}
    exec(compile(PRELUDE, "prelude", "exec"), namespace)
    exec(compile(small(code), where, "exec"), namespace)


@pytest.mark.parametrize(("where", "line"), command_lines(), ids=lambda x: str(x)[:60])
def test_every_command_line_parses(where, line):
    """Each documented ``mbpge`` line is accepted by the real parser (a renamed or removed flag
    fails here); the others are the known non-library commands."""
    from mbpge.cli import build_parser

    if line.startswith(NOT_MBPGE):
        return
    build_parser().parse_args(shlex.split(line)[1:])


def test_the_documented_plan_and_space_read_and_plan_valid_runs(tmp_path):
    from mbpge.cli import check_specs
    from mbpge.workflows.confirm import plan_specs, read_plan
    from mbpge.workflows.tune import read_space

    (plan,) = [t for w, t in blocks("yaml") if w.startswith("docs/plans.md")]
    (space,) = [t for w, t in blocks("yaml") if w.startswith("docs/tuning.md")]
    (tmp_path / "plan.yaml").write_text(plan)
    read_plan(tmp_path / "plan.yaml")
    check_specs(plan_specs(tmp_path / "plan.yaml"), "plan.yaml")  # every run of it would start
    (tmp_path / "space.yaml").write_text(space)
    assert set(read_space(tmp_path / "space.yaml", "mbpge-plus-nr5", "HalfCheetah", 1000)) == {
        "ppo.lr", "n_r", "ppo.init_std", "imagined_steps"
    }  # fmt: skip


RUN_HERE = ("train", "config", "evaluate", "plot", "diagnose")
"""The commands of docs/usage.md's block that run here, in its order, on its tiny run."""


@pytest.mark.slow
def test_the_usage_commands_run_in_order_on_a_tiny_run(tmp_path, monkeypatch, capsys):
    from mbpge.cli import main

    monkeypatch.chdir(tmp_path)
    lines = [small(line) for w, line in command_lines() if w.startswith("docs/usage.md")]
    ran = []
    for line in lines:
        args = shlex.split(line)[1:]
        if args[0] not in RUN_HERE or "--evaluations" in args or "--video" in args:
            continue  # the report needs evaluated runs; the video needs a GL backend
        if args[0] == "train" and "runs" not in args:
            continue  # the user-env examples (their own test: test_tasks.py)
        assert main(args) == 0, (line, capsys.readouterr().err)
        ran.append(args[0])
    assert ran == ["train", "config", "evaluate", "plot", "diagnose"]
