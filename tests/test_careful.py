"""What a careful probe of the CLI, the report and the launchers found (issue 42, section 2):
one test per finding, each failing before its fix. (A wrong-shaped observation mid-run is in
``test_hostile.py``, beside the NaN faults, with its exact resume.)"""

from __future__ import annotations

import csv
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.envs.mujoco.inverted_pendulum_v5 import InvertedPendulumEnv

import mbpge
from mbpge.checkpoint import CheckpointError, load_checkpoint
from mbpge.cli import main
from mbpge.errors import NonFiniteError
from mbpge.imagine import _Rollout
from mbpge.running.run_folder import RunFolder

RESULTS = Path(__file__).resolve().parents[1] / "results"
STANDARD = RESULTS / "beyond" / "standard" / "runs"
TINY = ["--set", "t_min=128", "hidden=[16]", "n_epochs=1"]


def one_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    return err[0]


def tiny_train(out, *extra, task="InvertedPendulum-v5", steps=300):
    return ["train", "--algo", "ppo", "--task", task, "--steps", str(steps), "--out", str(out),
            "--no-progress", *extra, *TINY]  # fmt: skip


# --- 1. a huge horizon --------------------------------------------------------------------------
def test_a_horizon_past_the_limit_is_one_line_and_writes_nothing(tmp_path, capsys):
    huge = str(10**20)
    assert main(["train", "--algo", "mbpge", "--horizon", huge, "--out", str(tmp_path / "o")]) == 2
    assert "horizon must be an integer from 1 to 2147483647" in one_line(capsys)
    assert not (tmp_path / "o").exists()


def test_imagination_memory_follows_the_steps_taken_not_the_horizon():
    out = _Rollout(n=4, T=10**8, obs_dim=3, act_dim=1, device="cpu")
    assert out.obs.shape == (4, 65, 3)  # not 1e8 steps up front

    def act(s, g):
        return torch.zeros(len(s), 1), torch.zeros(len(s))

    steps = {"n": 0}

    def step(s, a, sp, ap):
        steps["n"] += 1
        return s + 1

    def done(s):  # every trajectory terminates after 100 steps
        return torch.full((len(s),), steps["n"] >= 100)

    box = (np.array([-1.0]), np.array([1.0]))
    out.run((torch.zeros(4, 3), None, None), act, step, (lambda s, a, n: s.sum(-1), done), box,
            (None, None), None)  # fmt: skip
    batch = out.batch()
    assert out.width == 128 and batch.lengths.tolist() == [100] * 4
    assert torch.equal(batch.obs[0, :101, 0], torch.arange(101, dtype=torch.float32))
    assert batch.obs.shape[1] == 129 and not batch.obs[:, 101:].any()


# --- 2. a user env with wrong-shaped observations, or an id whose module is missing ------------
class ShortResetEnv(InvertedPendulumEnv):
    def reset(self, **kwargs):
        obs, info = super().reset(**kwargs)
        return obs[:-1], info


if "MbpgeTest/ShortReset-v0" not in gym.registry:
    gym.register("MbpgeTest/ShortReset-v0", entry_point=ShortResetEnv, max_episode_steps=50)
    gym.register("MbpgeTest/Gone-v0", entry_point="no_such_module_xyz:Env", max_episode_steps=50)


@pytest.mark.parametrize(
    ("task", "says"),
    [("MbpgeTest/ShortReset-v0", "reset() returned an observation of shape (3,), its "
      "observation space declares (4,)"),
     ("MbpgeTest/Gone-v0", "its entry point failed (ModuleNotFoundError")],
)  # fmt: skip
def test_a_broken_env_is_one_line_before_anything_is_written(tmp_path, capsys, task, says):
    assert main(tiny_train(tmp_path, task=task)) == 2
    assert says in one_line(capsys)
    assert not tmp_path.joinpath(task).exists() and not list(tmp_path.iterdir())


# --- 3-6. the standard report -------------------------------------------------------------------
def copy_runs(tmp_path: Path, *runs: str) -> Path:
    root = tmp_path / "runs"
    for run in runs:
        shutil.copytree(STANDARD / run, root / run)
    return root


TWO = ("Hopper/ppo/seed0", "Hopper/ppo/seed1")


@pytest.mark.parametrize(
    ("damage", "why"),
    [("torn", "another length"), ("text", "could not convert"), ("column", "eval_return_mean"),
     ("config", "ParserError")],
)  # fmt: skip
def test_one_bad_folder_is_skipped_with_a_warning_not_the_whole_report(
    tmp_path, caplog, damage, why
):
    root = copy_runs(tmp_path, *TWO)
    bad = root / TWO[1]
    ev = bad / "evaluations.csv"
    text = ev.read_text()
    if damage == "torn":
        ev.write_text(text + "1,2,3\n")
    elif damage == "text":
        ev.write_text(text.replace(text.splitlines()[2].split(",")[2], "abc", 1))
    elif damage == "column":
        ev.write_text(text.replace("eval_return_mean", "something_else"))
    else:
        (bad / "config.yaml").write_text("a: [b\n")
    assert main(["plot", str(root), "--evaluations", "--out", str(tmp_path / "rep")]) == 0
    table = (tmp_path / "rep" / "Hopper.md").read_text()
    assert "| ppo | 1 |" in table
    assert any(f"skipped {bad}" in r.message and why in r.message for r in caplog.records), [
        r.message for r in caplog.records
    ]


