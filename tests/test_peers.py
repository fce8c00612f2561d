"""The SB3 peers (``mbpge.running.peers``): their inputs checked first, their folder locked."""

from __future__ import annotations

import subprocess
import sys

import pytest

from conftest import one_line
from mbpge.running.run_folder import RunFolder


@pytest.mark.parametrize(
    "bad",
    [["--steps", "0"], ["--steps", "-10"], ["--eval-every", "0"], ["--horizon", "0"],
     ["--threads", "0"], ["--seed", "-1"], ["--out", "FILE"], ["--horizon", "3000000000"],
     ["--steps", "300", "--eval-every", "1000"], ["--steps", "100000000000000000000"]],
)  # fmt: skip
def test_the_peers_check_every_input_before_writing(tmp_path, capsys, bad):
    pytest.importorskip("stable_baselines3")
    from mbpge.cli import main

    (tmp_path / "FILE").write_text("")
    bad = [str(tmp_path / "FILE") if b == "FILE" else b for b in bad]
    out = ["--out", str(tmp_path / "o")] if "--out" not in bad else []
    argv = ["train", "--algo", "sb3-ppo", "--task", "Hopper", "--eval-every", "500", *out, *bad]
    assert main(argv) == 2
    assert one_line(capsys).startswith("error: ")
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize(
    ("extra", "says"),
    [(["--set", "lr=1e-4"], "--set: an SB3 peer runs the zoo's values"),
     (["--label", "x"], "--label"), (["--resume"], "--resume"),
     (["--profile", "paper"], "--profile"), ([], "give --eval-every")],
)  # fmt: skip
def test_train_of_a_peer_refuses_what_does_not_apply_to_it(tmp_path, capsys, extra, says):
    """The peers run under ``mbpge train`` (issue 51: they had a command line of their own);
    our algorithms' settings and --resume do not apply to them."""
    from mbpge.cli import main

    evaluated = [] if not extra else ["--eval-every", "500"]
    argv = ["train", "--algo", "sb3-sac", "--task", "Hopper", "--out", str(tmp_path / "o")]
    assert main([*argv, *evaluated, *extra]) == 2
    assert says in one_line(capsys)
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
            train_peer("sb3-ppo", "Hopper", 512, 0, tmp_path, eval_every=256)
    finally:
        holder.kill()
        holder.wait()
    assert not folder.record_path.exists()


@pytest.mark.parametrize(
    ("algo", "steps", "says"),
    [("sb3-ppo", "400", "below sb3-ppo's first update on Hopper: SB3 PPO updates after whole "
      "rollouts of n_steps = 512; allowed: steps >= 512"),
     ("sb3-sac", "10000", "SB3 SAC takes no gradient step until past learning_starts = 10000; "
      "allowed: steps >= 10001")],
)  # fmt: skip
def test_a_peer_run_too_short_to_update_is_refused(tmp_path, capsys, algo, steps, says):
    """The third QA pass: --steps 400 of sb3-ppo trained 512 steps and reported the step-400
    evaluation, taken before any update, as the run's score."""
    pytest.importorskip("stable_baselines3")
    from mbpge.cli import main

    argv = ["train", "--algo", algo, "--task", "Hopper", "--steps", steps, "--eval-every", "200"]
    assert main([*argv, "--out", str(tmp_path / "o")]) == 2
    assert says in one_line(capsys)
    assert not (tmp_path / "o").exists()
