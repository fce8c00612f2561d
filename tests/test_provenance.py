import shutil
import subprocess

import pytest
import torch

from mbpge.hardware import describe
from mbpge.running.provenance import git_state, provenance


@pytest.mark.skipif(shutil.which("git") is None, reason="git is not installed")
def test_git_state_names_commit_and_changed_files(tmp_path):
    def git(*args):
        subprocess.run(["git", "-C", str(tmp_path), *args], check=True, capture_output=True)

    git("init", "-q")
    (tmp_path / "a.py").write_text("x = 1\n")
    (tmp_path / "b.md").write_text("doc\n")
    git("add", ".")
    git("-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "c")
    head = subprocess.run(
        ["git", "-C", str(tmp_path), "rev-parse", "HEAD"], capture_output=True, text=True
    ).stdout.strip()
    assert git_state(tmp_path) == {"commit": head, "dirty": False}
    (tmp_path / "b.md").write_text("changed\n")
    (tmp_path / "new.txt").write_text("untracked files do not count\n")
    assert git_state(tmp_path) == {"commit": head, "dirty": True, "dirty_files": ["b.md"]}
    assert git_state(tmp_path / "nope")["commit"] == "unknown"


def test_provenance_fields():
    import gymnasium

    p = provenance("cpu")
    state = git_state()
    assert p["commit"] == state["commit"] and p["dirty"] == state["dirty"]
    assert p["device"] == "cpu" and p["threads"] == torch.get_num_threads()
    assert p["hardware"] == describe("cpu")
    assert p["versions"]["torch"] == torch.__version__
    assert p["versions"]["gymnasium"] == gymnasium.__version__