def test_a_run_without_progress_is_reported_and_a_file_out_is_an_input_mistake(tmp_path, capsys):
    root = copy_runs(tmp_path, *TWO)
    (root / TWO[1] / "progress.csv").unlink()
    assert main(["plot", str(root), "--evaluations", "--out", str(tmp_path / "rep")]) == 0
    assert "| ppo | 2 |" in (tmp_path / "rep" / "Hopper.md").read_text()
    capsys.readouterr()
    (tmp_path / "file").write_text("")
    assert main(["plot", str(root), "--evaluations", "--out", str(tmp_path / "file")]) == 2
    line = one_line(capsys)
    assert "is a file" in line and "the run stopped" not in line


def test_failures_leave_no_folder_behind(tmp_path, capsys):
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main(["plot", str(empty), "--evaluations", "--out", str(tmp_path / "rep")]) == 2
    assert not (tmp_path / "rep").exists()
    assert main(tiny_train(tmp_path / "o", "--label", "x" * 300)) == 2
    assert "at most 255 bytes" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


# --- 7-8. reproduce and the peers refuse what train refuses --------------------------------------
@pytest.mark.parametrize("option", ["--seeds", "--steps", "--horizon", "--workers"])
def test_reproduce_refuses_zero_instead_of_reading_it_as_not_given(tmp_path, capsys, option):
    out = tmp_path / "o"
    assert main(["reproduce", "standard", option, "0", "--out", str(out)]) == 2
    assert "0" in one_line(capsys) and not out.exists()


@pytest.mark.parametrize(
    "bad",
    [["--steps", "0"], ["--steps", "-10"], ["--eval-every", "0"], ["--horizon", "0"],
     ["--threads", "0"], ["--seed", "-1"], ["--out", "FILE"]],
)  # fmt: skip
def test_the_peers_check_every_input_before_writing(tmp_path, capsys, bad):
    pytest.importorskip("stable_baselines3")
    from mbpge.running.peers import main as peers_main

    (tmp_path / "FILE").write_text("")
    bad = [str(tmp_path / "FILE") if b == "FILE" else b for b in bad]
    out = ["--out", str(tmp_path / "o")] if "--out" not in bad else []
    assert peers_main(["--algo", "sb3-ppo", "--task", "Hopper", *out, *bad]) == 2
    assert one_line(capsys).startswith("error: ")
    assert not (tmp_path / "o").exists()


