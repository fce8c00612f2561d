"""Where a result came from: the code's commit, the package versions, the hardware, the threads.

Written into every run folder's ``config.yaml`` and ``summary.json`` so that a number can be
traced to the code that made it (and a stale one recognised).
"""

from __future__ import annotations

import subprocess
from importlib import metadata
from pathlib import Path
from typing import Any

import torch

from mbpge.hardware import describe

PACKAGES = ("mbpge", "torch", "gymnasium", "mujoco", "numpy")


def git_state(root: Path | None = None) -> dict[str, Any]:
    """``{"commit": sha, "dirty": bool}`` of the checkout holding this package (tracked files
    only for the dirty flag, which are then listed in ``dirty_files``), or ``commit:
    "unknown"`` outside a git checkout."""
    root = root or Path(__file__).resolve().parents[3]

    def git(*args: str) -> str:
        return subprocess.run(
            ["git", "-C", str(root), *args], capture_output=True, text=True, check=True, timeout=10
        ).stdout.rstrip("\n")  # porcelain lines start with a status column that may be blank

    try:
        commit = git("rev-parse", "HEAD").strip()
        changed = git("status", "--porcelain", "--untracked-files=no").splitlines()
    except (OSError, subprocess.SubprocessError):
        return {"commit": "unknown", "dirty": None}
    out: dict[str, Any] = {"commit": commit, "dirty": bool(changed)}
    if changed:  # which tracked files differed from the commit (documentation or code?)
        out["dirty_files"] = sorted(line[3:] for line in changed)
    return out


def versions() -> dict[str, str]:
    out = {}
    for name in PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out


def provenance(device: str | torch.device = "cpu") -> dict[str, Any]:
    """Commit (and dirty flag), package versions, hardware, device and torch threads."""
    return {
        **git_state(),
        "versions": versions(),
        "hardware": describe(device),
        "device": str(device),
        "threads": torch.get_num_threads(),
    }
