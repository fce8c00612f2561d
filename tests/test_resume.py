"""Exact resume after a real SIGTERM, and checkpoints that are safe to open."""

from __future__ import annotations

import csv
import json
import os
import pickle
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

import mbpge
from conftest import FAULT, FAULTY, FaultyEnv, faulty_folder, faulty_run, files, tiny_train, untimed
from mbpge.checkpoint import CheckpointError, load_checkpoint
from mbpge.cli import main
from mbpge.running.run_folder import RunFolder

TINY = {
    "ppo": ["t_min=256", "hidden=[16]", "n_epochs=2"],
    "mbpge": [
        "n_r=4",
        "ppo.hidden=[16]",
        "ppo.n_epochs=2",
        "model.hidden=[32]",
        "model.first_hidden=[8]",
        "model.max_epochs=3",
        "model.max_steps=5",
    ],
}
STEPS = {"ppo": 20_000, "mbpge": 2_500}


def train_args(algo, out, *extra):
    return [
        "train",
        "--algo",
        algo,
        "--task",
        "Hopper",
        "--steps",
        str(STEPS[algo]),
        "--seed",
        "3",
        "--out",
        str(out),
        "--no-progress",
        "--checkpoint-every",
        "1000",
        *extra,
        "--set",
        *TINY[algo],
    ]


def progress_rows(folder: Path) -> list[dict]:
    with open(folder / "progress.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    return [
        {k: v for k, v in r.items() if k != "wall_s" and not k.startswith("time_")} for r in rows
    ]


@pytest.mark.slow
@pytest.mark.parametrize("algo", ["ppo", "mbpge"])
def test_sigterm_then_resume_is_exact(tmp_path, algo):
    # one go
    assert main(train_args(algo, tmp_path / "once")) == 0
    # a real process, killed with SIGTERM mid-run, then resumed
    env = {**os.environ, "PYTHONWARNINGS": "ignore"}
    proc = subprocess.Popen(
        [sys.executable, "-m", "mbpge.cli", *train_args(algo, tmp_path / "b")],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    folder_b = tmp_path / "b" / "Hopper" / algo / "seed3"
    deadline = time.time() + 120
    while time.time() < deadline:
        csv_path = folder_b / "progress.csv"
        if csv_path.exists() and len(csv_path.read_text().splitlines()) >= 4:
            break
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.02)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 128 + signal.SIGTERM, err.decode()[-2000:]
    assert not (folder_b / "summary.json").exists()
    killed_at = len(progress_rows(folder_b))
    assert 3 <= killed_at
    assert main(train_args(algo, tmp_path / "b", "--resume")) == 0
    folder_a = tmp_path / "once" / "Hopper" / algo / "seed3"
    rows_a, rows_b = progress_rows(folder_a), progress_rows(folder_b)
    assert len(rows_a) > killed_at  # the kill really was mid-run
    assert rows_a == rows_b
    a = load_checkpoint(folder_a / "checkpoints" / "latest.pt")
    b = load_checkpoint(folder_b / "checkpoints" / "latest.pt")
    for k in a["policy"]:
        torch.testing.assert_close(a["policy"][k], b["policy"][k], rtol=0, atol=0)
    for k in a["value"]:
        torch.testing.assert_close(a["value"][k], b["value"][k], rtol=0, atol=0)
    if algo == "mbpge":
        for k, v in a["extra"]["model"].items():
            torch.testing.assert_close(v, b["extra"]["model"][k], rtol=0, atol=0)


@pytest.mark.slow
def test_resume_refuses_other_config_and_rerun_keeps_data(tmp_path):
    args = train_args("ppo", tmp_path)
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "mbpge.cli",
            *args[: -len(TINY["ppo"]) - 1],
            "--steps",
            "100",
            "--set",
            *TINY["ppo"],
        ],
        capture_output=True,
    )
    assert proc.returncode == 0
    folder = tmp_path / "Hopper" / "ppo" / "seed3"
    (folder / "summary.json").unlink()  # make it look unfinished
    before = (folder / "progress.csv").read_text()
    assert main(train_args("ppo", tmp_path)) == 2  # no --resume: refused, nothing overwritten
    assert (folder / "progress.csv").read_text() == before
    other = [
        "train",
        "--algo",
        "ppo",
        "--steps",
        "300",
        "--seed",
        "3",
        "--out",
        str(tmp_path),
        "--no-progress",
        "--resume",
        "--set",
        "t_min=512",
        "hidden=[16]",
        "n_epochs=2",
    ]
    assert main(other) == 2
    assert (folder / "progress.csv").read_text() == before


