"""The training loop of a run folder (``mbpge.running.training``): signals, the summary, a
run whose imagination yields nothing."""

from __future__ import annotations

import csv
import json
import os
import signal

import pytest
import torch

from conftest import TINY_MB, faulty_run
from mbpge.cli import main
from mbpge.running.run_folder import RunFolder
from mbpge.running.training import stop_on_signals


def test_a_run_whose_model_always_diverges_says_so_and_records_it(tmp_path, caplog, monkeypatch):
    from mbpge.models import DynamicsModel

    def diverges(self, s, *args, **kwargs):
        return torch.full_like(s, float("inf"))

    monkeypatch.setattr(DynamicsModel, "step", diverges)
    run = ["train", "--algo", "mbpge", "--task", "InvertedPendulum-v5", "--steps", "400",
           "--out", str(tmp_path), "--no-progress", "--set", *TINY_MB]  # fmt: skip
    assert main(run) == 0
    folder = RunFolder(tmp_path / "InvertedPendulum-v5" / "mbpge" / "seed0")
    summary = folder.read_summary()
    rows = list(csv.DictReader(folder.progress_path.open()))
    assert len(rows) >= 3 and all(float(r["n_fict_used"]) == 0 for r in rows)
    assert summary["iterations_without_imagined_data"] == len(rows)
    assert summary["longest_streak_without_imagined_data"] == len(rows)
    warned = [r.message for r in caplog.records if "no usable imagined trajectory" in r.message]
    assert len(warned) == 1 and "iteration 3" in warned[0], warned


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


def test_ctrl_c_before_training_is_one_line(tmp_path, capsys, monkeypatch):
    import mbpge.running.training as training

    def interrupted(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(training, "resolve_run", interrupted)
    assert main(faulty_run(tmp_path)) == 130
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("interrupted")


def test_a_second_ctrl_c_forces_the_quit():
    with stop_on_signals() as stop:
        os.kill(os.getpid(), signal.SIGINT)
        assert stop == [signal.SIGINT]  # the first: finish the iteration, then checkpoint
        with pytest.raises(KeyboardInterrupt):
            os.kill(os.getpid(), signal.SIGINT)
