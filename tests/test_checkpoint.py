"""Checkpoints (``mbpge.checkpoint``, the run folder's rotation): checksums, failed writes,
the fallback to the previous one, damaged bytes."""

from __future__ import annotations

import errno
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import mbpge
from conftest import faulty_folder, faulty_run, tiny_train, untimed
from mbpge.checkpoint import CheckpointError, load_checkpoint
from mbpge.cli import main
from mbpge.running.run_folder import RunFolder


def damage_inside_a_tensor(path: Path) -> None:
    """4 zero bytes in the middle of the largest tensor's data (stored uncompressed)."""
    with zipfile.ZipFile(path) as z:
        info = max((i for i in z.infolist() if "/data/" in i.filename), key=lambda i: i.file_size)
    with open(path, "r+b") as f:
        f.seek(info.header_offset + 26)
        n, m = (int.from_bytes(f.read(2), "little") for _ in range(2))
        f.seek(info.header_offset + 30 + n + m + info.file_size // 2)
        f.write(b"\0\0\0\1")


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
    assert main(faulty_run(tmp_path)) == 3
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "No space left on device" in err[0] and "latest.pt" in err[0]
    folder = faulty_folder(tmp_path)
    state = load_checkpoint(folder / "checkpoints" / "latest.pt")  # the first one, intact
    assert state["iteration"] == 2 and not list((folder / "checkpoints").glob("*.tmp"))
    monkeypatch.setattr(torch, "save", real_save)
    assert main(faulty_run(tmp_path, 1000, "--resume")) == 0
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


def test_an_inconsistent_checkpoint_falls_back_to_the_previous_one(tmp_path, reference, caplog):
    shutil.copytree(reference["out"], tmp_path / "r", dirs_exist_ok=True)
    folder = faulty_folder(tmp_path / "r")
    (folder / "summary.json").unlink()
    latest = folder / "checkpoints" / "latest.pt"
    state = load_checkpoint(latest)
    state["history"] = state["history"][:-1]  # one row short of its iteration count
    torch.save(state, latest)
    assert main(faulty_run(tmp_path / "r", 1000, "--resume")) == 0
    assert any("previous.pt" in r.getMessage() for r in caplog.records)
    assert untimed(folder) == reference[1000]


def test_loading_a_folder_says_it_is_a_folder(reference):
    with pytest.raises(CheckpointError, match="is a folder"):
        mbpge.PPO.load(faulty_folder(reference["out"]))


@pytest.fixture(scope="module")
def checkpoint_bytes(reference):
    return (faulty_folder(reference["out"]) / "checkpoints" / "latest.pt").read_bytes()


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