def test_corrupted_checkpoint_clear_error_previous_survives(tmp_path):
    agent = mbpge.PPO("Hopper", mbpge.PPOConfig(t_min=64, hidden=(8,)), seed=0).learn(64)
    folder = RunFolder(tmp_path)
    folder.save_checkpoint(agent.state_dict())
    agent.learn(200)
    latest = folder.save_checkpoint(agent.state_dict())
    previous = tmp_path / "checkpoints" / "previous.pt"
    good_previous = previous.read_bytes()
    data = latest.read_bytes()
    latest.write_bytes(data[: len(data) // 2])  # truncated, as by a crash mid-copy
    with pytest.raises(CheckpointError, match="truncated, corrupted"):
        mbpge.PPO.load(latest)
    latest.write_bytes(b"\x00garbage" * 100)
    with pytest.raises(CheckpointError, match="cannot be read safely"):
        mbpge.PPO.load(latest)
    assert previous.read_bytes() == good_previous
    assert mbpge.PPO.load(previous).real_steps == agent.history[0]["real_steps"]
    with pytest.raises(CheckpointError, match="does not exist"):
        mbpge.PPO.load(tmp_path / "nope.pt")


class Evil:
    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


def test_crafted_checkpoint_does_not_run_code(tmp_path):
    marker = tmp_path / "pwned"
    path = tmp_path / "evil.pt"
    torch.save({"format": 1, "algo": "ppo", "payload": Evil(marker)}, path)
    with pytest.raises(CheckpointError):
        load_checkpoint(path)
    plain = tmp_path / "evil.pkl"
    plain.write_bytes(pickle.dumps(Evil(marker)))
    with pytest.raises(CheckpointError):
        load_checkpoint(plain)
    assert not marker.exists()


def test_finished_run_is_skipped_only_when_it_is_the_run_asked_for(tmp_path):
    def tiny(steps, *sets):
        return [
            "train",
            "--algo",
            "ppo",
            "--steps",
            str(steps),
            "--seed",
            "3",
            "--out",
            str(tmp_path),
            "--no-progress",
            "--set",
            *TINY["ppo"],
            *sets,
        ]

    assert main(tiny(300)) == 0
    folder = tmp_path / "Hopper" / "ppo" / "seed3"
    before = {f: (folder / f).read_text() for f in ("config.yaml", "progress.csv", "summary.json")}
    assert main(tiny(300)) == 0  # the same run: skipped, nothing rewritten
    assert main(tiny(600)) == 2  # more steps than the finished run had: refused
    assert main(tiny(300, "lr=1e-4")) == 2  # other settings: refused
    assert {f: (folder / f).read_text() for f in before} == before


@pytest.mark.slow
def test_resume_with_more_steps_extends_a_finished_run_exactly(tmp_path):
    """A finished run continued to more steps equals the longer run made in one go."""

    def args(out, steps, *extra):
        a = train_args("mbpge", out, *extra)
        a[a.index("--steps") + 1] = str(steps)
        return a

    half = STEPS["mbpge"] // 2
    assert main(args(tmp_path / "once", STEPS["mbpge"])) == 0
    assert main(args(tmp_path / "b", half)) == 0
    folder_b = tmp_path / "b" / "Hopper" / "mbpge" / "seed3"
    short = (folder_b / "summary.json").read_text()
    rows_short = progress_rows(folder_b)
    assert main(args(tmp_path / "b", STEPS["mbpge"])) == 2  # more steps without --resume: refused
    assert (folder_b / "summary.json").read_text() == short
    assert main(args(tmp_path / "b", STEPS["mbpge"], "--resume")) == 0
    assert (folder_b / f"summary_{half}.json").read_text() == short  # the shorter run's, kept
    folder_a = tmp_path / "once" / "Hopper" / "mbpge" / "seed3"
    rows_a, rows_b = progress_rows(folder_a), progress_rows(folder_b)
    assert len(rows_short) < len(rows_a)
    assert rows_a == rows_b
    a = load_checkpoint(folder_a / "checkpoints" / "latest.pt")
    b = load_checkpoint(folder_b / "checkpoints" / "latest.pt")
    for part in ("policy", "value"):
        for k in a[part]:
            torch.testing.assert_close(a[part][k], b[part][k], rtol=0, atol=0)
    for k, v in a["extra"]["model"].items():
        torch.testing.assert_close(v, b["extra"]["model"][k], rtol=0, atol=0)
    untimed = ("wall_s", "s_per_10k_real_steps", "provenance")
    summary_a, summary_b = (
        {k: v for k, v in json.loads((f / "summary.json").read_text()).items() if k not in untimed}
        for f in (folder_a, folder_b)
    )
    assert summary_a == summary_b


@pytest.mark.parametrize("log", ["progress.csv", "evaluations.csv"])
@pytest.mark.parametrize("damage", ["text in a field", "junk last row", "short junk row",
                                    "trailing comma"])  # fmt: skip
def test_resume_of_a_finished_run_rebuilds_a_log_the_reports_would_skip(
    tmp_path, caplog, log, damage
):
    """Issue 52 item 22: a row of the right length holding text passed as complete, so
    ``--resume`` said "nothing to do" and ``plot`` kept skipping the run; and a rebuilt
    evaluations.csv got no warning. Either log is now rebuilt, with a warning naming it."""
    run = ["train", "--algo", "ppo", "--task", "InvertedPendulum-v5", "--steps", "600",
           "--eval-every", "200", "--eval-episodes", "1", "--out", str(tmp_path), "--no-progress",
           "--set", *TINY["ppo"]]  # fmt: skip
    assert main(run) == 0
    path = tmp_path / "InvertedPendulum-v5" / "ppo" / "seed0" / log
    whole = path.read_text()
    header, first, *rest = whole.splitlines(keepends=True)
    if damage == "text in a field":
        path.write_text(header + "abc" + first[first.index(",") :] + "".join(rest))
    elif damage == "junk last row":
        path.write_text(whole + ",".join(["junk"] * len(header.split(","))) + "\n")
    elif damage == "short junk row":
        path.write_text(whole + "garbage,,x\n")
    else:
        path.write_text(whole[:-1] + ",\n")
    caplog.clear()
    assert main([*run, "--resume"]) == 0
    assert path.read_text() == whole
    assert f"{log} is missing or torn; rebuilt from the checkpoint" in caplog.text
    assert main(["plot", str(tmp_path), "--evaluations", "--out", str(tmp_path / "r")]) == 0


def test_an_iteration_that_overruns_the_stop_grace_is_dropped_and_resume_is_exact(
    tmp_path, monkeypatch, capsys
):
    """Issue 52 item 25: SIGTERM waited for the iteration in progress however long it took (57 s
    on a 1000-step model-based run). Past the grace it is dropped at once and the last
    checkpoint stands, from which --resume is exact."""
    import mbpge.running.training as training
    from mbpge.algorithms.ppo import PPO

    monkeypatch.setattr(training, "STOP_GRACE_S", 0.3)

    def args(out, *extra):
        return ["train", "--algo", "ppo", "--task", "Hopper", "--steps", "1500", "--seed", "3",
                "--out", str(out), "--no-progress", "--checkpoint-every", "2", *extra,
                "--set", *TINY["ppo"]]  # fmt: skip

    assert main(args(tmp_path / "once")) == 0
    iterate = PPO.iterate

    def overruns(self):
        row = iterate(self)
        if self.iteration == 2:  # the third iteration, after the checkpoint of the second
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(30)  # an iteration far longer than the grace
        return row

    monkeypatch.setattr(PPO, "iterate", overruns)
    capsys.readouterr()
    t0 = time.perf_counter()
    assert main(args(tmp_path / "b")) == 128 + signal.SIGTERM
    assert time.perf_counter() - t0 < 10
    err = capsys.readouterr().err
    assert "did not end within 0.3 s and was dropped; the last checkpoint (iteration 2," in err
    assert signal.getsignal(signal.SIGALRM) is signal.SIG_DFL  # the alarm handler is gone
    monkeypatch.setattr(PPO, "iterate", iterate)
    assert main(args(tmp_path / "b", "--resume")) == 0
    a, b = (tmp_path / x / "Hopper" / "ppo" / "seed3" for x in ("once", "b"))
    assert progress_rows(a) == progress_rows(b)
    pa = load_checkpoint(a / "checkpoints" / "latest.pt")["policy"]
    pb = load_checkpoint(b / "checkpoints" / "latest.pt")["policy"]
    for k in pa:
        torch.testing.assert_close(pa[k], pb[k], rtol=0, atol=0)


def test_a_torn_last_field_of_evaluations_is_rebuilt(tmp_path):
    run = tiny_train(tmp_path, "--steps", "600", "--eval-every", "200", "--eval-episodes", "1")
    assert main(run) == 0
    ev = tmp_path / "InvertedPendulum-v5" / "ppo" / "seed0" / "evaluations.csv"
    whole = ev.read_text()
    ev.write_text(whole[:-3])  # inside the last field of the last row
    assert main([*run, "--resume"]) == 0
    assert ev.read_text() == whole
    assert len(list(csv.DictReader(whole.splitlines()))) >= 2


@pytest.mark.parametrize("what", ["observation", "reward", "shape"])
def test_a_non_finite_env_output_stops_the_run_and_resume_is_exact(
    tmp_path, reference, capsys, what
):
    FAULT.update(at=FaultyEnv.steps + 700, what=what)
    assert main(faulty_run(tmp_path)) == 3
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and FAULTY in err[0] and what in err[0] and "step" in err[0], err
    folder = faulty_folder(tmp_path)
    assert not (folder / "summary.json").exists()
    state = load_checkpoint(folder / "checkpoints" / "latest.pt")
    assert 0 < state["real_steps"] < 700  # the last good checkpoint, before the fault
    for p in [*state["policy"].values(), *state["value"].values()]:
        assert torch.isfinite(p).all()
    assert main(faulty_run(tmp_path, 1000, "--resume")) == 0
    assert untimed(folder) == reference[1000]


def test_a_throwing_env_keeps_the_last_checkpoint_and_resume_is_exact(tmp_path, reference, capsys):
    """The env's own exception is one line naming the env, the error and where it was raised
    (QA, issue 52: a 46-line traceback), exit 3; the last checkpoint stays for --resume."""
    FAULT.update(at=FaultyEnv.steps + 700, what="raise")
    assert main(faulty_run(tmp_path)) == 3
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert f"env {FAULTY!r} raised RuntimeError: the simulator broke (" in err[0]
    assert "conftest.py:" in err[0] and "last checkpoint is kept" in err[0]
    assert not (faulty_folder(tmp_path) / "summary.json").exists()
    assert main(faulty_run(tmp_path, 1000, "--resume")) == 0
    assert untimed(faulty_folder(tmp_path)) == reference[1000]


def test_a_failed_extension_changes_nothing_and_then_extends_exactly(tmp_path, reference, capsys):
    shutil.copytree(reference["out"], tmp_path / "r", dirs_exist_ok=True)
    folder = faulty_folder(tmp_path / "r")
    ckpts = folder / "checkpoints"
    backup = {p.name: p.read_bytes() for p in ckpts.glob("*.pt")}
    for p in ckpts.glob("*.pt"):
        p.write_bytes(b"damaged")
    before = files(folder)
    assert main(faulty_run(tmp_path / "r", 2000, "--resume")) == 2
    assert "checkpoint" in capsys.readouterr().err
    assert files(folder) == before  # summary.json still there, not set aside
    for name, data in backup.items():
        (ckpts / name).write_bytes(data)
    assert main(faulty_run(tmp_path / "r", 2000, "--resume")) == 0
    assert untimed(folder) == reference[2000]
    assert (folder / "summary_1000.json").exists()


@pytest.mark.parametrize("damage", ["missing", "torn", "header only"])
def test_resume_of_a_finished_run_rebuilds_its_progress(tmp_path, reference, damage, capsys):
    shutil.copytree(reference["out"], tmp_path / "r", dirs_exist_ok=True)
    progress = faulty_folder(tmp_path / "r") / "progress.csv"
    whole = progress.read_text()
    if damage == "missing":
        progress.unlink()
    else:
        progress.write_text(whole[: len(whole) // 2] if damage == "torn" else whole.split("\n")[0])
    assert main(faulty_run(tmp_path / "r", 1000, "--resume")) == 0
    assert progress.read_text() == whole
    assert main(["plot", str(tmp_path / "r"), "--out", str(tmp_path / "c.png")]) == 0


def test_a_foreign_checkpoint_is_refused_and_the_run_resumes_exactly(tmp_path, reference, capsys):
    other = tmp_path / "other"
    assert main(faulty_run(other, 1000, "--set", "lr=1e-4")) == 0
    mine = tmp_path / "mine"
    shutil.copytree(reference["out"], mine, dirs_exist_ok=True)
    (faulty_folder(mine) / "summary.json").unlink()
    latest = faulty_folder(mine) / "checkpoints" / "latest.pt"
    own = latest.read_bytes()
    shutil.copy(faulty_folder(other) / "checkpoints" / "latest.pt", latest)
    before = files(faulty_folder(mine))
    assert main(faulty_run(mine, 1000, "--resume")) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "another run" in err[0] and "lr" in err[0]
    assert files(faulty_folder(mine)) == before
    latest.write_bytes(own)
    assert main(faulty_run(mine, 1000, "--resume")) == 0
    assert untimed(faulty_folder(mine)) == reference[1000]


def test_a_finished_run_says_so(reference, caplog):
    assert main(faulty_run(reference["out"])) == 0
    assert any("is finished" in r.getMessage() for r in caplog.records)