def test_two_peer_processes_on_one_folder_the_second_is_refused(tmp_path):
    pytest.importorskip("stable_baselines3")
    from mbpge.running.peers import train_peer
    from mbpge.running.run_folder import FolderInUse

    folder = RunFolder(tmp_path / "Hopper" / "sb3-ppo" / "seed0")
    holder = subprocess.Popen(  # the first peer process, holding the folder
        [sys.executable, "-c", "import sys, time\nfrom mbpge.running.run_folder import "
         f"RunFolder\nwith RunFolder({str(folder.path)!r}).lock():\n    print('held', "
         "flush=True)\n    time.sleep(60)"],
        stdout=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(FolderInUse, match=rf"another process \(pid {holder.pid}\)"):
            train_peer("sb3-ppo", "Hopper", 100, 0, tmp_path)
    finally:
        holder.kill()
        holder.wait()
    assert not folder.record_path.exists()


# --- 9. a checkpoint that cannot be resumed is not "good" --------------------------------------
def test_a_std_that_overflows_stops_the_run():
    agent = mbpge.PPO("InvertedPendulum-v5", seed=0)
    with torch.no_grad():
        agent.policy.log_std.fill_(5.9e8)  # finite, its exp is not
    with pytest.raises(NonFiniteError, match="std"):
        agent.check_finite({})


# --- 10. a checksum in the checkpoint ----------------------------------------------------------
def damage_inside_a_tensor(path: Path) -> None:
    """4 zero bytes in the middle of the largest tensor's data (stored uncompressed)."""
    with zipfile.ZipFile(path) as z:
        info = max((i for i in z.infolist() if "/data/" in i.filename), key=lambda i: i.file_size)
    with open(path, "r+b") as f:
        f.seek(info.header_offset + 26)
        n, m = (int.from_bytes(f.read(2), "little") for _ in range(2))
        f.seek(info.header_offset + 30 + n + m + info.file_size // 2)
        f.write(b"\0\0\0\1")


def untimed(folder: RunFolder) -> list[dict[str, str]]:
    with open(folder.progress_path, newline="") as f:
        return [{k: v for k, v in r.items() if not k.startswith(("time_", "wall_s"))}
                for r in csv.DictReader(f)]  # fmt: skip


def test_damage_inside_a_tensor_is_found_and_resume_from_previous_is_exact(tmp_path, caplog):
    run = tiny_train(tmp_path, "--steps", "900", "--checkpoint-every", "2")
    assert main(run) == 0
    folder = RunFolder(tmp_path / "InvertedPendulum-v5" / "ppo" / "seed0")
    whole = untimed(folder)
    folder.summary_path.unlink()  # as if it had stopped after its last checkpoint
    damage_inside_a_tensor(folder.latest)
    with pytest.raises(CheckpointError, match="checksum"):
        load_checkpoint(folder.latest)
    state = folder.load_checkpoint()
    assert state["iteration"] == load_checkpoint(folder.previous)["iteration"] < len(whole)
    assert any("previous.pt" in r.message for r in caplog.records)
    assert main([*run, "--resume"]) == 0
    assert untimed(folder) == whole


# --- 11. evaluate of a run whose module is gone ------------------------------------------------
def test_evaluate_of_a_run_whose_module_cannot_be_imported_is_one_line(tmp_path, capsys):
    mod = tmp_path / "mod"
    mod.mkdir()
    (mod / "careful_env_mod.py").write_text(
        "import gymnasium as gym\n"
        "if 'CarefulMod-v0' not in gym.registry:\n"
        "    gym.register('CarefulMod-v0', entry_point="
        "'gymnasium.envs.mujoco.inverted_pendulum_v5:InvertedPendulumEnv', max_episode_steps=50)\n"
    )
    sys.path.insert(0, str(mod))
    try:
        assert main(tiny_train(tmp_path / "o", task="careful_env_mod:CarefulMod-v0")) == 0
    finally:
        sys.path.remove(str(mod))
        sys.modules.pop("careful_env_mod", None)
    shutil.rmtree(mod)
    capsys.readouterr()
    run = tmp_path / "o" / "careful_env_mod:CarefulMod-v0" / "ppo" / "seed0"
    assert main(["evaluate", str(run)]) == 2
    assert "importing module 'careful_env_mod' failed" in one_line(capsys)


# --- 12. argparse's own mistakes are one line ---------------------------------------------------
@pytest.mark.parametrize("bad", [["--horizon", "abc"], ["--eval-every", "2e3"]])
def test_a_type_error_of_an_option_is_one_line(capsys, bad):
    with pytest.raises(SystemExit) as e:
        main(["train", *bad])
    assert e.value.code == 2
    assert "invalid int value" in one_line(capsys)


# --- 13. a finished run's evaluations.csv cut inside its last field ---------------------------
def test_a_torn_last_field_of_evaluations_is_rebuilt(tmp_path):
    run = tiny_train(tmp_path, "--steps", "600", "--eval-every", "200", "--eval-episodes", "1")
    assert main(run) == 0
    ev = tmp_path / "InvertedPendulum-v5" / "ppo" / "seed0" / "evaluations.csv"
    whole = ev.read_text()
    ev.write_text(whole[:-3])  # inside the last field of the last row
    assert main([*run, "--resume"]) == 0
    assert ev.read_text() == whole
    assert len(list(csv.DictReader(whole.splitlines()))) >= 2


# --- 14. NumPy integers where ints are accepted -------------------------------------------------
def test_numpy_integers_are_accepted_where_ints_are():
    task = mbpge.make_task("InvertedPendulum-v5", horizon=np.int64(7))
    assert task.horizon == 7 and type(task.horizon) is int
    agent = mbpge.PPO(task, mbpge.PPO.config_cls(t_min=8, hidden=(8,)), seed=np.int64(3))
    agent.learn(total_steps=np.int64(10))
    assert agent.real_steps >= 10 and type(agent.seed) is int


# --- issue 39: a run whose imagination yields nothing says so -----------------------------------
def test_a_run_whose_model_always_diverges_says_so_and_records_it(tmp_path, caplog, monkeypatch):
    from mbpge.models import DynamicsModel

    def diverges(self, s, *args, **kwargs):
        return torch.full_like(s, float("inf"))

    monkeypatch.setattr(DynamicsModel, "step", diverges)
    tiny_mb = ["--set", "n_r=3", "ppo.hidden=[16]", "ppo.n_epochs=1", "model.hidden=[16]",
               "model.first_hidden=[8]", "model.max_epochs=2", "model.max_steps=3"]  # fmt: skip
    run = ["train", "--algo", "mbpge", "--task", "InvertedPendulum-v5", "--steps", "400",
           "--out", str(tmp_path), "--no-progress", *tiny_mb]  # fmt: skip
    assert main(run) == 0
    folder = RunFolder(tmp_path / "InvertedPendulum-v5" / "mbpge" / "seed0")
    summary = folder.read_summary()
    rows = list(csv.DictReader(folder.progress_path.open()))
    assert len(rows) >= 3 and all(float(r["n_fict_used"]) == 0 for r in rows)
    assert summary["iterations_without_imagined_data"] == len(rows)
    assert summary["longest_streak_without_imagined_data"] == len(rows)
    warned = [r.message for r in caplog.records if "no usable imagined trajectory" in r.message]
    assert len(warned) == 1 and "iteration 3" in warned[0], warned
