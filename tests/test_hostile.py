"""Hostile and careless cases (issue 32): what a careless user, a broken env, a full disk or a
mixed-up folder does to a run. Each case stops cleanly with one line, nothing already written is
lost, and where the fault is gone ``--resume`` gives the rows of a run never interrupted.

To add a case: a function that breaks one thing and checks (a) the exit code and the one line,
(b) the folder afterwards, (c) where it applies, the resumed rows against :func:`reference`.
"""

import errno
import json
import os
import shutil
import signal
import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest
import torch
import yaml
from gymnasium.envs.mujoco.inverted_pendulum_v5 import InvertedPendulumEnv
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

import mbpge
from mbpge.checkpoint import CheckpointError, load_checkpoint
from mbpge.cli import main, parse_set, read_config_file
from mbpge.config import ConfigError, non_negative, positive, unit_interval
from mbpge.errors import NonFiniteError
from mbpge.running.spec import run_config
from mbpge.running.training import stop_on_signals

FAULTY = "MbpgeTest/Faulty-v0"
FAULT: dict = {"at": None, "what": None}
"""The next fault of :class:`FaultyEnv`: at its ``at``-th step (counted over every instance),
``what`` is 'observation' or 'reward' (NaN), 'shape' (one value short) or 'raise'; one-shot,
then the env is healthy."""


class FaultyEnv(InvertedPendulumEnv):
    steps = 0

    def step(self, action):
        obs, reward, term, trunc, info = super().step(action)
        FaultyEnv.steps += 1
        if FAULT["at"] is not None and FaultyEnv.steps >= FAULT["at"]:
            what, FAULT["at"] = FAULT["what"], None
            if what == "raise":
                raise RuntimeError("the simulator broke")
            if what == "shape":
                obs = obs[:-1]
            elif what == "observation":
                obs = obs.copy()
                obs[2] = np.nan
            else:
                reward = float("inf")
        return obs, reward, term, trunc, info


if FAULTY not in gym.registry:
    gym.register(FAULTY, entry_point=FaultyEnv, max_episode_steps=50)

TINY = ["--set", "t_min=128", "hidden=[16]", "n_epochs=1"]


def args(out, steps=1000, *extra):
    return [
        "train",
        "--algo",
        "ppo",
        "--task",
        FAULTY,
        "--steps",
        str(steps),
        "--seed",
        "1",
        "--out",
        str(out),
        "--no-progress",
        "--checkpoint-every",
        "2",
        *extra,
        *TINY,
    ]


def folder_of(out):
    return out / FAULTY / "ppo" / "seed1"


