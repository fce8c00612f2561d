"""What every benchmark script shares: the line naming where it was measured, and the report
writer. Benchmarks import it as ``from benchlib import ...`` (run as ``python
benchmarks/<name>.py``, their folder is on the path); it is this repository's tooling, not the
library's."""

from __future__ import annotations

import os
import time
from pathlib import Path

import torch

from mbpge.hardware import describe
from mbpge.running.provenance import git_state


def measured_on(device: str | torch.device = "cpu") -> str:
    """One line for a benchmark's table: hardware, torch threads, commit (``-dirty`` when
    tracked files differ), date, and the 1-minute load average at the time of the call (above
    0 means other processes were running: a shared machine skews absolute times, less so the
    side-by-side ratios)."""
    state = git_state()
    sha = state["commit"][:7] + ("-dirty" if state["dirty"] else "")
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    return (
        f"Hardware: {describe(device)}; {torch.get_num_threads()} torch thread(s); "
        f"commit {sha}; {time.strftime('%Y-%m-%d')}; load average {load:.1f} at start."
    )


def write_report(lines: list[str], out: Path) -> str:
    """Print a benchmark's markdown report and write it to ``out`` (folders made as needed)."""
    text = "\n".join(lines) + "\n"
    print(text)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text)
    return text
