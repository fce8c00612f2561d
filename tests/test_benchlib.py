"""The benchmarks' shared helpers (``benchmarks/benchlib.py``)."""

import torch

from benchlib import measured_on, write_report
from mbpge.hardware import describe
from mbpge.running.provenance import git_state


def test_measured_on_names_hardware_threads_and_commit():
    line = measured_on("cpu")
    state = git_state()
    assert describe("cpu") in line
    assert f"{torch.get_num_threads()} torch thread(s)" in line
    sha = state["commit"][:7] + ("-dirty" if state["dirty"] else "")
    assert f"commit {sha};" in line
    assert "load average " in line


def test_write_report_prints_and_writes_into_new_folders(tmp_path, capsys):
    out = tmp_path / "a" / "b" / "r.md"
    text = write_report(["# title", "", "| x |"], out)
    assert text == "# title\n\n| x |\n" == out.read_text()
    assert capsys.readouterr().out == text + "\n"