def untimed(folder):
    import csv

    with open(folder / "progress.csv", newline="") as f:
        return [
            {k: v for k, v in r.items() if k != "wall_s" and not k.startswith("time_")}
            for r in csv.DictReader(f)
        ]


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The run never interrupted (no fault), to 1000 and to 2000 real steps."""
    out = tmp_path_factory.mktemp("reference")
    assert main(args(out)) == 0
    long = tmp_path_factory.mktemp("reference_long")
    assert main(args(long, 2000)) == 0
    return {1000: untimed(folder_of(out)), 2000: untimed(folder_of(long)), "out": out}


def files(folder):
    return {p: p.read_bytes() for p in folder.rglob("*") if p.is_file() and p.name != ".lock"}


# --- 1. non-finite values -----------------------------------------------------------------
@pytest.mark.parametrize("what", ["observation", "reward", "shape"])
def test_a_non_finite_env_output_stops_the_run_and_resume_is_exact(
    tmp_path, reference, capsys, what
):
    FAULT.update(at=FaultyEnv.steps + 700, what=what)
    assert main(args(tmp_path)) == 3
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and FAULTY in err[0] and what in err[0] and "step" in err[0], err
    folder = folder_of(tmp_path)
    assert not (folder / "summary.json").exists()
    state = load_checkpoint(folder / "checkpoints" / "latest.pt")
    assert 0 < state["real_steps"] < 700  # the last good checkpoint, before the fault
    for p in [*state["policy"].values(), *state["value"].values()]:
        assert torch.isfinite(p).all()
    assert main(args(tmp_path, 1000, "--resume")) == 0
    assert untimed(folder) == reference[1000]


def test_an_infinite_or_nan_setting_is_refused(capsys):
    for value in (".inf", "-.inf", ".nan", "1e999"):
        assert main(["config", "--algo", "ppo", "--set", f"lr={value}"]) == 2
        assert "lr" in capsys.readouterr().err
    with pytest.raises(ConfigError, match="state_bound_factor"):
        run_config("mbpge", {"state_bound_factor": float("inf")})


def test_a_loss_that_overflows_stops_the_run_before_it_is_saved(tmp_path, capsys):
    assert main(args(tmp_path, 3000, "--set", "lr=1e30")) == 3
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and ("non-finite" in err[0] or "_loss = " in err[0]), err
    for ckpt in (folder_of(tmp_path) / "checkpoints").glob("*.pt"):
        state = load_checkpoint(ckpt)
        assert all(torch.isfinite(p).all() for p in state["policy"].values())


def test_a_model_with_non_finite_weights_is_a_stop_not_a_rollout():
    agent = mbpge.MBPGE(FAULTY, seed=0)
    with torch.no_grad():
        next(agent.model.parameters())[0] = float("nan")
    with pytest.raises(NonFiniteError, match="model weights"):
        agent.check_finite({})
    with pytest.raises(NonFiniteError, match="model_holdout_mse"):
        mbpge.MBPGE(FAULTY, seed=0).check_finite({"model_holdout_mse": float("nan")})


def test_a_throwing_env_keeps_the_last_checkpoint_and_resume_is_exact(tmp_path, reference):
    FAULT.update(at=FaultyEnv.steps + 700, what="raise")
    with pytest.raises(RuntimeError, match="simulator broke"):
        main(args(tmp_path))
    assert not (folder_of(tmp_path) / "summary.json").exists()
    assert main(args(tmp_path, 1000, "--resume")) == 0
    assert untimed(folder_of(tmp_path)) == reference[1000]


# --- 2. a failed extension leaves the folder as it was --------------------------------------
def test_a_failed_extension_changes_nothing_and_then_extends_exactly(tmp_path, reference, capsys):
    shutil.copytree(reference["out"], tmp_path / "r", dirs_exist_ok=True)
    folder = folder_of(tmp_path / "r")
    ckpts = folder / "checkpoints"
    backup = {p.name: p.read_bytes() for p in ckpts.glob("*.pt")}
    for p in ckpts.glob("*.pt"):
        p.write_bytes(b"damaged")
    before = files(folder)
    assert main(args(tmp_path / "r", 2000, "--resume")) == 2
    assert "checkpoint" in capsys.readouterr().err
    assert files(folder) == before  # summary.json still there, not set aside
    for name, data in backup.items():
        (ckpts / name).write_bytes(data)
    assert main(args(tmp_path / "r", 2000, "--resume")) == 0
    assert untimed(folder) == reference[2000]
    assert (folder / "summary_1000.json").exists()


# --- 3. a finished run's torn or missing progress.csv is rebuilt on --resume ---------------
@pytest.mark.parametrize("damage", ["missing", "torn", "header only"])
def test_resume_of_a_finished_run_rebuilds_its_progress(tmp_path, reference, damage, capsys):
    shutil.copytree(reference["out"], tmp_path / "r", dirs_exist_ok=True)
    progress = folder_of(tmp_path / "r") / "progress.csv"
    whole = progress.read_text()
    if damage == "missing":
        progress.unlink()
    else:
        progress.write_text(whole[: len(whole) // 2] if damage == "torn" else whole.split("\n")[0])
    assert main(args(tmp_path / "r", 1000, "--resume")) == 0
    assert progress.read_text() == whole
    assert main(["plot", str(tmp_path / "r"), "--out", str(tmp_path / "c.png")]) == 0


# --- 4. --config numbers as a user writes them ----------------------------------------------
def test_config_file_numbers_parse_as_set_does(tmp_path, capsys):
    f = tmp_path / "o.yaml"
    f.write_text("ppo: {lr: 1e-4, t_min: 1_000}\nn_r: 5\n")
    assert main(["config", "--algo", "mbpge", "--config", str(f)]) == 0
    cfg = yaml.safe_load(capsys.readouterr().out)["config"]
    assert cfg["ppo"]["lr"] == 1e-4 and cfg["ppo"]["t_min"] == 1000 and cfg["n_r"] == 5
    assert read_config_file(str(f)) == parse_set(["ppo.lr=1e-4", "ppo.t_min=1_000", "n_r=5"])


# --- 5. a failed checkpoint write -------------------------------------------------------------
def test_a_failed_checkpoint_write_is_one_line_and_resume_is_exact(
    tmp_path, reference, capsys, monkeypatch
):
    calls = {"n": 0}
    real_save = torch.save

    def save(obj, f, *a, **k):
        calls["n"] += 1
        if calls["n"] == 2:  # the second checkpoint: the disk is full
            raise RuntimeError("PytorchStreamWriter failed") from OSError(
                errno.ENOSPC, "No space left on device"
            )
        return real_save(obj, f, *a, **k)

    monkeypatch.setattr(torch, "save", save)
    assert main(args(tmp_path)) == 3
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "No space left on device" in err[0] and "latest.pt" in err[0]
    folder = folder_of(tmp_path)
    state = load_checkpoint(folder / "checkpoints" / "latest.pt")  # the first one, intact
    assert state["iteration"] == 2 and not list((folder / "checkpoints").glob("*.tmp"))
    monkeypatch.setattr(torch, "save", real_save)
    assert main(args(tmp_path, 1000, "--resume")) == 0
    assert untimed(folder) == reference[1000]


@pytest.mark.slow
def test_a_file_size_limit_is_one_line_from_the_os(tmp_path):
    """A real refusal by the OS (``ulimit -f``): the checkpoint write fails, the run says why
    in one line and exits 3."""
    cmd = f"{sys.executable} -m mbpge.cli train --algo ppo --task Hopper --steps 300 --out "
    cmd += f"{tmp_path} --no-progress --checkpoint-every 1 --set t_min=128"
    done = subprocess.run(
        ["bash", "-c", f"ulimit -f 64; {cmd}"], capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 3, done.stderr[-2000:]
    lines = done.stderr.strip().splitlines()
    assert "File too large" in lines[-1] and "latest.pt" in lines[-1], lines
    assert not [line for line in lines if "Traceback" in line]


# --- 6. a checkpoint of another run ------------------------------------------------------------
def test_a_foreign_checkpoint_is_refused_and_the_run_resumes_exactly(tmp_path, reference, capsys):
    other = tmp_path / "other"
    assert main(args(other, 1000, "--set", "lr=1e-4")) == 0
    mine = tmp_path / "mine"
    shutil.copytree(reference["out"], mine, dirs_exist_ok=True)
    (folder_of(mine) / "summary.json").unlink()
    latest = folder_of(mine) / "checkpoints" / "latest.pt"
    own = latest.read_bytes()
    shutil.copy(folder_of(other) / "checkpoints" / "latest.pt", latest)
    before = files(folder_of(mine))
    assert main(args(mine, 1000, "--resume")) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "another run" in err[0] and "lr" in err[0]
    assert files(folder_of(mine)) == before
    latest.write_bytes(own)
    assert main(args(mine, 1000, "--resume")) == 0
    assert untimed(folder_of(mine)) == reference[1000]


# --- 7. a loadable checkpoint that does not hold a consistent run ------------------------------
def test_an_inconsistent_checkpoint_falls_back_to_the_previous_one(tmp_path, reference, caplog):
    shutil.copytree(reference["out"], tmp_path / "r", dirs_exist_ok=True)
    folder = folder_of(tmp_path / "r")
    (folder / "summary.json").unlink()
    latest = folder / "checkpoints" / "latest.pt"
    state = load_checkpoint(latest)
    state["history"] = state["history"][:-1]  # one row short of its iteration count
    torch.save(state, latest)
    assert main(args(tmp_path / "r", 1000, "--resume")) == 0
    assert any("previous.pt" in r.getMessage() for r in caplog.records)
    assert untimed(folder) == reference[1000]


# --- 8. the small ones ---------------------------------------------------------------------------
def test_a_label_cannot_leave_out(tmp_path, capsys):
    for label in ("../../../x", "a/b", "..", ""):
        assert main(args(tmp_path / "o", 300, "--label", label)) == 2
        assert "--label" in capsys.readouterr().err
    assert not any(tmp_path.rglob("x")) and not (tmp_path / "o").exists()


def test_plot_writes_the_path_it_prints(tmp_path, reference, capsys):
    assert main(["plot", str(reference["out"]), "--out", str(tmp_path / "curves")]) == 2
    assert main(["plot", str(reference["out"]), "--out", str(tmp_path)]) == 2
    assert ".png" in capsys.readouterr().err
    with warnings.catch_warnings(record=True) as seen:  # and no dependency's FutureWarning
        warnings.simplefilter("always")
        assert main(["plot", str(reference["out"]), "--out", str(tmp_path / "c.png")]) == 0
    assert (tmp_path / "c.png").is_file()
    assert not [w for w in seen if issubclass(w.category, FutureWarning)]


def test_summary_json_is_strict_json_and_says_what_was_not_finite(tmp_path):
    from mbpge.running.run_folder import RunFolder

    folder = RunFolder(tmp_path)
    folder.write_summary({"eval_return_mean": float("nan"), "real_steps": 5})

    def refuse(name):
        raise ValueError(name)

    summary = json.loads(folder.summary_path.read_text(), parse_constant=refuse)
    assert summary == {
        "eval_return_mean": None,
        "real_steps": 5,
        "not_finite": {"eval_return_mean": "nan"},
    }


def test_plot_names_a_run_it_skips_for_having_no_rows(tmp_path, reference, caplog):
    shutil.copytree(reference["out"], tmp_path / "r", dirs_exist_ok=True)
    progress = folder_of(tmp_path / "r") / "progress.csv"
    progress.write_text(progress.read_text().split("\n")[0] + "\n")  # header only
    assert main(["plot", str(tmp_path / "r"), "--out", str(tmp_path / "c.png")]) == 2
    assert any("no rows" in r.getMessage() and FAULTY in r.getMessage() for r in caplog.records)


def test_a_finished_run_says_so(reference, caplog):
    assert main(args(reference["out"])) == 0
    assert any("is finished" in r.getMessage() for r in caplog.records)


def test_ctrl_c_before_training_is_one_line(tmp_path, capsys, monkeypatch):
    import mbpge.running.training as training

    def interrupted(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(training, "resolve_run", interrupted)
    assert main(args(tmp_path)) == 130
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("interrupted")


def test_a_second_ctrl_c_forces_the_quit():
    with stop_on_signals() as stop:
        os.kill(os.getpid(), signal.SIGINT)
        assert stop == [signal.SIGINT]  # the first: finish the iteration, then checkpoint
        with pytest.raises(KeyboardInterrupt):
            os.kill(os.getpid(), signal.SIGINT)


def test_evaluate_falls_back_without_saying_resuming(reference, tmp_path, caplog, capsys):
    shutil.copytree(reference["out"], tmp_path / "r", dirs_exist_ok=True)
    folder = folder_of(tmp_path / "r")
    (folder / "checkpoints" / "latest.pt").write_bytes(b"damaged")
    assert main(["evaluate", str(folder), "--episodes", "1"]) == 0
    msgs = [r.getMessage() for r in caplog.records if "previous.pt" in r.getMessage()]
    assert msgs and not any("resuming" in m for m in msgs)


def test_loading_a_folder_says_it_is_a_folder(reference):
    with pytest.raises(CheckpointError, match="is a folder"):
        mbpge.PPO.load(folder_of(reference["out"]))


# --- property-based: the config rules, the parser, checkpoint bytes --------------------------
@given(
    st.one_of(
        st.floats(allow_nan=True, allow_infinity=True),
        st.integers(),
        st.booleans(),
        st.text(max_size=5),
        st.none(),
    )
)
@example(float("inf"))
@example(float("nan"))
@example(10**400)
def test_the_number_rules_accept_exactly_the_finite_numbers_in_range(x):
    num = isinstance(x, int | float) and not isinstance(x, bool) and abs(x) < float("inf")
    assert positive(x) == (num and x > 0)
    assert non_negative(x) == (num and x >= 0)
    assert unit_interval(x) == (num and 0 <= x <= 1)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.text(max_size=12))
def test_any_set_value_parses_or_is_one_config_error(value):
    try:
        out = parse_set([f"ppo.lr={value}"])
    except ConfigError:
        return
    assert set(out) == {"ppo"} and set(out["ppo"]) == {"lr"}
    try:
        cls, config = run_config("mbpge", out)
    except ConfigError:
        return
    lr = config.ppo.lr
    assert isinstance(lr, int | float) and np.isfinite(lr) and lr > 0


@settings(deadline=None)
@given(st.floats(min_value=1e-12, max_value=1e6, allow_nan=False))
def test_a_number_parses_to_what_was_written(x):
    assert parse_set([f"ppo.lr={x!r}"]) == {"ppo": {"lr": x}}
    assert parse_set([f"ppo.lr={x:e}"]) == {"ppo": {"lr": float(f"{x:e}")}}


@pytest.fixture(scope="module")
def checkpoint_bytes(reference):
    return (folder_of(reference["out"]) / "checkpoints" / "latest.pt").read_bytes()


@settings(
    max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(data=st.data())
def test_damaged_checkpoint_bytes_are_a_checkpoint_error_or_load(tmp_path, checkpoint_bytes, data):
    raw = bytearray(checkpoint_bytes)
    kind = data.draw(st.sampled_from(["truncate", "flip", "random"]))
    if kind == "truncate":
        raw = raw[: data.draw(st.integers(0, len(raw) - 1))]
    elif kind == "flip":
        for i in data.draw(st.lists(st.integers(0, len(raw) - 1), min_size=1, max_size=8)):
            raw[i] ^= 0xFF
    else:
        raw = bytearray(data.draw(st.binary(max_size=2000)))
    path = tmp_path / "c.pt"
    path.write_bytes(bytes(raw))
    try:
        state = load_checkpoint(path)
    except CheckpointError:
        return
    assert isinstance(state, dict)


def test_two_set_flags_add_up(capsys):
    """``--set a=1 --set b=2`` is both, not the last one alone."""
    assert main(["config", "--algo", "ppo", "--set", "lr=1e-4", "--set", "t_min=128"]) == 0
    cfg = yaml.safe_load(capsys.readouterr().out)["config"]
    assert cfg["lr"] == 1e-4 and cfg["t_min"] == 128
